"""Estimator lanes flown in blocks: sitl.kernels.blocks' scheme for the reference runner's
``--nav estimator`` lanes (sitl.runner.EstimatorSide, sitl.kernels.estimator_lane).

A block of up to BLOCK estimator lanes advances one plant sample at a time, as
sitl.kernels.blocks' navigation lanes do, with the same stages for the statistics, the law
(blocks._law), the disturbance and the RK4 step. What differs is the sensing, every IMU
period (lane_i[:, I_EPER]):

1. (vector, ``_due`` and ``_sense``) the state checks (NAN, DIVERGED), then sitl.imu's
   realistic IMU on the true state: the rotor vibration (``vibration``), each sensor's due
   time (``due``), the gyro's and the accelerometer's normal numbers (``read_normals``) and
   reads (``triad_read``), computed for every lane and stored (masked) where the lane is due
   and the sensor sampled; sitl.kernels.elementary's logarithm, sine and cosine keep these
   loops free of libm calls;
2. (``_update_estimates``) the magnetometer's reads on the steps where one is due (vector,
   ``_mag_read``), then the estimator's update. On update_state's common path (aligned, time
   forward, every sample in range, a usable magnetometer sample or none, no clip, no frozen
   gyro, no gap) across lanes: fcu.math.estimator's ``correction`` (vector), on a
   magnetometer's step its ``mag_term`` (scalar: libm's arcsine, arctangent and remainder,
   as the fcu computes them), ``integrate_rate`` (vector), the half angle's sine and cosine
   (scalar, libm's), ``integrate_rotate`` and ``accel_policy`` (vector), stored as
   update_state stores them; every other update takes update_state whole (scalar), and so
   does every magnetometer step on the stand until some lane of the block has aligned;
3. (``_record``) the estimation-error rows (estimator_lane.errors, vector) into the block's
   rows (scalar: each lane's row count), and at each Ts the estimate (attitude, rate) as the
   law's input.

When the block ends, each lane's rows become its estimation-error statistics (p50, p95, p99
and max of each error, compiled.lane_error_stats: numpy.percentile's doubles, computed by
sitl.kernels.quantiles) on the core that flew it; the rows are never handed back.

The stand (estimator_lane.stand_aligned: the IMU and the estimator on the held initial
attitude until the estimator aligns) is flown in the block too (``_stand``), each lane at its
own IMU period until its own release time (or its limit: STAND_FAILED). A lane's IMU state
and its estimator's state (update_state's tuple, ``_est_get`` / ``_est_put``) live in the
block's rows.

Same bits as compiled._fly's estimator lanes (tests/unit/test_kernel_blocks.py): each stage
computes the same functions on the same numbers in the same order.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from fcu.math import estimator as fe
from fcu.math import quat, vec
from sitl import imu as si
from sitl.kernels import blocks as kb
from sitl.kernels import compiled as kc
from sitl.kernels import estimator_lane, streams
from sitl.kernels.borrow import borrow, keep

BLOCK = kb.BLOCK
block_size = kb.block_size

#: Rows of the IMU's float state U: per triad (gyro, accel, mag) M (9) and b (3) at 12 * triad,
#: the rotor phases (turns), the samples of this period (gyro, accel, mag: 3 each).
U_PH, U_Y = 36, 40
NU = 49
#: Rows of the IMU's and the lane's integer state E: the sensor time of the release (us), the
#: law's next update (us), reads of the gyro, accel, mag, their next sample times (us), the
#: last sample time (us), whether there is one, estimation rows written, the IMU period (us),
#: the IMU's key (k0, then the gyro's, accel's and mag's salted k1), this period's flags, the
#: sensor time of this period (us), the stand's grid, minimum and limit (us), the sensor time
#: at which the estimator was first aligned (-1: not yet), this period's common-path flags
#: (1: on the common path, 2: the accelerometer disagrees).
(E_TREL, E_NEXTZ, E_N, E_X, E_LT, E_HAS, E_NEST, E_EPER, E_K0, E_K1, E_FLAG, E_T, E_GRID,
 E_MIN, E_LIMIT, E_ALIGNED_AT, E_FAST) = (0, 1, 2, 5, 8, 9, 10, 11, 12, 13, 16, 17, 18, 19, 20,
                                        21, 22)
NE = 23
#: The estimator's state (fcu.math.estimator.update_state's tuple) in rows: floats EF (q 4,
#: b_hat 3, rate 3, low-passed |a|, the alignment's sums 9, the last gyro 3, the
#: disagreement time), integers EI (t0, has_t, aligned, the alignment's started, t0, n and mag
#: samples, the 13 counters, degraded until, identical gyro samples, has_last, disagree).
EF_Q, EF_B, EF_RATE, EF_AN, EF_AL, EF_LAST, EF_DIS = 0, 4, 7, 10, 11, 20, 23
NEF = 24
EI_T0, EI_HAS, EI_ALIGNED, EI_AL, EI_CNT, EI_DEG, EI_SAME, EI_HASL, EI_DIS = (
    0, 1, 2, 3, 7, 20, 21, 22, 23)
NEI = 24
#: Rows of the estimator's common path (``_fast_begin``): omega_y - b_hat (3), the new b_hat
#: (3), the rotation rate (3), its angle over dt, the new |a| low-passed, the accel weight,
#: dt (s), the half angle's sine and cosine; on a magnetometer's step (``_fast_begin_mag``)
#: also |omega_y - b_hat|, d_hat (3) and omega_mes (3) between its stages.
X_O, X_B, X_R, X_TH, X_ANF, X_WA, X_DT, X_SH, X_CH = 0, 3, 6, 9, 10, 11, 12, 13, 14
X_SPIN, X_D, X_E = 15, 16, 19
NX = 22
#: This period's estimator paths (E_FAST): on the common path, the accelerometer disagrees,
#: the magnetometer's sample was not fused (its inclination off: mag_term).
P_FAST, P_OFF, P_MAG_OFF = 1, 2, 4
#: This period's flags (E_FLAG): due, lost (2 bits), gyro, accel, mag sampled; a lane whose
#: stand is over (released or failed).
F_DUE, F_LOST, F_G, F_A, F_M, F_RELEASED = 1, 2, 8, 16, 32, 64


@numba.njit(inline="always")
def _est_get(EF, EI, l):  # pragma: no cover - compiled
    """Lane l's estimator state tuple (fcu.math.estimator.initial_state's form) from its rows."""
    a = EF_AL
    al = (EI[EI_AL, l] != 0, EI[EI_AL + 1, l], EI[EI_AL + 2, l], EF[a, l], EF[a + 1, l],
          EF[a + 2, l], EF[a + 3, l], EF[a + 4, l], EF[a + 5, l], EF[a + 6, l], EF[a + 7, l],
          EF[a + 8, l], EI[EI_AL + 3, l])
    c = EI_CNT
    cnt = (EI[c, l], EI[c + 1, l], EI[c + 2, l], EI[c + 3, l], EI[c + 4, l], EI[c + 5, l],
           EI[c + 6, l], EI[c + 7, l], EI[c + 8, l], EI[c + 9, l], EI[c + 10, l],
           EI[c + 11, l], EI[c + 12, l])
    hl = (cnt, EI[EI_DEG, l], EI[EI_SAME, l], kb._get3(EF, EF_LAST, l), EI[EI_HASL, l] != 0,
          EF[EF_DIS, l], EI[EI_DIS, l] != 0)
    return (kb._get4(EF, EF_Q, l), kb._get3(EF, EF_B, l), kb._get3(EF, EF_RATE, l),
            EI[EI_T0, l], EI[EI_HAS, l] != 0, EI[EI_ALIGNED, l] != 0, EF[EF_AN, l], al, hl)


@numba.njit(inline="always")
def _est_put(EF, EI, l, st):  # pragma: no cover - compiled
    """Lane l's estimator state tuple into its rows (``_est_get``'s inverse)."""
    q, b, rate, t0, has_t, aligned, anorm, al, hl = st
    kb._put4(EF, EF_Q, l, q)
    kb._put3(EF, EF_B, l, b)
    kb._put3(EF, EF_RATE, l, rate)
    EI[EI_T0, l], EI[EI_HAS, l], EI[EI_ALIGNED, l] = t0, has_t, aligned
    EF[EF_AN, l] = anorm
    started, a_t0, n, sgx, sgy, sgz, sax, say, saz, smx, smy, smz, mn = al
    EI[EI_AL, l], EI[EI_AL + 1, l], EI[EI_AL + 2, l], EI[EI_AL + 3, l] = started, a_t0, n, mn
    a = EF_AL
    EF[a, l], EF[a + 1, l], EF[a + 2, l], EF[a + 3, l], EF[a + 4, l] = sgx, sgy, sgz, sax, say
    EF[a + 5, l], EF[a + 6, l], EF[a + 7, l], EF[a + 8, l] = saz, smx, smy, smz
    cnt, deg_until, n_same, last, has_last, dis_t, disagree = hl
    for j in range(13):
        EI[EI_CNT + j, l] = cnt[j]
    EI[EI_DEG, l], EI[EI_SAME, l], EI[EI_HASL, l], EI[EI_DIS, l] = (deg_until, n_same,
                                                                     has_last, disagree)
    kb._put3(EF, EF_LAST, l, last)
    EF[EF_DIS, l] = dis_t


@numba.njit(inline="always")
def _load_imu(lanes, lf, li, EK, U, E, EF, EI):  # pragma: no cover - compiled
    """Each lane's IMU after power-up (compiled._imu_state) into U, E, its estimator's
    initial state into EF, EI, its stand's constants into E."""
    for l in range(min(lanes.shape[0], BLOCK)):
        i = lanes[l]
        (Mg, bg, Ma, ba, Mm, bm, ph, ng, na, nm, xg, xa, xm, lt, has_lt) = kc._imu_state(lf, i)
        for j in range(9):
            U[j, l], U[12 + j, l], U[24 + j, l] = Mg[j], Ma[j], Mm[j]
        kb._put3(U, 9, l, bg)
        kb._put3(U, 21, l, ba)
        kb._put3(U, 33, l, bm)
        kb._put4(U, U_PH, l, ph)
        E[E_N, l], E[E_N + 1, l], E[E_N + 2, l] = ng, na, nm
        E[E_X, l], E[E_X + 1, l], E[E_X + 2, l] = xg, xa, xm
        E[E_LT, l], E[E_HAS, l] = lt, 1 if has_lt else 0
        E[E_TREL, l], E[E_NEXTZ, l], E[E_NEST, l] = 0, 0, 0
        eper, ts, stand_us = li[i, kc.I_EPER], li[i, kc.I_TS], li[i, kc.I_STAND]
        E[E_EPER, l] = eper
        E[E_GRID, l] = ts * eper // math.gcd(ts, eper)
        E[E_MIN, l], E[E_LIMIT, l] = stand_us, stand_us + estimator_lane.STAND_EXTRA_US
        E[E_ALIGNED_AT, l] = -1
        k1 = li[i, kc.I_IK1]
        E[E_K0, l] = li[i, kc.I_IK0]
        E[E_K1, l] = k1 ^ si.SALTS[si.S_GYRO]
        E[E_K1 + 1, l] = k1 ^ si.SALTS[si.S_ACCEL]
        E[E_K1 + 2, l] = k1 ^ si.SALTS[si.S_MAG]
        _est_put(EF, EI, l, fe.initial_state(EK[4]))


@numba.njit(inline="always")
def _read(U, o, l, x0, x1, x2, v0, v1, v2, base, IMF, c):  # pragma: no cover - compiled
    """One read of the triad whose M, b start at U[o] (constants at IMF[c]): sitl.imu's
    read_normals and triad_read."""
    y0, y1, y2, b = si.triad_read(kb._get9(U, o, l), kb._get3(U, o + 9, l), x0, x1, x2, v0, v1,
                                  v2, IMF[c], IMF[c + 1], IMF[c + 2], IMF[c + 3], IMF[c + 4],
                                  si.read_normals(base, IMF[c + 1] > 0.0))
    return y0, y1, y2, b


@numba.njit(inline="always")
def _due(t, nb, Q, W, E, K, spin2):  # pragma: no cover - compiled
    """The flight's sensing at plant time t (us): which lanes are due (every IMU period), their
    state checks (NAN, DIVERGED) and sensor time (the release time + t) into E; the number
    due."""
    nd = 0
    for l in range(nb):  # vector
        due = K[kb.K_OUT, l] == kc.RUNNING and t >= K[kb.K_NEXT, l]
        lost = kb.lost_code(Q, W, l, spin2)
        E[E_T, l] = E[E_TREL, l] + t
        E[E_FLAG, l] = (F_DUE + F_LOST * lost) if due else 0
        nd += 1 if due else 0
    return nd


@numba.njit(inline="always")
def _sense(nb, Q, W, F, U, E, IMF, PER):  # pragma: no cover - compiled
    """The IMU (estimator_lane.sense up to the estimator's update) of the lanes due and not
    lost (E_FLAG), at their sensor time E_T, on the true attitude Q, rate W and rotor forces
    F: the vibration, the sensors' due times, the gyro's and the accelerometer's reads
    (vector; the magnetometer's, at its lower rate, in ``_estimate``)."""
    im = estimator_lane.IM_VIB
    spin = (IMF[estimator_lane.IM_SPIN], IMF[estimator_lane.IM_SPIN + 1],
            IMF[estimator_lane.IM_SPIN + 2], IMF[estimator_lane.IM_SPIN + 3])
    g = IMF[estimator_lane.IM_G]
    for l in range(nb):  # vector
        fl = E[E_FLAG, l]
        on = fl == F_DUE  # due, not lost
        R = quat.quat_to_mat(kb._get4(Q, 0, l))
        w0, w1, w2 = kb._get3(W, 0, l)
        ts_l = E[E_T, l]  # the sensor clock
        lt = E[E_LT, l]
        vib = E[E_HAS, l] != 0 and ts_l > lt
        vax, vay, vaz, vgx, vgy, ph = si.vibration(
            kb._get4(F, 0, l), kb._get4(U, U_PH, l), spin, (ts_l - lt) * 1e-6, IMF[im],
            IMF[im + 1], IMF[im + 2], IMF[im + 3], IMF[im + 4])
        if not vib:
            vax = vay = vaz = vgx = vgy = 0.0
        took_g, xg = si.due(ts_l, E[E_X, l], PER[0])
        took_a, xa = si.due(ts_l, E[E_X + 1, l], PER[1])
        took_m, xm = si.due(ts_l, E[E_X + 2, l], PER[2])
        k0 = E[E_K0, l]
        gx, gy, gz, bg = _read(U, 0, l, w0, w1, w2, vgx, vgy, 0.0,
                               streams.base_word(k0, E[E_K1, l], E[E_N, l]), IMF, 0)
        f = vec.mtv(R, (0.0, 0.0, 0.0 - g))  # specific force, attitude only
        ax, ay, az, ba = _read(U, 12, l, f[0], f[1], f[2], vax, vay, vaz,
                               streams.base_word(k0, E[E_K1 + 1, l], E[E_N + 1, l]), IMF, 5)
        # masked stores (sitl.kernels.blocks' rules): the IMU's state where it was sampled
        if on and vib:
            kb._put4(U, U_PH, l, ph)
        if on:
            E[E_X, l], E[E_X + 1, l], E[E_X + 2, l] = xg, xa, xm
            E[E_LT, l], E[E_HAS, l] = ts_l, 1
            E[E_FLAG, l] = (fl + (F_G if took_g else 0) + (F_A if took_a else 0)
                            + (F_M if took_m else 0))
        if on and took_g:
            kb._put3(U, 9, l, bg)
            E[E_N, l] += 1
        if on and took_a:
            kb._put3(U, 21, l, ba)
            E[E_N + 1, l] += 1
        # the samples as estimator_lane.sense passes them: zeros where not sampled
        U[U_Y, l] = gx if took_g else 0.0
        U[U_Y + 1, l] = gy if took_g else 0.0
        U[U_Y + 2, l] = gz if took_g else 0.0
        U[U_Y + 3, l] = ax if took_a else 0.0
        U[U_Y + 4, l] = ay if took_a else 0.0
        U[U_Y + 5, l] = az if took_a else 0.0


@numba.njit(inline="always")
def _fast_correct(l, U, E, EF, EI, EK, lim, with_mag):  # pragma: no cover - compiled
    """Lane l's update up to the magnetometer's term: whether it takes update_state's common
    path (its gyro sampled, aligned, time forward, every sample in range, a usable
    magnetometer sample or none, no clip, no frozen gyro, no gap), its dt (s), b_hat and
    fcu.math.estimator.correction's outputs. lim: EK[13:17] (clip, the gyro's and the
    accel's ranges, dt_max), taken out of the loops by the callers. The test is written
    with & on its comparisons: a helper returning an ``and`` chain stops the callers' loops
    vectorising (benchmarks/README.md)."""
    clip, grange, arange, dt_max = lim
    fl = E[E_FLAG, l]
    gx, gy, gz = U[U_Y, l], U[U_Y + 1, l], U[U_Y + 2, l]
    ax, ay, az = U[U_Y + 3, l], U[U_Y + 4, l], U[U_Y + 5, l]
    has_a = fl & F_A != 0
    t, t0 = E[E_T, l], EI[EI_T0, l]
    dt = (t - t0) * 1e-6
    fast = ((fl & (F_DUE + 3 * F_LOST + F_G) == F_DUE + F_G)
            & ((fl & F_M == 0)
               | (with_mag & fe.mag_valid(U[U_Y + 6, l], U[U_Y + 7, l], U[U_Y + 8, l])))
            & (EI[EI_HAS, l] != 0) & (EI[EI_ALIGNED, l] != 0) & (t > t0)
            & fe.in_range(gx, gy, gz, grange)
            & (fe.in_range(ax, ay, az, arange) | (not has_a))
            & (-clip < gx) & (gx < clip) & (-clip < gy) & (gy < clip) & (-clip < gz)
            & (gz < clip)
            & (not ((EI[EI_HASL, l] != 0) & (gx == EF[EF_LAST, l])
                    & (gy == EF[EF_LAST + 1, l]) & (gz == EF[EF_LAST + 2, l])))
            & (dt <= dt_max))
    b = kb._get3(EF, EF_B, l)
    return fast, dt, b, fe.correction(kb._get4(EF, EF_Q, l), b, EF[EF_AN, l], dt, gx, gy, gz,
                                      has_a, (ax, ay, az), EK)


@numba.njit(inline="always")
def _fast_rate(X, l, b, ox, oy, oz, spin, ex, ey, ez, dt, EK):  # pragma: no cover - compiled
    """fcu.math.estimator.integrate_rate of lane l into X (the new b_hat, the rotation rate,
    its angle)."""
    bx, by, bz, rx, ry, rz, th = fe.integrate_rate(b, ox, oy, oz, spin, ex, ey, ez, dt, EK)
    kb._put3(X, X_B, l, (bx, by, bz))
    kb._put3(X, X_R, l, (rx, ry, rz))
    X[X_TH, l] = th


@numba.njit(inline="always")
def _fast_begin(nb, U, E, EF, EI, X, EK):  # pragma: no cover - compiled
    """The estimator's update up to its sine and cosine (vector) on a step without a
    magnetometer sample, for the lanes whose update takes update_state's common path
    (``_fast_correct``; the others take update_state whole, ``_update_estimates``):
    fcu.math.estimator's ``correction`` and ``integrate_rate`` into X; E_FAST says which
    lanes."""
    lim = (EK[13], EK[14], EK[15], EK[16])
    for l in range(nb):  # vector
        fast, dt, b, (ox, oy, oz, spin, dx, dy, dz, ex, ey, ez, anf, wa, off) = _fast_correct(
            l, U, E, EF, EI, EK, lim, False)
        _fast_rate(X, l, b, ox, oy, oz, spin, ex, ey, ez, dt, EK)
        kb._put3(X, X_O, l, (ox, oy, oz))
        X[X_ANF, l], X[X_WA, l], X[X_DT, l] = anf, wa, dt
        E[E_FAST, l] = (P_FAST if fast else 0) + (P_OFF if off else 0)


@numba.njit(inline="always")
def _fast_begin_mag(nb, U, E, EF, EI, X, EK, EM):  # pragma: no cover - compiled
    """``_fast_begin`` on a step where some lane's magnetometer sampled (``_mag_read``): the
    lanes with a usable sample take the common path too, fcu.math.estimator.advance's
    ``mag_term`` between ``correction`` and ``integrate_rate`` (vector), in a scalar pass
    (its arcsine, arctangent and remainder are libm's, as in the fcu)."""
    lim = (EK[13], EK[14], EK[15], EK[16])
    for l in range(nb):  # vector
        fast, dt, b, (ox, oy, oz, spin, dx, dy, dz, ex, ey, ez, anf, wa, off) = _fast_correct(
            l, U, E, EF, EI, EK, lim, True)
        kb._put3(X, X_O, l, (ox, oy, oz))
        kb._put3(X, X_D, l, (dx, dy, dz))
        kb._put3(X, X_E, l, (ex, ey, ez))
        X[X_SPIN, l], X[X_ANF, l], X[X_WA, l], X[X_DT, l] = spin, anf, wa, dt
        E[E_FAST, l] = (P_FAST if fast else 0) + (P_OFF if off else 0)
    for l in range(nb):  # scalar: the magnetometer's term
        if E[E_FAST, l] & P_FAST != 0 and E[E_FLAG, l] & F_M != 0:
            w, x, y, z = kb._get4(EF, EF_Q, l)
            dx, dy, dz = kb._get3(X, X_D, l)
            ex, ey, ez = kb._get3(X, X_E, l)
            ex, ey, ez, used = fe.mag_term(w, x, y, z, dx, dy, dz, U[U_Y + 6, l],
                                           U[U_Y + 7, l], U[U_Y + 8, l], ex, ey, ez, EM)
            kb._put3(X, X_E, l, (ex, ey, ez))
            E[E_FAST, l] += 0 if used else P_MAG_OFF
    for l in range(nb):  # vector
        ox, oy, oz = kb._get3(X, X_O, l)
        ex, ey, ez = kb._get3(X, X_E, l)
        _fast_rate(X, l, kb._get3(EF, EF_B, l), ox, oy, oz, X[X_SPIN, l], ex, ey, ez,
                   X[X_DT, l], EK)


@numba.njit(inline="always")
def _mag_read(nb, Q, U, E, IMF):  # pragma: no cover - compiled
    """The magnetometer's reads (vector) of the lanes due, not lost and whose magnetometer
    sampled (E_FLAG), on the true attitude Q: the samples into U (zeros elsewhere), the
    bias walked and the read counted where read."""
    mo = estimator_lane.IM_MAG
    for l in range(nb):  # vector
        on = E[E_FLAG, l] & (F_DUE + 3 * F_LOST + F_M) == F_DUE + F_M
        m = vec.mtv(quat.quat_to_mat(kb._get4(Q, 0, l)), (IMF[mo], IMF[mo + 1], IMF[mo + 2]))
        base = streams.base_word(E[E_K0, l], E[E_K1 + 2, l], E[E_N + 2, l])
        mx, my, mz, bm = _read(U, 24, l, m[0] + IMF[mo + 3], m[1] + IMF[mo + 4],
                               m[2] + IMF[mo + 5], 0.0, 0.0, 0.0, base, IMF, 10)
        if on:
            kb._put3(U, 33, l, bm)
            E[E_N + 2, l] += 1
        U[U_Y + 6, l] = mx if on else 0.0
        U[U_Y + 7, l] = my if on else 0.0
        U[U_Y + 8, l] = mz if on else 0.0


@numba.njit(inline="always")
def _fast_sincos(nb, E, X):  # pragma: no cover - compiled
    """The common path's two libm calls (fcu.math.estimator.integrate's sine and cosine of
    the half angle), scalar."""
    for l in range(nb):
        th = X[X_TH, l]
        if E[E_FAST, l] & P_FAST != 0 and th > 1e-12:
            X[X_SH, l], X[X_CH, l] = math.sin(0.5 * th), math.cos(0.5 * th)


@numba.njit(inline="always")
def _fast_end(nb, U, E, EF, EI, X, EK, with_mag):  # pragma: no cover - compiled
    """The common path's rest (vector): ``integrate_rotate`` and ``accel_policy``, stored
    as update_state stores them (its state after an accepted sample) where the quaternion
    stayed in bounds; a lane whose did not is left to update_state (E_FAST cleared)."""
    dis_s = EK[18]
    for l in range(nb):  # vector
        ff = E[E_FAST, l]
        fast = ff & P_FAST != 0
        q2, ok = fe.integrate_rotate(kb._get4(EF, EF_Q, l), X[X_R, l], X[X_R + 1, l],
                                     X[X_R + 2, l], X[X_TH, l], X[X_SH, l], X[X_CH, l],
                                     X[X_DT, l])
        anorm, dis_t, disagree, gated, raised = fe.accel_policy(
            E[E_FLAG, l] & F_A != 0, X[X_ANF, l], X[X_WA, l], ff & P_OFF != 0, X[X_DT, l],
            EF[EF_AN, l], EF[EF_DIS, l], EI[EI_DIS, l] != 0, dis_s)
        if fast and ok:
            kb._put4(EF, EF_Q, l, q2)
            kb._put3(EF, EF_B, l, kb._get3(X, X_B, l))
            kb._put3(EF, EF_RATE, l, kb._get3(X, X_O, l))
            kb._put3(EF, EF_LAST, l, (U[U_Y, l], U[U_Y + 1, l], U[U_Y + 2, l]))
            EF[EF_AN, l], EF[EF_DIS, l] = anorm, dis_t
            EI[EI_T0, l], EI[EI_SAME, l], EI[EI_HASL, l] = E[E_T, l], 0, 1
            EI[EI_DIS, l] = 1 if disagree else 0
            EI[EI_CNT + fe.C_SAMPLES, l] += 1
            EI[EI_CNT + fe.C_GATED, l] += 1 if gated else 0
            EI[EI_CNT + fe.C_DISAGREE, l] += 1 if raised else 0
            if with_mag:
                EI[EI_CNT + fe.C_MAG_DISAGREE, l] += 1 if ff & P_MAG_OFF != 0 else 0
        if fast and not ok:
            E[E_FAST, l] = 0


# Not inlined (its own function, called from the stand and the flight): one copy of the
# estimator's code instead of two; compiles in 36 s instead of 48 s and measured faster
# (254 vs 305 ns per vehicle-step, interleaved A/B). _sense stays inlined: as a function of
# its own it measured 20 % slower (its rows no longer provably disjoint, see blocks).
@numba.njit(error_model="numpy")
def _update_estimates(nb, Q, U, E, EF, EI, X, EK, EM, IMF):  # pragma: no cover - compiled
    """The rest of estimator_lane.sense for the lanes due and not lost: the magnetometer's
    reads where due (``_mag_read``, on the steps with one), the estimator's common path
    across lanes (``_fast_begin`` or ``_fast_begin_mag``, ``_fast_sincos``, ``_fast_end``),
    then (scalar) on a gyro sample off the common path fcu.math.estimator.update_state whole
    (its policy branches and libm calls)."""
    nm = na = 0
    for l in range(nb):  # vector
        nm += 1 if E[E_FLAG, l] & (F_DUE + 3 * F_LOST + F_M) == F_DUE + F_M else 0
        na += 1 if EI[EI_ALIGNED, l] != 0 else 0
    if nm != 0:
        _mag_read(nb, Q, U, E, IMF)
    mag = nm != 0 and na != 0  # on the stand, before any lane aligned: update_state
    if mag:
        _fast_begin_mag(nb, U, E, EF, EI, X, EK, EM)
    else:
        _fast_begin(nb, U, E, EF, EI, X, EK)
    _fast_sincos(nb, E, X)
    if mag:  # with_mag a literal: each loop compiles without the other's store
        _fast_end(nb, U, E, EF, EI, X, EK, True)
    else:
        _fast_end(nb, U, E, EF, EI, X, EK, False)
    for l in range(nb):
        fl = E[E_FLAG, l]
        if fl & (F_DUE + 3 * F_LOST + F_G) != F_DUE + F_G or E[E_FAST, l] & P_FAST != 0:
            continue
        st, _ = fe.update_state(_est_get(EF, EI, l), E[E_T, l], U[U_Y, l], U[U_Y + 1, l],
                                U[U_Y + 2, l], fl & F_A != 0, U[U_Y + 3, l], U[U_Y + 4, l],
                                U[U_Y + 5, l], fl & F_M != 0, U[U_Y + 6, l], U[U_Y + 7, l],
                                U[U_Y + 8, l], EK, EM)
        _est_put(EF, EI, l, st)


@numba.njit(inline="always")
def _stand(nb, Q, Z, U, E, K, EF, EI, X, EK, EM, IMF, PER):  # pragma: no cover - compiled
    """estimator_lane.stand_aligned for every lane of the block at once: each lane's IMU and
    estimator on its held initial attitude (Q; zero rate and rotor forces: Z) every IMU period
    of its own until its estimator is aligned, the stand's minimum has passed and the time
    is on its grid (the release time into E_TREL), or its limit passed first (the lane ends
    with STAND_FAILED and no sample)."""
    for l in range(nb):
        E[E_T, l] = 0
    while True:
        nd = 0
        for l in range(nb):  # the release, the limit, the lanes due
            t = E[E_T, l]
            standing = K[kb.K_OUT, l] == kc.RUNNING and E[E_FLAG, l] != F_RELEASED
            E[E_FLAG, l] = F_RELEASED if not standing else F_DUE
            if standing and t >= E[E_MIN, l] and E[E_ALIGNED_AT, l] >= 0 and (
                    t % E[E_GRID, l] == 0):
                E[E_TREL, l] = t
                E[E_FLAG, l] = F_RELEASED
            elif standing and t > E[E_LIMIT, l]:
                K[kb.K_OUT, l], K[kb.K_NREC, l] = estimator_lane.STAND_FAILED, 0
                E[E_FLAG, l] = F_RELEASED
            nd += 1 if E[E_FLAG, l] == F_DUE else 0
        if nd == 0:
            break
        _sense(nb, Q, Z, Z, U, E, IMF, PER)
        _update_estimates(nb, Q, U, E, EF, EI, X, EK, EM, IMF)
        for l in range(nb):
            if E[E_FLAG, l] & F_DUE != 0:
                if E[E_ALIGNED_AT, l] < 0 and EI[EI_ALIGNED, l] != 0:
                    E[E_ALIGNED_AT, l] = E[E_T, l]
                E[E_T, l] += E[E_EPER, l]
    for l in range(nb):
        E[E_FLAG, l] = 0


@numba.njit(inline="always")
def _estimate(k, t, nb, I, Q, U, E, K, DUE, EF, EI, X, EK, EM, IMF):  # pragma: no cover - compiled
    """Stage 2's scalar pass at sample k (t us): lost lanes end; the estimators' updates
    (``_update_estimates``); the lanes whose law is due at this Ts (DUE 1): their number."""
    nz = 0
    for l in range(nb):
        DUE[l] = 0
        fl = E[E_FLAG, l]
        if fl & F_DUE == 0:
            continue
        lost = (fl // F_LOST) & 3
        if lost != kc.RUNNING:
            K[kb.K_OUT, l], K[kb.K_NREC, l] = lost, k + 1
            continue
        K[kb.K_NEXT, l] = t + E[E_EPER, l]
        if t >= E[E_NEXTZ, l]:  # the law at each Ts, on the estimate
            ts = I[kb.I_TS, l]
            E[E_NEXTZ, l] = (t // ts + 1) * ts  # fcu.math.sampling.ZeroOrderHold
            DUE[l] = 1
            nz += 1
    _update_estimates(nb, Q, U, E, EF, EI, X, EK, EM, IMF)
    return nz


@numba.njit(inline="always")
def _record(nb, Q, W, E, EF, DUE, RB, ERR, EB):  # pragma: no cover - compiled
    """After the estimators' updates: the estimation-error rows of the lanes whose gyro was
    sampled (estimator_lane.errors, vector, into ERR; then each into its lane's next row,
    scalar) into the block's rows EB (EB[0, l]: attitude error deg, EB[1, l]: rate error
    deg/s) and the law's input, the estimate, where the law is due (DUE 1)."""
    for l in range(nb):  # vector
        ERR[0, l], ERR[1, l] = estimator_lane.errors(
            kb._get4(Q, 0, l), kb._get4(EF, EF_Q, l), kb._get3(W, 0, l),
            kb._get3(EF, EF_RATE, l))
        R = quat.quat_to_mat(kb._get4(EF, EF_Q, l))
        if DUE[l] == 1:
            kb._put9(RB, 0, l, R)
            kb._put3(RB, 9, l, kb._get3(EF, EF_RATE, l))
    for l in range(nb):  # scalar: the rows
        if E[E_FLAG, l] & (F_DUE + 3 * F_LOST + F_G) == F_DUE + F_G:
            n = E[E_NEST, l]
            EB[0, l, n] = ERR[0, l]
            EB[1, l, n] = ERR[1, l]
            E[E_NEST, l] = n + 1


@numba.njit(cache=True, error_model="numpy")
def fly_est_block(lanes, args, out_f, out_i, est_stats):  # pragma: no cover - compiled
    """The estimator lanes ``lanes`` (at most BLOCK) flown together sample by sample;
    ``args``: all of sitl.campaign.batch's kernel arguments (blocks.N_ARGS, then the
    estimator constants EK, EM, IMF, PER) as one tuple; out_f, out_i as compiled.fly_serial
    writes them, and each lane's estimation-error statistics (compiled.lane_error_stats) into
    est_stats (lanes, compiled.NEST): the rows themselves stay in the block."""
    (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us, n_steps,
     period_us, w0, EK, EM, IMF, PER) = args
    if lanes.shape[0] > BLOCK:
        raise ValueError("fly_est_block flies at most BLOCK lanes")
    nb = min(lanes.shape[0], BLOCK)
    S0, KI0 = kb.block_arrays()
    U0 = np.zeros((NU + NEF + 3 + 4 + NX, BLOCK))
    E0 = np.zeros((NE + NEI, BLOCK), dtype=np.int64)
    # borrowed (sitl.kernels.borrow): no atomic reference counts in the stages
    C, Q, W, F, FC, DM, ST, SC, NV, RB, I, K, NEED, DUE = kb.block_views(borrow(S0),
                                                                       borrow(KI0))
    U, E = borrow(U0), borrow(E0)
    lanes, lf, li, dtab = borrow(lanes), borrow(lf), borrow(li), borrow(dtab)
    out_f, out_i, est_stats = borrow(out_f), borrow(out_i), borrow(est_stats)
    EF, ERR, Z, X = (U[NU:NU + NEF], U[NU + NEF:NU + NEF + 3], U[NU + NEF + 3:NU + NEF + 7],
                     U[NU + NEF + 7:])
    EI = E[NE:]
    EB0 = np.empty((2, BLOCK, n_steps + 1))  # estimation-error rows: one per plant step at most
    EB = borrow(EB0)
    kb._load(lanes, lf, li, w0, h_us, n_steps, hf, C, I, Q, W, F, FC, DM, ST, K)
    _load_imu(lanes, lf, li, EK, U, E, EF, EI)
    _stand(nb, Q, Z, U, E, K, EF, EI, X, EK, EM, IMF, PER)
    tabled = False
    for l in range(nb):
        tabled = tabled or I[kb.I_TABLE, l] != 0
    for k in range(n_steps + 1):
        nrun = kb._statistics(k, nb, C, I, Q, W, ST, SC, NEED, K)
        if nrun == 0 or k == n_steps:
            break
        t = k * h_us
        if _due(t, nb, Q, W, E, K, spin2):
            _sense(nb, Q, W, F, U, E, IMF, PER)
            nz = _estimate(k, t, nb, I, Q, U, E, K, DUE, EF, EI, X, EK, EM, IMF)
            _record(nb, Q, W, E, EF, DUE, RB, ERR, EB)
            if nz:  # the law at its Ts only (every IMU period otherwise: 4x at Ts 4 ms)
                kb._law(k, nb, C, RB, FC, K, DUE, robust, J, Ji, thrust, fmax, k_rp, k_yaw)
        if tabled:
            kb._disturb(t, nb, I, DM, K, dtab, period_us)
        kb._step(nb, P, Q, W, F, FC, DM)
    for l in range(nb):
        kc.finish_lane(I[kb.I_LANE, l], kb._get4(Q, 0, l), kb._get3(W, 0, l),
                       kb._get16(ST, l), K[kb.K_NREC, l], K[kb.K_OUT, l], E[E_NEST, l], spin2,
                       out_f, out_i)
        kc.lane_error_stats(EB[0, l], EB[1, l], E[E_NEST, l], est_stats, I[kb.I_LANE, l])
    keep(S0)  # the owners live until here (sitl.kernels.borrow)
    keep(KI0)
    keep(U0)
    keep(E0)
    keep(EB0)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def fly_est_blocks(lanes, block, args, out_f, out_i, est_stats):  # pragma: no cover - compiled
    """The estimator lanes ``lanes`` in blocks of ``block`` (at most BLOCK), spread over the
    cores (prange); ``args`` as fly_est_block's (unpacked and packed again: numba's parallel
    loop body takes no tuple that holds arrays)."""
    block = max(1, min(block, BLOCK))
    n = lanes.shape[0]
    (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us, n_steps,
     period_us, w0, EK, EM, IMF, PER) = args
    for m in prange((n + block - 1) // block):
        fly_est_block(lanes[m * block:min(n, (m + 1) * block)],
                      (lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2,
                       h_us, n_steps, period_us, w0, EK, EM, IMF, PER), out_f, out_i, est_stats)


@numba.njit(cache=True, error_model="numpy")
def fly_est_blocks_serial(lanes, block, args, out_f, out_i, est_stats
                          ):  # pragma: no cover - compiled
    """fly_est_blocks on this thread, one block after the other."""
    block = max(1, min(block, BLOCK))
    n = lanes.shape[0]
    for m in range((n + block - 1) // block):
        fly_est_block(lanes[m * block:min(n, (m + 1) * block)], args, out_f, out_i, est_stats)
