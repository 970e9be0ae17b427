"""The compiled closed loop: one vehicle, or many lanes on every core (numba).

How one source compiles. The arithmetic is written once, as plain-Python scalar functions
on floats and tuples: the law, the errors and the mixer in fcu.math.kernels (the fcu runs
them in CPython and never imports numba), the plant's RK4 step and its actuator model in
sitl.plant (``rk4_step``, ``forces_of_controls``), the navigation draws in
sitl.kernels.streams, the campaign statistics in sitl.kernels.trace, and the small helpers
they call (fcu.math.quat.quat_to_mat, fcu.math.vec, fcu.math.so3.rodrigues). This module
registers each of those function objects with ``numba.extending.register_jitable``: numba
then compiles any call to them from jitted code (and their calls to one another, resolved
through their own modules' globals) from their Python source, while the objects themselves
stay the plain functions the interpreter runs. The exceptions are a table read and frexp:
sitl.kernels.elementary's two table readers index tuples in CPython and are overloaded here
with reads of the same doubles as arrays (``_ln_point_arrays``, ``_turn_point_arrays``: a
tuple indexed at run time compiles to a branch per read and stops a loop vectorising), and
its ``_frexp_unit`` (math.frexp) with the double's bit fields (``_frexp_fields``; libm's
frexp is a call).
The loops below (and their per-lane pieces) are this module's own, compiled with
``cache=True`` and without fastmath (so LLVM neither reassociates nor fuses multiply-adds:
IEEE operations in the source's order, the interpreter's bits), and with numpy's error
model: a division by zero gives the IEEE infinity or NaN, which ends its lane (NAN), where
Python's model would raise out of the whole batch (and keep the loops from vectorising).

The on-disk cache lives in ``<NUMBA_CACHE_DIR or ~/.cache/so3_attitude/numba>/<tag>``, the tag
a hash of every source file above: numba's own cache checks only this file's time stamp, not
those of the functions it inlines, so a change to any of them picks a fresh directory.

Speed (benchmarks/README.md, "Compiled kernels"): every call is inlined into the loop (LLVM's
inliner threshold raised, ``INLINE_THRESHOLD``), and ``WAYS`` lanes are flown together, one
plant sample of each in turn (``_fly``): their latency-bound chains (the RK4 stages, the law,
the mixer) overlap in the core, while each lane's arithmetic stays its own (the same bits alone
or together, tests/unit/test_kernels.py). A batch's lanes go faster still in
sitl.kernels.blocks (navigation lanes) and sitl.kernels.estimator_blocks (estimator lanes),
vectorised across lanes; this module's loop flies the single vehicle (with its history) and
is the lane-by-lane reference the blocks are tested against.

The loop is sitl.loop.simulate's with the InProcessSide (read them): at every plant step,
the statistics of the sample, then at a controller update the state checks (NAN, DIVERGED),
the navigation draw, the law, the mixer and the actuator model, then the disturbance and one
RK4 step. Scope (sitl.campaign.batch.unsupported says why a spec is not in it): a constant
attitude command, hover thrust, attitude only, navigation none/random/bias/estimator,
disturbance none/constant/random, motor lag allowed; no faults, no IMU recording.
Estimator lanes (lane_i[:, I_EST]) are the reference runner's ``--nav estimator``
(sitl.runner.EstimatorSide, sitl.kernels.estimator_lane): the stand until the estimator
aligns (``_start``), then every IMU period (I_EPER) the state checks, sitl.imu's realistic IMU
and fcu.math.estimator's update, and at each Ts the law on the estimate.
"""

from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import llvmlite.binding as llvm
import llvmlite.ir as llvm_ir
import numba
import numpy as np
from numba.core import types
from numba.extending import intrinsic, overload, register_jitable

from fcu.math import estimator as fe
from fcu.math import kernels as fk
from fcu.math import quat, so3, vec
from sitl import imu as si
from sitl import navigation
from sitl import plant as sp
from sitl.kernels import elementary, estimator_lane, quantiles, streams, trace

_SOURCES = (fk, quat, so3, vec, sp, streams, elementary, trace, fe, si, navigation,
            estimator_lane, quantiles)


def _cache_dir() -> str:
    h = hashlib.sha256()
    for m in (*_SOURCES,):
        h.update(Path(m.__file__ or "").read_bytes())
    for f in sorted(Path(__file__).parent.glob("*.py")):  # this module, blocks.py, ...
        h.update(f.read_bytes())
    h.update(numba.__version__.encode())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "so3_attitude", "numba")
    return os.path.join(base, h.hexdigest()[:16])


#: LLVM's inliner threshold for the kernels (its default, 275, leaves rk4_step, the statistics,
#: the draws and the law as calls, each passing dozens of floats through memory; above their
#: size every call is inlined into the loop: about 15 % less time per vehicle-step).
INLINE_THRESHOLD = 20000
llvm.set_option("", f"-inline-threshold={INLINE_THRESHOLD}")
#: LLVM's limits on the run-time checks that a loop's arrays do not overlap (defaults 8 and
#: 128): sitl.kernels.blocks' loops over lanes read and write a dozen arrays each, and
#: vectorise only when these checks are allowed (four lanes per AVX2 instruction, eight per
#: AVX-512 one: WIDE_VECTORS).
MEMORY_CHECKS = 2000
llvm.set_option("", f"-runtime-memory-check-threshold={MEMORY_CHECKS}")
llvm.set_option("", f"-vectorize-memory-check-threshold={MEMORY_CHECKS}")
#: 512-bit vectors where the CPU has AVX-512: LLVM's tuning for Intel's AVX-512 server parts
#: prefers 256-bit vectors (``prefer-256-bit``), and lifting it let the loops over lanes take
#: eight lanes per instruction instead of four: navigation lanes 55 against 63 ns per
#: vehicle-step, estimator lanes 226-234 against 236-241 (benchmarks/README.md). The same IEEE
#: operations in the same order (no fast-math), so the same bits (the tests hold the kernels
#: to the interpreter). Set before the first compilation in the process; a NUMBA_CPU_FEATURES
#: of the user's own wins.
WIDE_VECTORS = (numba.config.CPU_FEATURES is None
                and "+avx512f" in llvm.get_host_cpu_features().flatten().split(","))
if WIDE_VECTORS:
    numba.config.CPU_FEATURES = llvm.get_host_cpu_features().flatten() + ",-prefer-256-bit"
CACHE_DIR = _cache_dir()
numba.config.CACHE_DIR = CACHE_DIR  # read when a cached function is declared (below)

for _f in (*fk.KERNELS, *streams.KERNELS, *elementary.KERNELS, *trace.KERNELS, *fe.KERNELS,
           *quantiles.KERNELS, *si.KERNELS, *estimator_lane.KERNELS, si.baro_read,
           navigation.isa_pressure_hpa, navigation.isa_temperature_c, sp.rk4_step,
           sp.forces_of_controls, quat.quat_to_mat, vec.mm, vec.mtm, vec.mv, vec.transpose,
           so3.rodrigues, so3.rodrigues_coeffs, so3.rodrigues_of):
    register_jitable(_f)


@overload(elementary._ln_point)
def _ln_point_arrays(i):
    """elementary._ln_point compiled: one load from each of its tables (the tuples' doubles
    as frozen arrays), which the loops over lanes vectorise as gathers."""
    c, lg, inv = elementary.LN_C_A, elementary.LN_LOG_A, elementary.LN_INV_A
    return lambda i: (c[i], lg[i], inv[i])


@overload(elementary._turn_point)
def _turn_point_arrays(i):
    """elementary._turn_point compiled, as ``_ln_point_arrays``."""
    s, c = elementary.TURN_SIN_A, elementary.TURN_COS_A
    return lambda i: (s[i], c[i])


@intrinsic
def _bits_of(typingctx, x):  # pragma: no cover - compiled
    """A double's 64 bits as an int64 (a bit cast: no arithmetic)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _double_of(typingctx, b):  # pragma: no cover - compiled
    """The double whose 64 bits are the int64 b (``_bits_of``'s inverse)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.DoubleType())

    return types.float64(types.int64), codegen


@overload(elementary._frexp_unit)
def _frexp_fields(u):
    """elementary._frexp_unit compiled: math.frexp of a positive normal double from its bit
    fields (the exponent less 1022, the mantissa with the exponent of 1/2): the same (m, ex),
    and vectorisable."""
    def impl(u):
        b = _bits_of(u)
        return (_double_of((b & 0xFFFFFFFFFFFFF) | (1022 << 52)),
                ((b >> 52) & 0x7FF) - 1022)

    return impl



#: Lane outcome codes (out_i[:, 4]).
RUNNING, NAN, DIVERGED = 0, 1, 2
#: Per-lane float inputs (lane_f columns).
F_Q, F_W, F_RD, F_WD, F_DWD = 0, 4, 7, 16, 19
F_KR, F_KW, F_C, F_DR, F_DE, F_A, F_KAPPA, F_CHI = 22, 23, 24, 25, 26, 27, 28, 29
F_DM, F_W11, F_W12, F_W22, F_R, F_EXISTS = 30, 33, 34, 35, 36, 37
#: Estimator lanes: the IMU's power-up state (sitl.kernels.estimator_lane.imu_state): M, b_0
#: of the gyro, accel and mag (9 + 3 each), the rotor phases (4).
F_IMU = 38
NF = 78
#: Per-lane integer inputs (lane_i columns).
I_TS, I_NAV, I_K0, I_K1, I_DIST, I_EST = 0, 1, 2, 3, 4, 5
#: Per-lane integer inputs of estimator lanes: the IMU period, the stand (us), the IMU's key.
I_EPER, I_STAND, I_IK0, I_IK1 = 6, 7, 8, 9
NI = 10
#: Disturbance kinds in the kernel: held constant (none, constant) or a table (random).
DIST_HELD, DIST_TABLE = 0, 1
#: Outputs: out_f holds the trace accumulator (sitl.kernels.trace.START's order); out_i
#: n_rec (samples recorded), the outcome code and (estimator lanes) the estimation-error rows
#: written to est_out[i, :, :n] (est_out[i, 0]: attitude error deg, est_out[i, 1]: rate
#: error deg/s; the blocks keep them in the block and hand back their statistics, est_stats).
NO = 11
#: est_stats' columns per lane (``lane_error_stats``): numpy.percentile's EST_PERCENTILES
#: (linear) and the max of the attitude errors (deg), then the same of the rate errors (deg/s).
EST_PERCENTILES = quantiles.EST_PERCENTILES
NEST = 2 * (len(EST_PERCENTILES) + 1)


@numba.njit(inline="always")
def _imu_state(lf, i):  # pragma: no cover - compiled
    """Lane i's IMU state after power-up (sitl.kernels.estimator_lane.imu_state's layout)."""
    o = F_IMU
    Mg = (lf[i, o], lf[i, o + 1], lf[i, o + 2], lf[i, o + 3], lf[i, o + 4], lf[i, o + 5],
          lf[i, o + 6], lf[i, o + 7], lf[i, o + 8])
    bg = (lf[i, o + 9], lf[i, o + 10], lf[i, o + 11])
    o += 12
    Ma = (lf[i, o], lf[i, o + 1], lf[i, o + 2], lf[i, o + 3], lf[i, o + 4], lf[i, o + 5],
          lf[i, o + 6], lf[i, o + 7], lf[i, o + 8])
    ba = (lf[i, o + 9], lf[i, o + 10], lf[i, o + 11])
    o += 12
    Mm = (lf[i, o], lf[i, o + 1], lf[i, o + 2], lf[i, o + 3], lf[i, o + 4], lf[i, o + 5],
          lf[i, o + 6], lf[i, o + 7], lf[i, o + 8])
    bm = (lf[i, o + 9], lf[i, o + 10], lf[i, o + 11])
    o += 12
    ph = (lf[i, o], lf[i, o + 1], lf[i, o + 2], lf[i, o + 3])
    return (Mg, bg, Ma, ba, Mm, bm, ph, 0, 0, 0, 0, 0, 0, 0, False)


@numba.njit(inline="always")
def _lane(i, lf, li, w0, h_us, n_steps):  # pragma: no cover - compiled
    """Lane i's constants: the command, gains, bounds, navigation, disturbance kind, ellipse,
    estimator inputs (an estimator lane?, the IMU's key, its period, the stand), the hold flag
    and the final window's first sample."""
    Rd = (lf[i, F_RD], lf[i, F_RD + 1], lf[i, F_RD + 2], lf[i, F_RD + 3], lf[i, F_RD + 4],
          lf[i, F_RD + 5], lf[i, F_RD + 6], lf[i, F_RD + 7], lf[i, F_RD + 8])
    Wd = (lf[i, F_WD], lf[i, F_WD + 1], lf[i, F_WD + 2])
    dWd = (lf[i, F_DWD], lf[i, F_DWD + 1], lf[i, F_DWD + 2])
    gains = (lf[i, F_KR], lf[i, F_KW], lf[i, F_C], lf[i, F_DR], lf[i, F_DE], lf[i, F_A])
    nav = (li[i, I_NAV], li[i, I_K0], li[i, I_K1], lf[i, F_KAPPA], lf[i, F_CHI])
    ell = (lf[i, F_W11], lf[i, F_W12], lf[i, F_W22], lf[i, F_R], lf[i, F_EXISTS] != 0.0)
    est = (li[i, I_EST] != 0, li[i, I_IK0], li[i, I_IK1], li[i, I_EPER], li[i, I_STAND])
    return (i, Rd, Wd, dWd, gains, nav, ell, est, li[i, I_TS], li[i, I_DIST] == DIST_TABLE,
            trace.is_hold(Rd, Wd), trace.window_start(w0, h_us, n_steps))


@numba.njit(inline="always")
def _start(i, L, lf, hf, EK, EM, IMF, PER, n_steps):  # pragma: no cover - compiled
    """Lane i's state before sample 0: q, Omega, rotor forces F, their command, the
    disturbance torque, the statistics, the IMU's and the estimator's states, the sensor time
    of the release (us), the law's next update (estimator lanes), the next state check /
    update, next disturbance draw, its index, measurements drawn, samples recorded, outcome,
    estimation records written. An estimator lane first stands at its initial attitude until
    the estimator aligns (sitl.runner.EstimatorSide.stand); a stand that never aligns ends
    the lane with estimator_lane.STAND_FAILED and no sample."""
    q = (lf[i, F_Q], lf[i, F_Q + 1], lf[i, F_Q + 2], lf[i, F_Q + 3])
    w = (lf[i, F_W], lf[i, F_W + 1], lf[i, F_W + 2])
    dM = (lf[i, F_DM], lf[i, F_DM + 1], lf[i, F_DM + 2])
    est, ik0, ik1, eper, stand_us = L[7]
    ts = L[8]
    ist = _imu_state(lf, i)
    est_st = fe.initial_state(EK[4])
    t_rel = 0
    n_rec = n_steps + 1
    outcome = RUNNING
    if est:
        ist, est_st, t_rel = estimator_lane.stand(
            ist, est_st, q, ik0, ik1, IMF, PER, EK, EM, eper, ts * eper // math.gcd(ts, eper),
            stand_us, stand_us + estimator_lane.STAND_EXTRA_US)
        if t_rel < 0:
            n_rec = 0
            outcome = estimator_lane.STAND_FAILED
    return (q, w, (hf, hf, hf, hf), (0.0, 0.0, 0.0, 0.0), dM, trace.START, ist, est_st, t_rel,
            0, 0, 0, 0, 0, n_rec, outcome, 0)


@numba.njit(inline="always")
def _sample(k, L, S, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, spin2, h_us, n_steps,
            period_us, EK, EM, IMF, PER, hist, keep, est_out):  # pragma: no cover - compiled
    """Lane state S after plant sample k (sitl.loop.simulate with the InProcessSide, or the
    EstimatorSide on estimator lanes): the statistics of the sample; unless it is the last,
    at a controller update the state checks (NAN, DIVERGED: the lane ends), the navigation
    draw (or the IMU and the estimator, every IMU period, and the law at each Ts on the
    estimate), the law, the mixer and the actuator model, then the disturbance and one RK4
    step."""
    i, Rd, Wd, dWd, gains, nav, ell, estc, ts, table, hold, k_win = L
    (q, w, F, F_cmd, dM, st, ist, est_st, t_rel, next_z, next_t, next_d, jd, n_meas, n_rec,
     outcome, n_est) = S
    W11, W12, W22, r, exists = ell
    R = quat.quat_to_mat(q)
    ey, ex, nW = trace.sample_errors(R, w, Rd, Wd, hold)
    st = trace.update(st, k, ey, ex, nW, W11, W12, W22, r, exists, k >= k_win)
    if keep:
        hist[k, 0], hist[k, 1], hist[k, 2], hist[k, 3] = q
        hist[k, 4], hist[k, 5], hist[k, 6] = w
    if k == n_steps:
        return (q, w, F, F_cmd, dM, st, ist, est_st, t_rel, next_z, next_t, next_d, jd, n_meas,
                n_rec, outcome, n_est)
    kind, k0, k1, kappa, chim = nav
    est, ik0, ik1, eper, _ = estc
    t = k * h_us
    if t >= next_t:
        # sitl.loop.state_lost
        sR = 0.0
        for j in range(9):
            sR += R[j]
        if not (np.isfinite(sR) and np.isfinite(w[0] + w[1] + w[2])):
            outcome = NAN
        elif w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > spin2:
            outcome = DIVERGED
        if outcome != RUNNING:
            return (q, w, F, F_cmd, dM, st, ist, est_st, t_rel, next_z, next_t, next_d, jd,
                    n_meas, k + 1, outcome, n_est)
        Rb = R
        Ob = w
        fresh = True
        if est:  # sitl.runner.EstimatorSide.update: the IMU and estimator every period
            next_t = t + eper
            ist, est_st, took = estimator_lane.sense(ist, est_st, t_rel + t, q, w, F, ik0, ik1,
                                                     IMF, PER, EK, EM)
            if took:  # sitl.estimation.EstimationRecord
                er, ew = estimator_lane.errors(q, est_st[0], w, est_st[2])
                est_out[i, 0, n_est] = er
                est_out[i, 1, n_est] = ew
                n_est += 1
            fresh = t >= next_z  # the law at each Ts, on the estimate
            if fresh:
                next_z = (t // ts + 1) * ts  # fcu.math.sampling.ZeroOrderHold
                Rb = quat.quat_to_mat(est_st[0])
                Ob = est_st[2]
        else:
            next_t = (t // ts + 1) * ts  # fcu.math.sampling.ZeroOrderHold
            # sitl.navigation.Navigation.measure (4.2)-(4.5)
            if kind != streams.NAV_NONE:
                phi, chi = streams.nav_errors(kind, k0, k1, n_meas, kappa, chim)
                n_meas += 1
                Rb = vec.mm(R, so3.rodrigues(phi))
                Ob = (w[0] + chi[0], w[1] + chi[1], w[2] + chi[2])
        if fresh:  # fcu.math.controller.AttitudeController.tick
            kR, kW, c, dR, dE, a = gains
            u, ok = fk.control(Rb, Ob, Rd, Wd, dWd, robust, J, Ji, kR, kW, c, dR, dE, a, thrust,
                               fmax, k_rp, k_yaw)[6:]
            if not ok:  # the mixer refuses it: sitl.runner halts the run with NAN
                return (q, w, F, F_cmd, dM, st, ist, est_st, t_rel, next_z, next_t, next_d, jd,
                        n_meas, k + 1, NAN, n_est)
            F_cmd = sp.forces_of_controls(u, fmax)
    if table and t >= next_d:  # sitl.disturbance.Disturbance.at, kind random
        dM = (dtab[i, jd, 0], dtab[i, jd, 1], dtab[i, jd, 2])
        jd += 1
        next_d = (t // period_us + 1) * period_us
    z = (0.0, 0.0, 0.0)  # p, v: attitude only
    q, w, _, _, F = sp.rk4_step(P, q, w, z, z, F, F_cmd, dM)
    return (q, w, F, F_cmd, dM, st, ist, est_st, t_rel, next_z, next_t, next_d, jd, n_meas,
            n_rec, outcome, n_est)


@numba.njit(inline="always")
def finish_lane(i, q, w, st, n_rec, outcome, n_est, spin2, out_f, out_i
                ):  # pragma: no cover - compiled
    """Lane i's outputs from its final q, Omega, statistics st, samples recorded, outcome and
    estimation records (sitl.loop.end_state_lost)."""
    if outcome == RUNNING:
        if not (np.isfinite(q[0]) and np.isfinite(q[1]) and np.isfinite(q[2])
                and np.isfinite(q[3]) and np.isfinite(w[0]) and np.isfinite(w[1])
                and np.isfinite(w[2])):
            outcome = NAN
        elif w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > spin2:
            outcome = DIVERGED
    acc = trace.finish(st)
    for m in range(NO):
        out_f[i, m] = acc[m]
    out_i[i, 0] = n_rec
    out_i[i, 1] = outcome
    out_i[i, 2] = n_est


@numba.njit
def lane_error_stats(att, rate, n, est_stats, i):  # pragma: no cover - compiled
    """Lane i's est_stats row from its n estimation errors att[:n] (deg) and rate[:n] (deg/s),
    contiguous rows (sitl.kernels.quantiles: numpy.percentile's doubles)."""
    m = len(EST_PERCENTILES) + 1
    a = quantiles.linear_percentiles(att[:n], EST_PERCENTILES)
    r = quantiles.linear_percentiles(rate[:n], EST_PERCENTILES)
    for j in range(m):
        est_stats[i, j] = a[j]
        est_stats[i, m + j] = r[j]


@numba.njit(cache=True)
def est_stats_of(est_out, n_est, est_stats):  # pragma: no cover - compiled
    """est_stats of every lane from the lane loop's rows est_out (lanes, 2, rows) and their
    counts n_est (lane_error_stats)."""
    for i in range(est_out.shape[0]):
        lane_error_stats(est_out[i, 0], est_out[i, 1], n_est[i], est_stats, i)


@numba.njit(inline="always")
def _finish(i, S, spin2, out_f, out_i):  # pragma: no cover - compiled
    """Lane i's outputs from its state S after the run (finish_lane)."""
    finish_lane(i, S[0], S[1], S[5], S[14], S[15], S[16], spin2, out_f, out_i)


#: Lanes flown together by one _fly call (their dependency chains overlap in the core; three
#: or four together measured no faster than two, at twice the compile time).
WAYS = 2


@numba.njit(cache=True, error_model="numpy")
def _fly(i, j, n, lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2, h_us,
         n_steps, period_us, w0, EK, EM, IMF, PER, out_f, out_i, hist, keep,
         est_out):  # pragma: no cover - compiled
    """Lanes i and j (n = 2; n = 1: lane i alone) flown together, sample by sample: their
    dependency chains (RK4 stages, the law) overlap in the core; each lane's arithmetic is
    its own (the same bits alone or together). ``keep``: lane i's history into hist."""
    La = _lane(i, lf, li, w0, h_us, n_steps)
    Lb = _lane(j, lf, li, w0, h_us, n_steps)
    Sa = _start(i, La, lf, hf, EK, EM, IMF, PER, n_steps)
    Sb = _start(j, Lb, lf, hf, EK, EM, IMF, PER, n_steps)
    for k in range(n_steps + 1):
        on_a = Sa[15] == RUNNING
        on_b = n > 1 and Sb[15] == RUNNING
        if not (on_a or on_b):
            break
        if on_a:
            Sa = _sample(k, La, Sa, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, spin2,
                         h_us, n_steps, period_us, EK, EM, IMF, PER, hist, keep, est_out)
        if on_b:
            Sb = _sample(k, Lb, Sb, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, spin2,
                         h_us, n_steps, period_us, EK, EM, IMF, PER, hist, False, est_out)
    _finish(i, Sa, spin2, out_f, out_i)
    if n > 1:
        _finish(j, Sb, spin2, out_f, out_i)


@numba.njit(cache=True, error_model="numpy")
def fly_serial(lanes, lf, li, dtab, P, J, Ji, robust, thrust, fmax, k_rp, k_yaw, hf, spin2,
               h_us, n_steps, period_us, w0, EK, EM, IMF, PER, out_f, out_i, hist, keep,
               est_out):  # pragma: no cover
    """The lanes ``lanes``, WAYS at a time (_fly) one after the other on this thread;
    ``keep``: the first lane's history (q, Omega of every plant sample) into hist
    (n_steps + 1, 7), that lane flown alone (the single-vehicle loop)."""
    n = lanes.shape[0]
    m = 0
    while m < n:
        c = 1 if keep and m == 0 else min(WAYS, n - m)
        _fly(lanes[m], lanes[m + c - 1], c, lf, li, dtab, P, J, Ji, robust, thrust, fmax,
             k_rp, k_yaw, hf, spin2, h_us, n_steps, period_us, w0, EK, EM, IMF, PER, out_f,
             out_i, hist, keep and m == 0, est_out)
        m += c


@numba.njit(cache=True, error_model="numpy")
def history_trace(q_hist, w_hist, n, Rd_hist, Wd_hist, W11, W12, W22, r, exists, w0,
                  h_us):  # pragma: no cover - compiled
    """The trace accumulator of a recorded history (the reference runner's): rows 0..n-1 of
    q (n, 4), Omega (n, 3) and the command Rd (n, 9), Omega_d (n, 3)."""
    st = trace.START
    k_win = trace.window_start(w0, h_us, n - 1)
    for k in range(n):
        R = quat.quat_to_mat((q_hist[k, 0], q_hist[k, 1], q_hist[k, 2], q_hist[k, 3]))
        Rd = (Rd_hist[k, 0], Rd_hist[k, 1], Rd_hist[k, 2], Rd_hist[k, 3], Rd_hist[k, 4],
              Rd_hist[k, 5], Rd_hist[k, 6], Rd_hist[k, 7], Rd_hist[k, 8])
        Wd = (Wd_hist[k, 0], Wd_hist[k, 1], Wd_hist[k, 2])
        y, x, nW = trace.sample_errors(R, (w_hist[k, 0], w_hist[k, 1], w_hist[k, 2]), Rd, Wd,
                                       trace.is_hold(Rd, Wd))
        st = trace.update(st, k, y, x, nW, W11, W12, W22, r, exists, k >= k_win)
    return trace.finish(st)


def set_threads(n: int) -> None:
    """Use n threads for the kernels' parallel loops (at most numba's NUMBA_NUM_THREADS)."""
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def threads() -> int:
    """The threads the kernels' parallel loops (sitl.kernels.blocks, estimator_blocks) use now."""
    return numba.get_num_threads()
