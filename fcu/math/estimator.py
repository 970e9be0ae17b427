"""Attitude estimation from the IMU: the explicit complementary filter on SO(3) with gyro-bias
estimation of Mahony, Hamel and Pflimlin, "Nonlinear complementary filters on the special
orthogonal group", IEEE TAC 53(5), 2008, section V (the "explicit" filter with bias):

    R_hat' = R_hat (omega_y - b_hat + k_P omega_mes)^         (32a)
    b_hat' = -k_I omega_mes                                   (32b)
    omega_mes = sum_i k_i v_i x v_hat_i,  v_hat_i = R_hat^T v_0i   (32c)

with R_hat the estimate (body FRD -> NED), omega_y the gyro (rad/s, body), b_hat the gyro-bias
estimate, v_i a measured body-frame direction and v_0i its known NED direction. Here v_a is
the specific-force direction a/|a| (v_0a = -e3: up) and the magnetometer enters through its
heading error only, applied about the estimated down axis d_hat = R_hat^T e3 so that it never
tilts the estimate. (32a) is integrated in quaternion form, exactly for a rate constant over
the sample.

Policy (after PX4's attitude_estimator_q):
- the accelerometer is fused only while 0.9 g < |a| < 1.1 g (|a| low-passed), its weight
  falling linearly to zero at the edges, and falling linearly to zero with the rotation rate;
- the bias is learnt only while |omega| < 0.175 rad/s and |omega_mes| < sin(bias_error_max)
  (no wind-up during a large transient), and clamped to +-bias_max;
- initial alignment from accel (and mag when present) averaged at rest; the bias starts at the
  averaged gyro; without a magnetometer the heading is the gyro's alone (starting at 0);
- bad input (NaN/Inf/out of range) is rejected and counted, never propagated; a gyro at its
  range (clipping) or frozen marks the estimate degraded; time going backwards is refused and
  counted; a persistent accel/estimate disagreement while |a| is near g is flagged.

Plain floats on the per-sample path (no numpy); one ``update`` per IMU sample, bounded work.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from fcu.math.quat import Quat, quat_to_mat
from fcu.math.units import DEG, G0
from fcu.math.vec import Mat3, Vec3

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EstimatorConfig:
    """Gains and limits of the filter (SI: rad, s, m/s^2; the magnetometer in any unit).

    k_P: proportional gain (rad/s per unit of omega_mes) (32a); k_I: bias gain (1/s^2) (32b);
    k_a, k_m: weights of the accelerometer and magnetometer terms in omega_mes (32c);
    g: gravity (m/s^2); accel_band: fuse accel while ||a| - g| < accel_band g;
    accel_tau_s: low-pass time constant of |a| for that gate; accel_rate_max: accel weight
    reaches 0 at this rate (rad/s); bias_rate_max: learn the bias below this rate (rad/s);
    bias_max: clamp of each bias component (rad/s); bias_error_max: learn the bias only while
    |omega_mes| < sin(bias_error_max) (rad; > bias_max / k_P so a real bias is still learnt);
    gyro_range, accel_range: sensor full scale (rad/s, m/s^2); clip_fraction: a gyro axis at
    this fraction of its range is clipping;
    mag_declination, mag_inclination: the Earth field (rad; inclination positive down);
    mag_incl_tol: reject mag samples whose angle to the estimated down axis is off by more
    (rad); align_s: rest period for the initial alignment (s); align_rate_max: rest threshold
    (rad/s); dt_max: longest integration step (s), longer gaps are clamped and counted;
    disagree: accel/estimate angle (rad) that, held for disagree_s seconds while the accel is
    fused, raises ``accel_disagree``; degraded_hold_s: how long a clip keeps ``degraded``;
    frozen_n: identical consecutive gyro samples that mean a frozen sensor.
    """

    k_P: float = 1.0
    k_I: float = 0.05
    k_a: float = 1.0
    k_m: float = 0.5
    g: float = G0
    accel_band: float = 0.1
    accel_tau_s: float = 0.02
    accel_rate_max: float = 2.0
    bias_rate_max: float = 0.175
    bias_max: float = 0.05
    bias_error_max: float = 5.0 * DEG
    gyro_range: float = 2000.0 * DEG
    accel_range: float = 16.0 * G0
    clip_fraction: float = 0.98
    mag_declination: float = 0.0
    mag_inclination: float = 0.0
    mag_incl_tol: float = 15.0 * DEG
    align_s: float = 0.5
    align_rate_max: float = 0.1
    dt_max: float = 0.05
    disagree: float = 10.0 * DEG
    disagree_s: float = 1.0
    degraded_hold_s: float = 1.0
    frozen_n: int = 50

    def __post_init__(self) -> None:
        for name in ("k_P", "k_I", "k_a", "k_m", "accel_band", "accel_tau_s", "bias_max",
                     "bias_error_max",
                     "align_s", "disagree_s", "degraded_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"estimator: {name} = {v!r}: expected finite and >= 0")
        for name in ("g", "accel_rate_max", "bias_rate_max", "gyro_range", "accel_range",
                     "dt_max", "align_rate_max", "clip_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"estimator: {name} = {v!r}: expected finite and > 0")


@dataclass(slots=True)
class EstimatorCounters:
    """Event counts since construction (``reset`` counts in ``resets``, keeps the rest)."""

    samples: int = 0  # updates accepted and integrated
    rejected_gyro: int = 0  # gyro NaN/Inf/beyond range: sample dropped
    rejected_accel: int = 0  # accel NaN/Inf/beyond range: used as absent
    rejected_mag: int = 0  # mag NaN/Inf/zero: used as absent
    mag_disagree: int = 0  # mag inclination off the estimated down axis: not fused
    time_backwards: int = 0  # t_us earlier than the last accepted sample: refused
    time_repeated: int = 0  # t_us equal to the last accepted sample: refused
    gaps: int = 0  # steps longer than dt_max (clamped)
    gyro_clipped: int = 0  # samples with a gyro axis at its range
    gyro_frozen: int = 0  # times the gyro was found frozen
    accel_gated: int = 0  # accel samples present but not fused (|a| or rate gate)
    accel_disagree: int = 0  # times the persistent-disagreement flag was raised
    resets: int = 0


class AttitudeEstimator:
    """Mahony-Hamel-Pflimlin explicit complementary filter with bias (32a)-(32c)."""

    __slots__ = ("cfg", "counters", "_q", "_b", "_rate", "_t", "aligned", "_anorm",
                 "_dis_t", "accel_disagree", "_deg_until", "_frozen_n", "_last_gyro",
                 "_al", "_k", "_km")

    def __init__(self, config: EstimatorConfig = EstimatorConfig()) -> None:
        self.cfg = config
        self.counters = EstimatorCounters()
        c = config
        # The hot path's constants, unpacked once (one tuple read instead of many lookups).
        self._k = (
            c.k_P, c.k_I, c.k_a, c.k_m, c.g,
            (1.0 - c.accel_band) * c.g, (1.0 + c.accel_band) * c.g,  # |a| gate, m/s^2
            1.0 / (c.accel_band * c.g), c.accel_tau_s, 1.0 / c.accel_rate_max,
            c.bias_rate_max, c.bias_max, math.sin(c.bias_error_max) ** 2,
            c.clip_fraction * c.gyro_range, 1.05 * c.gyro_range, 1.05 * c.accel_range,
            c.dt_max, math.sin(c.disagree), c.disagree_s, int(c.degraded_hold_s * 1e6),
            c.frozen_n,
        )
        self._km = policy_constants(c)
        self._clear()

    def _clear(self) -> None:
        self._q: Quat = (1.0, 0.0, 0.0, 0.0)
        self._b: Vec3 = (0.0, 0.0, 0.0)
        self._rate: Vec3 = (0.0, 0.0, 0.0)
        self._t: int | None = None
        self.aligned = False
        self._anorm = self.cfg.g
        self._dis_t = 0.0
        self.accel_disagree = False
        self._deg_until = -1
        self._frozen_n = 0
        self._last_gyro: Vec3 = (math.nan, math.nan, math.nan)  # equal to nothing
        self._al = ALIGN_START

    def reset(self) -> None:
        """Forget the estimate and realign (HIL_SENSOR reset bit, sensor re-initialisation)."""
        self.counters.resets += 1
        self._clear()

    # ---------------------------------------------------------------------------- outputs
    @property
    def q(self) -> Quat:
        """Estimated attitude quaternion (w, x, y, z), body FRD -> NED."""
        return self._q

    @property
    def R(self) -> Mat3:
        """Estimated R_hat (row-major), body FRD -> NED."""
        return quat_to_mat(self._q)

    @property
    def rate(self) -> Vec3:
        """Bias-corrected body rate omega_y - b_hat of the last sample (rad/s)."""
        return self._rate

    @property
    def bias(self) -> Vec3:
        """Gyro-bias estimate b_hat (rad/s, body)."""
        return self._b

    @property
    def degraded(self) -> bool:
        """The gyro clipped within degraded_hold_s, or it is frozen."""
        t = self._t
        return (t is not None and t < self._deg_until) or self._frozen_n >= self.cfg.frozen_n

    @property
    def t_us(self) -> int | None:
        """Time of the last accepted sample (us)."""
        return self._t

    # ---------------------------------------------------------------------------- update
    def update(self, t_us: int, gyro: Vec3, accel: Vec3 | None = None,
               mag: Vec3 | None = None) -> bool:
        """One IMU sample: gyro (rad/s), accel specific force (m/s^2) or None, mag (any unit,
        body FRD) or None, at t_us (integer microseconds). Returns True when the estimate
        advanced (aligned and the sample accepted)."""
        cnt = self.counters
        t0 = self._t
        if t0 is not None and t_us <= t0:
            if t_us < t0:
                cnt.time_backwards += 1
            else:
                cnt.time_repeated += 1
            return False
        (kP, kI, ka, km, g, g_lo, g_hi, band_inv, tau, rate_inv, bias_rate, bias_max,
         berr2, clip, grange, arange, dt_max, sin_dis, dis_s, hold_us, frozen_n) = self._k
        gx, gy, gz = gyro
        # in_range and mag_valid, written out (no calls on the interpreted hot path).
        if not (-grange <= gx <= grange and -grange <= gy <= grange and -grange <= gz <= grange):
            cnt.rejected_gyro += 1
            return False
        if accel is not None:
            ax, ay, az = accel
            if not (-arange <= ax <= arange and -arange <= ay <= arange
                    and -arange <= az <= arange):
                cnt.rejected_accel += 1
                accel = None
        if mag is not None:
            mx, my, mz = mag
            if not (0.0 < mx * mx + my * my + mz * mz < math.inf):
                cnt.rejected_mag += 1
                mag = None
        # Sensor health: clipping and frozen output (degrade, keep integrating).
        if gx >= clip or gx <= -clip or gy >= clip or gy <= -clip or gz >= clip or gz <= -clip:
            cnt.gyro_clipped += 1
            self._deg_until = t_us + hold_us
        last = self._last_gyro
        if gx == last[0] and gy == last[1] and gz == last[2]:
            self._frozen_n += 1
            if self._frozen_n == frozen_n:
                cnt.gyro_frozen += 1
        else:
            self._frozen_n = 0
            self._last_gyro = (gx, gy, gz)
        self._t = t_us
        if t0 is None or not self.aligned:
            self._align(t_us, gyro, accel, mag)
            return False
        dt = (t_us - t0) * 1e-6
        if dt > dt_max:
            cnt.gaps += 1
            dt = dt_max
        # ``advance``, written out (one call less on the interpreted hot path).
        k = self._k
        has_a = accel is not None
        q0 = self._q
        (ox, oy, oz, spin, dx, dy, dz, ex, ey, ez, anf, wa,
         off) = correction(q0, self._b, self._anorm, dt, gx, gy, gz, has_a,
                           accel if accel is not None else _ZERO, k)
        if has_a:
            self._anorm = anf
            if wa > 0.0:
                if off:
                    self._dis_t += dt
                    if self._dis_t >= dis_s and not self.accel_disagree:
                        self.accel_disagree = True
                        cnt.accel_disagree += 1
                elif self._dis_t:
                    self._dis_t = 0.0
                    self.accel_disagree = False
            else:
                cnt.accel_gated += 1
        if mag is not None:
            ex, ey, ez, mag_used = mag_term(q0[0], q0[1], q0[2], q0[3], dx, dy, dz, mag[0],
                                            mag[1], mag[2], ex, ey, ez, self._km)
            if not mag_used:
                cnt.mag_disagree += 1
        # ``integrate``, written out (one call less on the interpreted hot path)
        bx, by, bz, rx, ry, rz, th = integrate_rate(self._b, ox, oy, oz, spin, ex, ey, ez, dt, k)
        sh = ch = 0.0
        if th > 1e-12:
            sh, ch = math.sin(0.5 * th), math.cos(0.5 * th)
        q, ok = integrate_rotate(q0, rx, ry, rz, th, sh, ch, dt)
        self._b = (bx, by, bz)
        self._rate = (ox, oy, oz)
        if not ok:  # cannot happen with finite, range-checked inputs
            self.reset()
            return False
        self._q = q
        cnt.samples += 1
        return True

    def _align(self, t_us: int, gyro: Vec3, accel: Vec3 | None, mag: Vec3 | None) -> None:
        """Accumulate a rest period; then set R_hat from the averaged accel (and mag) and b_hat
        from the averaged gyro (``align_add``, ``align_finish``)."""
        if accel is None:
            return
        has_m = mag is not None
        m = mag if mag is not None else _ZERO
        al, ready = align_add(self._al, t_us, gyro[0], gyro[1], gyro[2], accel[0], accel[1],
                              accel[2], has_m, m[0], m[1], m[2], self._km)
        self._al = al
        if not ready:
            return
        self._q, self._b, mag_ok = align_finish(al, self._km)
        if not mag_ok:  # a field that disagrees with gravity: heading from the gyro alone
            self.counters.mag_disagree += 1
        self.aligned = True


_ZERO: Vec3 = (0.0, 0.0, 0.0)
#: The alignment accumulator before its first sample: (started, t0 us, n, sum of gyro (3),
#: of accel (3), of mag (3), mag samples).
ALIGN_START = (False, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)


def policy_constants(c: EstimatorConfig) -> tuple[float, ...]:
    """The constants of the magnetometer term and the alignment (AttitudeEstimator._km):
    k_m, declination, inclination, its tolerance (rad), align_s (s), align_rate_max^2,
    the |a| gate (m/s^2, low and high), bias_max (rad/s)."""
    return (c.k_m, c.mag_declination, c.mag_inclination, c.mag_incl_tol, c.align_s,
            c.align_rate_max ** 2, (1.0 - c.accel_band) * c.g, (1.0 + c.accel_band) * c.g,
            c.bias_max)


def in_range(x: float, y: float, z: float, lim: float) -> bool:
    """Each component within +-lim. NaN fails every comparison, so this also rejects NaN
    and Inf."""
    return -lim <= x <= lim and -lim <= y <= lim and -lim <= z <= lim


def mag_valid(x: float, y: float, z: float) -> bool:
    """A usable magnetometer sample: finite and not zero."""
    return 0.0 < x * x + y * y + z * z < math.inf


def align_add(al: tuple, t_us: int, gx: float, gy: float, gz: float, ax: float, ay: float,
              az: float, has_m: bool, mx: float, my: float, mz: float,
              km: tuple[float, ...]) -> tuple[tuple, bool]:
    """One sample with an accel of the alignment's rest period (ALIGN_START's accumulator):
    restart when moving (|gyro| above align_rate_max, |a| outside the gate), else add;
    (the accumulator, True when align_s has passed since the period began)."""
    an = math.sqrt(ax * ax + ay * ay + az * az)
    if gx * gx + gy * gy + gz * gz > km[5] or not km[6] < an < km[7]:
        return (True, t_us, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0), False
    started, t0, n, sgx, sgy, sgz, sax, say, saz, smx, smy, smz, mn = al
    if not started:
        t0, n, sgx, sgy, sgz, sax, say, saz, smx, smy, smz, mn = (
            t_us, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
    sgx += gx
    sgy += gy
    sgz += gz
    sax += ax
    say += ay
    saz += az
    if has_m:
        smx += mx
        smy += my
        smz += mz
        mn += 1
    out = (True, t0, n + 1, sgx, sgy, sgz, sax, say, saz, smx, smy, smz, mn)
    return out, (t_us - t0) * 1e-6 >= km[4]


def align_finish(al: tuple, km: tuple[float, ...]) -> tuple[Quat, Vec3, bool]:
    """The alignment of an accumulated rest period: R_hat from the averaged accel (roll,
    pitch) and mag (yaw; 0 without a mag or when its dip disagrees with the inclination),
    b_hat the averaged gyro clamped to +-bias_max; (q, b_hat, mag agreed or absent)."""
    _, _, n, sgx, sgy, sgz, sax, say, saz, smx, smy, smz, mn = al
    a0, a1, a2 = sax / n, say / n, saz / n
    roll = math.atan2(-a1, -a2)
    pitch = math.atan2(a0, math.hypot(a1, a2))
    yaw = 0.0
    mag_ok = True
    if mn:
        m0, m1, m2 = smx / mn, smy / mn, smz / mn
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        # level the field: m_l = Ry(pitch) Rx(roll) m; its azimuth is declination - yaw
        my_l = cr * m1 - sr * m2
        mx_l = cp * m0 + sp * (sr * m1 + cr * m2)
        mz_l = -sp * m0 + cp * (sr * m1 + cr * m2)
        dip = math.atan2(mz_l, math.hypot(mx_l, my_l))
        if abs(dip - km[2]) <= km[3] and (mx_l != 0.0 or my_l != 0.0):
            yaw = km[1] - math.atan2(my_l, mx_l)
        else:
            mag_ok = False
    lim = km[8]
    b = (min(lim, max(-lim, sgx / n)), min(lim, max(-lim, sgy / n)),
         min(lim, max(-lim, sgz / n)))
    return euler_to_quat(roll, pitch, yaw), b, mag_ok


def mag_term(w: float, x: float, y: float, z: float, dx: float, dy: float, dz: float,
             mx: float, my: float, mz: float, ex: float, ey: float, ez: float,
             km: tuple[float, ...]) -> tuple[float, float, float, bool]:
    """omega_mes plus the heading-only magnetometer term: the heading error of the field
    in the estimated NED frame (estimate q = (w, x, y, z)), about the estimated down axis
    d_hat (32c, projected); (omega_mes, False when the field's inclination is off by more
    than the tolerance: not fused)."""
    mn = math.sqrt(mx * mx + my * my + mz * mz)
    # inclination check: angle of m to the estimated down axis against the expected one
    if abs(math.asin(max(-1.0, min(1.0, (mx * dx + my * dy + mz * dz) / mn)))
           - km[2]) > km[3]:
        return ex, ey, ez, False
    # first two rows of R_hat applied to m: the field in the estimated NED frame
    n0 = (1.0 - 2.0 * (y * y + z * z)) * mx + 2.0 * (x * y - w * z) * my \
        + 2.0 * (x * z + w * y) * mz
    n1 = 2.0 * (x * y + w * z) * mx + (1.0 - 2.0 * (x * x + z * z)) * my \
        + 2.0 * (y * z - w * x) * mz
    if n0 * n0 + n1 * n1 < 1e-6 * mn * mn:  # field along the vertical: no heading
        return ex, ey, ez, True
    e = km[1] - math.atan2(n1, n0)  # azimuth of the field in NED
    e = (e + math.pi) % _TWO_PI - math.pi
    k = km[0] * e
    return ex + k * dx, ey + k * dy, ez + k * dz, True


def advance(q: Quat, b: Vec3, anorm: float, dt: float, gx: float, gy: float, gz: float,
            has_a: bool, accel: Vec3, has_m: bool, mag: Vec3, k: tuple[float, ...],
            km: tuple[float, ...]
            ) -> tuple[Quat, Vec3, Vec3, float, float, bool, bool, bool]:
    """One aligned update of a range-checked sample over dt (s): ``correction`` (accel),
    ``mag_term`` (when has_m) and ``integrate``. Returns (q, b_hat, omega_y - b_hat, the new
    low-passed |a|, the accel weight, the accel disagreement test, the mag fused or absent,
    ok: False when the quaternion left its bounds: the caller resets)."""
    (ox, oy, oz, spin, dx, dy, dz, ex, ey, ez, anf, wa,
     off) = correction(q, b, anorm, dt, gx, gy, gz, has_a, accel, k)
    mag_used = True
    if has_m:
        ex, ey, ez, mag_used = mag_term(q[0], q[1], q[2], q[3], dx, dy, dz, mag[0], mag[1],
                                        mag[2], ex, ey, ez, km)
    q2, b2, ok = integrate(q, b, ox, oy, oz, spin, ex, ey, ez, dt, k)
    return q2, b2, (ox, oy, oz), anf, wa, off, mag_used, ok


def correction(q: Quat, b: Vec3, anorm: float, dt: float, gx: float, gy: float, gz: float,
               has_a: bool, accel: Vec3, k: tuple[float, ...]
               ) -> tuple[float, float, float, float, float, float, float, float, float, float,
                          float, float, bool]:
    """The accelerometer part of one update (32c) for estimate q, bias b, low-passed |a|
    anorm, step dt (s), gyro (gx, gy, gz) and, when has_a, a range-checked accel; k the
    estimator's constants (AttitudeEstimator._k). Returns (omega_y - b_hat (3), |omega_y -
    b_hat|, d_hat = R_hat^T e3 (3), omega_mes (3), the new anorm, the accel weight, the
    disagreement test). Plain floats: compiled into sitl.kernels.compiled too."""
    (kP, kI, ka, km, g, g_lo, g_hi, band_inv, tau, rate_inv, bias_rate, bias_max,
     berr2, clip, grange, arange, dt_max, sin_dis, dis_s, hold_us, frozen_n) = k
    w, x, y, z = q
    bx, by, bz = b
    ox, oy, oz = gx - bx, gy - by, gz - bz  # omega_y - b_hat
    spin = math.sqrt(ox * ox + oy * oy + oz * oz)
    # d_hat = R_hat^T e3: the estimated down axis in the body (third row of R_hat).
    dx = 2.0 * (x * z - w * y)
    dy = 2.0 * (y * z + w * x)
    dz = 1.0 - 2.0 * (x * x + y * y)
    ex = ey = ez = 0.0  # omega_mes (32c)
    anf = anorm
    wa = 0.0
    off = False
    if has_a:
        ax, ay, az = accel
        an = math.sqrt(ax * ax + ay * ay + az * az)
        anf = anorm + dt / (tau + dt) * (an - anorm)
        if g_lo < anf < g_hi and an > 0.0:
            wa = (1.0 - abs(anf - g) * band_inv) * (1.0 - spin * rate_inv)
        if wa > 0.0:
            # k_a w (v_a x v_hat_a), v_a = a / |a|, v_hat_a = R_hat^T (-e3) = -d_hat (32c)
            sa = -ka * wa / an
            ex = sa * (ay * dz - az * dy)
            ey = sa * (az * dx - ax * dz)
            ez = sa * (ax * dy - ay * dx)
            # persistent disagreement: angle(v_a, v_hat_a) > disagree for disagree_s
            off = (ax * dx + ay * dy + az * dz > 0.0
                   or ex * ex + ey * ey + ez * ez > (sin_dis * ka * wa) ** 2)
    return ox, oy, oz, spin, dx, dy, dz, ex, ey, ez, anf, wa, off


def integrate(q: Quat, b: Vec3, ox: float, oy: float, oz: float, spin: float, ex: float,
              ey: float, ez: float, dt: float, k: tuple[float, ...]
              ) -> tuple[Quat, Vec3, bool]:
    """The bias (32b) and attitude (32a) updates of one sample: (q, b_hat, ok); ok False
    when the quaternion left 0.5 < |q|^2 < 2 (the caller resets; q is then unchanged).
    Plain floats: compiled into sitl.kernels.compiled too; ``integrate_rate``, the half
    angle's sine and cosine, ``integrate_rotate`` (sitl.kernels.estimator_blocks takes the
    two libm calls between them out of its vectorised loops)."""
    bx, by, bz, rx, ry, rz, th = integrate_rate(b, ox, oy, oz, spin, ex, ey, ez, dt, k)
    sh = ch = 0.0
    if th > 1e-12:
        sh, ch = math.sin(0.5 * th), math.cos(0.5 * th)
    q2, ok = integrate_rotate(q, rx, ry, rz, th, sh, ch, dt)
    return (q2 if ok else q), (bx, by, bz), ok


def integrate_rate(b: Vec3, ox: float, oy: float, oz: float, spin: float, ex: float,
                   ey: float, ez: float, dt: float, k: tuple[float, ...]
                   ) -> tuple[float, float, float, float, float, float, float]:
    """``integrate``'s first part: the bias update (32b), clamped, and the rotation rate of
    (32a) with the angle it turns through in dt: (b_hat (3), rate (3) rad/s, angle rad)."""
    (kP, kI, ka, km, g, g_lo, g_hi, band_inv, tau, rate_inv, bias_rate, bias_max,
     berr2, clip, grange, arange, dt_max, sin_dis, dis_s, hold_us, frozen_n) = k
    bx, by, bz = b
    # (32b): learn the bias only at low rates and while the correction is small (a large
    # transient, e.g. after a jump, would wind the integrator up); clamp.
    if spin < bias_rate and ex * ex + ey * ey + ez * ez < berr2:
        kb = kI * dt
        bx = min(bias_max, max(-bias_max, bx - kb * ex))
        by = min(bias_max, max(-bias_max, by - kb * ey))
        bz = min(bias_max, max(-bias_max, bz - kb * ez))
    # (32a): R_hat' = R_hat (omega_y - b_hat + k_P omega_mes)^
    rx, ry, rz = ox + kP * ex, oy + kP * ey, oz + kP * ez
    return bx, by, bz, rx, ry, rz, math.sqrt(rx * rx + ry * ry + rz * rz) * dt


def integrate_rotate(q: Quat, rx: float, ry: float, rz: float, th: float, sh: float,
                     ch: float, dt: float) -> tuple[Quat, bool]:
    """``integrate``'s second part: (32a) integrated exactly for the rate r constant over dt,
    q <- q (x) (cos(th/2), sin(th/2) r/|r|), given sh = sin(th/2) and ch = cos(th/2) (unused
    when th <= 1e-12); (q normalised, ok: False when |q|^2 left (0.5, 2))."""
    w, x, y, z = q
    s = 0.5 * dt
    c = 1.0
    if th > 1e-12:
        s = sh * dt / th
        c = ch
    px, py, pz = s * rx, s * ry, s * rz
    nw = w * c - x * px - y * py - z * pz
    nx = w * px + x * c + y * pz - z * py
    ny = w * py - x * pz + y * c + z * px
    nz = w * pz + x * py - y * px + z * c
    n = nw * nw + nx * nx + ny * ny + nz * nz
    ok = 0.5 < n < 2.0
    n = 1.0 / math.sqrt(n)
    if nw < 0.0:
        n = -n
    return (nw * n, nx * n, ny * n, nz * n), ok


def accel_policy(has_a: bool, anf: float, wa: float, off: bool, dt: float, anorm: float,
                 dis_t: float, disagree: bool, dis_s: float
                 ) -> tuple[float, float, bool, bool, bool]:
    """The accelerometer's bookkeeping after one aligned update (``correction``'s anf, wa,
    off): (the low-passed |a|, the disagreement time s, the accel_disagree flag, whether the
    sample was gated, whether the flag was raised now)."""
    gated = raised = False
    if has_a:
        anorm = anf
        if wa > 0.0:
            if off:
                dis_t += dt
                if dis_t >= dis_s and not disagree:
                    disagree = True
                    raised = True
            elif dis_t:
                dis_t = 0.0
                disagree = False
        else:
            gated = True
    return anorm, dis_t, disagree, gated, raised


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion (w >= 0) of R = exp(yaw e3) exp(pitch e2) exp(roll e1) (ZYX), angles in rad."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


#: The event counters in a state tuple's health part (``update_state``), in
#: EstimatorCounters' field order (C_* their indices).
COUNTERS = tuple(f.name for f in fields(EstimatorCounters))
C_SAMPLES, C_REJ_GYRO = COUNTERS.index("samples"), COUNTERS.index("rejected_gyro")
C_REJ_ACCEL, C_REJ_MAG = COUNTERS.index("rejected_accel"), COUNTERS.index("rejected_mag")
C_MAG_DISAGREE, C_GAPS = COUNTERS.index("mag_disagree"), COUNTERS.index("gaps")
C_BACKWARDS, C_REPEATED = COUNTERS.index("time_backwards"), COUNTERS.index("time_repeated")
C_CLIPPED, C_FROZEN = COUNTERS.index("gyro_clipped"), COUNTERS.index("gyro_frozen")
C_GATED, C_DISAGREE = COUNTERS.index("accel_gated"), COUNTERS.index("accel_disagree")
C_RESETS = COUNTERS.index("resets")
NO_COUNTS = (0,) * len(COUNTERS)


def bump(c: tuple[int, ...], i: int) -> tuple[int, ...]:
    """The 13 counters c (COUNTERS; a test checks there are 13) with counter i one up (no
    tuple slicing: i need not be a compile-time constant in the compiled SITL)."""
    return (c[0] + (i == 0), c[1] + (i == 1), c[2] + (i == 2), c[3] + (i == 3),
            c[4] + (i == 4), c[5] + (i == 5), c[6] + (i == 6), c[7] + (i == 7),
            c[8] + (i == 8), c[9] + (i == 9), c[10] + (i == 10), c[11] + (i == 11),
            c[12] + (i == 12))


def cleared_state(g: float, counts: tuple[int, ...]) -> tuple:
    """The estimator's state before its first sample, keeping the event counts ``counts``
    (AttitudeEstimator._clear): (q, b_hat, rate, t_us of the last accepted sample, whether
    there is one, aligned, low-passed |a| (m/s^2, starting at g), the alignment accumulator,
    the health: (counters, degraded until t_us, identical gyro samples in a row, the last
    gyro (rad/s), whether there is one, accel-disagreement time (s), accel_disagree))."""
    return ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, False, False, g,
            ALIGN_START, (counts, -1, 0, (0.0, 0.0, 0.0), False, 0.0, False))


def initial_state(g: float) -> tuple:
    """The state of a new estimator (``cleared_state`` with no events counted)."""
    return cleared_state(g, NO_COUNTS)


def state_degraded(st: tuple, frozen_n: int) -> bool:
    """AttitudeEstimator.degraded of a state tuple: the gyro clipped within the hold, or
    frozen_n identical samples in a row."""
    hl = st[8]
    return (st[4] and st[3] < hl[1]) or hl[2] >= frozen_n


def update_state(st: tuple, t_us: int, gx: float, gy: float, gz: float, has_a: bool,
                 ax: float, ay: float, az: float, has_m: bool, mx: float, my: float,
                 mz: float, k: tuple[float, ...], km: tuple[float, ...]) -> tuple[tuple, bool]:
    """``AttitudeEstimator.update`` on a state tuple (``initial_state``), for the compiled
    SITL: the same policy (time order, range checks, alignment, the dt clamp, ``advance``,
    the reset when the quaternion leaves its bounds), the same event counters and health
    flags (clipping, frozen gyro, accel disagreement). Returns (the state, True when the
    estimate advanced); tests/unit/test_estimator_state.py checks it against the class
    sample by sample."""
    q, b, rate, t0, has_t, aligned, anorm, al, hl = st
    cnt, deg_until, n_same, last, has_last, dis_t, disagree = hl
    if has_t and t_us <= t0:
        cnt = bump(cnt, C_BACKWARDS if t_us < t0 else C_REPEATED)
        return (q, b, rate, t0, has_t, aligned, anorm, al,
                (cnt, deg_until, n_same, last, has_last, dis_t, disagree)), False
    if not in_range(gx, gy, gz, k[14]):
        return (q, b, rate, t0, has_t, aligned, anorm, al,
                (bump(cnt, C_REJ_GYRO), deg_until, n_same, last, has_last, dis_t,
                 disagree)), False
    if has_a and not in_range(ax, ay, az, k[15]):
        has_a = False
        cnt = bump(cnt, C_REJ_ACCEL)
    if has_m and not mag_valid(mx, my, mz):
        has_m = False
        cnt = bump(cnt, C_REJ_MAG)
    clip = k[13]  # sensor health: clipping and frozen output (degrade, keep integrating)
    if gx >= clip or gx <= -clip or gy >= clip or gy <= -clip or gz >= clip or gz <= -clip:
        cnt = bump(cnt, C_CLIPPED)
        deg_until = t_us + int(k[19])
    if has_last and gx == last[0] and gy == last[1] and gz == last[2]:
        n_same += 1
        if n_same == k[20]:
            cnt = bump(cnt, C_FROZEN)
    else:
        n_same = 0
        last = (gx, gy, gz)
        has_last = True
    if not has_t or not aligned:
        if has_a:
            al, ready = align_add(al, t_us, gx, gy, gz, ax, ay, az, has_m, mx, my, mz, km)
            if ready:
                q, b, mag_ok = align_finish(al, km)
                if not mag_ok:
                    cnt = bump(cnt, C_MAG_DISAGREE)
                aligned = True
        return (q, b, rate, t_us, True, aligned, anorm, al,
                (cnt, deg_until, n_same, last, has_last, dis_t, disagree)), False
    dt = (t_us - t0) * 1e-6
    if dt > k[16]:
        cnt = bump(cnt, C_GAPS)
        dt = k[16]
    q2, b2, rate2, anf, wa, off, mag_used, ok = advance(q, b, anorm, dt, gx, gy, gz, has_a,
                                                        (ax, ay, az), has_m, (mx, my, mz),
                                                        k, km)
    anorm, dis_t, disagree, gated, raised = accel_policy(has_a, anf, wa, off, dt, anorm, dis_t,
                                                         disagree, k[18])
    if raised:
        cnt = bump(cnt, C_DISAGREE)
    if gated:
        cnt = bump(cnt, C_GATED)
    if not mag_used:
        cnt = bump(cnt, C_MAG_DISAGREE)
    if not ok:  # AttitudeEstimator.reset
        return cleared_state(k[4], bump(cnt, C_RESETS)), False
    return (q2, b2, rate2, t_us, True, True, anorm, al,
            (bump(cnt, C_SAMPLES), deg_until, n_same, last, has_last, dis_t, disagree)), True


def error_quat(qa: Quat, qb: Quat) -> Quat:
    """conj(qa) (x) qb (w-first): the rotation from qa to qb in qa's body frame."""
    aw, ax, ay, az = qa
    bw, bx, by, bz = qb
    return (aw * bw + ax * bx + ay * by + az * bz, aw * bx - ax * bw - (ay * bz - az * by),
            aw * by - ay * bw - (az * bx - ax * bz), aw * bz - az * bw - (ax * by - ay * bx))


def rotvec_between(qa: Quat, qb: Quat) -> Vec3:
    """Rotation vector phi (rad, body of qa) with R_b = R_a exp(hat(phi)), for unit
    quaternions qa, qb (w-first): the error z of (4.2) when qa is the truth, qb the estimate
    (sitl.estimation's measurement error of a run on the estimator)."""
    w, x, y, z = error_quat(qa, qb)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


#: The functions the SITL's kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (correction, integrate, integrate_rate, integrate_rotate, accel_policy, in_range,
           mag_valid, align_add, align_finish, mag_term, advance, euler_to_quat, error_quat,
           rotvec_between, bump, cleared_state, initial_state, state_degraded, update_state)
