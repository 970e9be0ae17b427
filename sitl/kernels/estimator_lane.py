"""The reference runner's ``--nav estimator`` in the kernels: sitl.runner.EstimatorSide's
sensing (sitl.imu's Imu.sample and fcu.math.estimator's update) as plain functions on tuples.

An estimator lane (sitl.kernels.compiled, lane_i[:, I_EST]) holds the IMU's state and the
estimator's state as tuples and, every IMU period (``I_EPER``: gcd of the gyro period and Ts,
as EstimatorSide), calls ``sense``: the realistic IMU of sitl.imu (its own functions:
``vibration``, ``due``, ``triad_read`` and the counter-based streams of the run's key
``imu:<seed>``) on the true state, then ``fcu.math.estimator.update_state`` on the gyro
sample with the accel and mag when they were sampled. The power-up draws (M, b_0 of each
triad, the rotor phases) are the Imu's own, computed by sitl.imu when the batch is set up
(sitl.campaign.batch), so the lane starts from the very numbers the reference runner's Imu
starts from. What the lane leaves out changes no number the runner reports: the barometer
(its stream is its own, so skipping it shifts no other draw), the last-value fields of the
HIL_SENSOR sample and ``power_cycle`` (a run never power-cycles). The estimator's state
carries its event counters and health flags too (``update_state``), for the summary of
``sitl run`` (sitl.kernels.ticks.replay_estimator).

The stand (sitl.estimation): ``stand`` flies EstimatorSide.stand's loop on the held state
(the initial attitude, zero rate, motors off) until the estimator is aligned and the stand
time is on the lcm(Ts, period) grid; the release time t0 then offsets the sensor clock.
"""

from __future__ import annotations

import math

import numpy as np

from fcu.math import estimator as fe
from fcu.math.quat import quat_to_mat
from fcu.math.vec import mtv
from sitl import estimation
from sitl import imu as si
from sitl.kernels import elementary, streams

#: Layout of the IMU constants tuple ``imf`` (floats; ``imu_constants``): per triad (gyro,
#: accel, mag) sig_n, sig_rw, lo, hi, lsb at 5 * triad; then the vibration (F_hover N,
#: omega_hover rad/s, accel amplitude m/s^2, blade-pass ratio, gyro amplitude rad/s), the
#: rotor senses (4), the field in NED plus the hard iron (gauss, 3), g (m/s^2).
IM_VIB, IM_SPIN, IM_MAG, IM_G = 15, 20, 24, 30
#: The stand could not align: the reference runner raises RunError (sitl.runner).
STAND_FAILED = 3
#: How long past its planned length the stand may wait for the alignment, us.
STAND_EXTRA_US = round(estimation.STAND_EXTRA_MAX_S * 1e6)


def imu_constants(imu: si.Imu) -> tuple[tuple[float, ...], tuple[int, int, int]]:
    """The batch-wide constants of an Imu (sitl.imu) for ``sense``: (``imf``, the triads'
    periods in us)."""
    f: list[float] = []
    for tr in (imu.gyro, imu.accel, imu.mag):
        f.extend((tr._sig_n, tr._sig_rw, tr._lo, tr._hi, tr._lsb))
    f.extend(imu._vib)
    f.extend(imu._spin)
    m, h = imu.mag_ned, imu._hard_iron
    f.extend((m[0], m[1], m[2], h[0], h[1], h[2], imu.config.g))
    return tuple(float(x) for x in f), (imu.gyro.period_us, imu.accel.period_us,
                                        imu.mag.period_us)


def imu_state(imu: si.Imu) -> tuple:
    """An Imu's state after power-up, as ``sense`` carries it: (M, b of gyro, accel, mag;
    rotor phases; read counts (3); next sample times (3, us); last sample time (us), whether
    there is one)."""
    return (imu.gyro.M, tuple(imu.gyro.b), imu.accel.M, tuple(imu.accel.b), imu.mag.M,
            tuple(imu.mag.b), imu._phase, 0, 0, 0, 0, 0, 0, 0, False)


def sense(ist: tuple, est: tuple, t: int, q: tuple[float, float, float, float],
          w: tuple[float, float, float], F: tuple[float, float, float, float], k0: int,
          k1: int, imf: tuple[float, ...], per: tuple[int, int, int],
          ek: tuple[float, ...], em: tuple[float, ...]) -> tuple[tuple, tuple, bool]:
    """EstimatorSide._sense at sensor time t (us) on the true attitude q, rate w (rad/s) and
    rotor forces F (N), attitude only (zero inertial acceleration): Imu.sample's gyro, accel
    and mag, then the estimator's update on a gyro sample. Returns (IMU state, estimator
    state, True when the gyro was sampled)."""
    (Mg, bg, Ma, ba, Mm, bm, ph, ng, na, nm, xg, xa, xm, lt, has_lt) = ist
    if has_lt and t > lt:
        vax, vay, vaz, vgx, vgy, ph = si.vibration(
            F, ph, (imf[IM_SPIN], imf[IM_SPIN + 1], imf[IM_SPIN + 2], imf[IM_SPIN + 3]),
            (t - lt) * 1e-6, imf[IM_VIB], imf[IM_VIB + 1], imf[IM_VIB + 2], imf[IM_VIB + 3],
            imf[IM_VIB + 4])
    else:
        vax = vay = vaz = vgx = vgy = 0.0
    took_g, xg = si.due(t, xg, per[0])
    took_a, xa = si.due(t, xa, per[1])
    took_m, xm = si.due(t, xm, per[2])
    gx = gy = gz = ax = ay = az = mx = my = mz = 0.0
    if took_g:
        base = streams.base_word(k0, k1 ^ si.SALTS[si.S_GYRO], ng)
        ng += 1
        gx, gy, gz, bg = si.triad_read(Mg, bg, w[0], w[1], w[2], vgx, vgy, 0.0, imf[0],
                                       imf[1], imf[2], imf[3], imf[4],
                                       si.read_normals(base, imf[1] > 0.0))
    if took_a or took_m:
        R = quat_to_mat(q)
        if took_a:
            f = mtv(R, (0.0, 0.0, 0.0 - imf[IM_G]))  # specific force, attitude only
            base = streams.base_word(k0, k1 ^ si.SALTS[si.S_ACCEL], na)
            na += 1
            ax, ay, az, ba = si.triad_read(Ma, ba, f[0], f[1], f[2], vax, vay, vaz, imf[5],
                                           imf[6], imf[7], imf[8], imf[9],
                                           si.read_normals(base, imf[6] > 0.0))
        if took_m:
            m = mtv(R, (imf[IM_MAG], imf[IM_MAG + 1], imf[IM_MAG + 2]))
            base = streams.base_word(k0, k1 ^ si.SALTS[si.S_MAG], nm)
            nm += 1
            mx, my, mz, bm = si.triad_read(Mm, bm, m[0] + imf[IM_MAG + 3],
                                           m[1] + imf[IM_MAG + 4], m[2] + imf[IM_MAG + 5],
                                           0.0, 0.0, 0.0, imf[10], imf[11], imf[12], imf[13],
                                           imf[14], si.read_normals(base, imf[11] > 0.0))
    if took_g:
        est, _ = fe.update_state(est, t, gx, gy, gz, took_a, ax, ay, az, took_m, mx, my, mz,
                                 ek, em)
    ist = (Mg, bg, Ma, ba, Mm, bm, ph, ng, na, nm, xg, xa, xm, t, True)
    return ist, est, took_g


def stand(ist: tuple, est: tuple, q: tuple[float, float, float, float], k0: int, k1: int,
          imf: tuple[float, ...], per: tuple[int, int, int], ek: tuple[float, ...],
          em: tuple[float, ...], period: int, grid: int, min_us: int, limit: int
          ) -> tuple[tuple, tuple, int]:
    """EstimatorSide.stand on the held attitude q (zero rate, motors off): sense every period
    (us) until t >= min_us, the estimator aligned and t on the grid (us); (IMU state,
    estimator state, the release time t0 in us, or -1 when t passed limit first)."""
    ist, est, t, _ = stand_aligned(ist, est, q, k0, k1, imf, per, ek, em, period, grid,
                                   min_us, limit)
    return ist, est, t


def stand_aligned(ist: tuple, est: tuple, q: tuple[float, float, float, float], k0: int,
                  k1: int, imf: tuple[float, ...], per: tuple[int, int, int],
                  ek: tuple[float, ...], em: tuple[float, ...], period: int, grid: int,
                  min_us: int, limit: int) -> tuple[tuple, tuple, int, int]:
    """``stand`` and the sensor time (us) of the sample after which the estimator was first
    aligned (-1: never), the stand's ``align_s`` in the summary."""
    zero = (0.0, 0.0, 0.0)
    off = (0.0, 0.0, 0.0, 0.0)
    t = 0
    aligned_at = -1
    while True:
        if t >= min_us and aligned_at >= 0 and t % grid == 0:
            return ist, est, t, aligned_at
        if t > limit:
            return ist, est, -1, aligned_at
        ist, est, _ = sense(ist, est, t, q, zero, off, k0, k1, imf, per, ek, em)
        if aligned_at < 0 and est[5]:
            aligned_at = t
        t += period


def errors(qt: tuple[float, float, float, float], qe: tuple[float, float, float, float],
           wt: tuple[float, float, float], we: tuple[float, float, float]
           ) -> tuple[float, float]:
    """One row of the estimation errors EstimatorSide records (``attitude_errors_deg`` and
    sitl.estimation.EstimationRecord.arrays' rate error, in their numpy order of operations;
    tests/unit/test_kernels_estimator.py checks the bits): the attitude error angle (deg)
    between the true qt and the estimated qe, and |we - wt| (deg/s). Plain arithmetic, no
    libm call: sitl.kernels.estimator_blocks computes it across lanes."""
    c, vx, vy, vz = fe.error_quat(qt, qe)
    dx, dy, dz = we[0] - wt[0], we[1] - wt[1], we[2] - wt[2]
    return (angle_deg(math.sqrt(vx * vx + vy * vy + vz * vz), abs(c)),
            math.degrees(math.sqrt(dx * dx + dy * dy + dz * dz)))


def angle_deg(n: float, c: float) -> float:
    """The rotation angle (deg) of an error quaternion with |vector part| n, |scalar part| c:
    2 atan2(n, c), the arctangent sitl.kernels.elementary's (plain arithmetic: vectorised
    across lanes in the kernels, the same doubles in numpy, ``attitude_errors_deg``)."""
    return math.degrees(2.0 * elementary.atan2_pos(n, c))


def attitude_errors_deg(qt: np.ndarray, qe: np.ndarray) -> np.ndarray:
    """Rotation angles (deg) between the true and estimated quaternions qt[i], qe[i] (N, 4),
    w-first: sitl.estimation.quat_angle_deg's arithmetic with ``angle_deg``'s arctangent
    (sitl.kernels.elementary.atan2_pos_array) in place of numpy's arctan2, which rounds
    differently in the last bits: the kernels' ``errors`` to the bit."""
    w = np.sum(qt * qe, axis=1)
    v = qt[:, :1] * qe[:, 1:] - qe[:, :1] * qt[:, 1:] - np.cross(qt[:, 1:], qe[:, 1:])
    n = np.linalg.norm(v, axis=1)
    return np.degrees(2.0 * elementary.atan2_pos_array(n, np.abs(w)))


#: The functions the kernels compile (with sitl.imu's and fcu.math.estimator's; vec.mtv is
#: registered here: the lane's specific force).
KERNELS = (sense, stand, stand_aligned, errors, angle_deg, mtv)
