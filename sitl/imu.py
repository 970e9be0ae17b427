"""A datasheet-style MEMS IMU: gyro, accelerometer, magnetometer and barometer synthesised from
the plant's true state, each at its own rate, for HIL_SENSOR.

Per axis, for a true value x (body FRD), the part reads

    y = Q( sat( M x + b_0 + b_rw(t) + n + v(t) ) )

- M = (I + S) (I + C): scale-factor error S (diagonal) and cross-axis sensitivity C (off
  diagonal), drawn once at power-up within the datasheet tolerances;
- b_0: turn-on bias, drawn once at power-up, uniform within the datasheet tolerance;
- b_rw: in-run bias random walk, b_rw += K sqrt(dt) N(0, 1) per sample (K in unit/sqrt(s));
- n: white noise of density N (unit/sqrt(Hz)) over the output bandwidth B: sigma = N sqrt(B);
- v: motor vibration (``Vibration``): per rotor a once-per-revolution imbalance force rotating
  in the rotor plane, amplitude proportional to the rotor force (imbalance ~ omega^2 ~ F), plus
  a blade-pass (2/rev) component along the body z axis; the rotor speed follows the rotor force,
  omega_i = omega_hover sqrt(F_i / F_hover), and each rotor's phase is integrated sample by sample;
- sat: range saturation (+-2000 deg/s, +-16 g), Q: quantisation to the output LSB.

The accelerometer reads specific force honestly, f = R^T (a_inertial - g e3) in FRD (NED
gravity g e3): in free flight that is thrust and drag along the body; on a stand or in the
attitude-only plant (CG held, a_inertial = 0) it reads -R^T g e3. The magnetometer reads
R^T m_ned for the Earth field given by intensity (uT), inclination and declination, output in
gauss (MAVLink); the barometer reads ISA pressure at the altitude with white noise.

Defaults are TDK InvenSense ICM-42688-P (gyro, accel), PNI RM3100 (magnetometer) and TE
MS5611-01BA03 (barometer) datasheet figures; docs/estimator.md cites them. The in-run bias random
walks are not datasheet figures (the parts do not specify them) and are marked as assumed.

Each ``sample`` call returns the HIL_SENSOR fields with ``fields_updated`` bits for what was
sampled at that time (0-2 accel, 3-5 gyro, 6-8 mag, 9 abs_pressure, 11 pressure_alt,
12 temperature, 31 reset after ``power_cycle``). Plain floats on the per-sample path; seeded.

One source for the CPython SITL and the compiled kernels (sitl.kernels.compiled): the
per-sample arithmetic is a set of plain scalar functions on floats and tuples (``power_up``,
``triad_read``, ``vibration``, ``due``, ``baro_read``; KERNELS lists those numba compiles),
and every random number is a counter-based draw (sitl.kernels.streams) of the run's key
``stream_key("imu:<seed>")``: a draw is a pure function of (key, stream, measurement n,
draw j), so the interpreter and numba produce the same numbers, and a sensor's numbers do not
depend on which other sensors were sampled (the kernels skip the barometer). Streams (the
key's second word xor-ed with the stream's salt, ``SALTS``): S_POWER (n = the power-up count,
0 at construction; draws 0-11 the gyro's scale, cross-axis and bias, 16-27 the
accelerometer's, 32-43 the magnetometer's, 48-51 the rotor phases), S_GYRO, S_ACCEL, S_MAG,
S_BARO (n = the sensor's read count since construction, never reset). Gaussian numbers are
Box-Muller pairs of two uniform draws (``normal_pair``): r = sqrt(-2 ln u1), a = 2 pi u2,
(r cos a, r sin a), |N| < 6.8 (u1 >= 2^-33). The logarithm, sine and cosine here (noise and
vibration) are sitl.kernels.elementary's, in plain arithmetic: libm calls would keep the
kernels' loops over lanes from vectorising, and a vector libm would round differently.
Rotor phases are kept in turns, in [0, 1).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from fcu.math.quat import quat_to_mat
from fcu.math.units import DEG, G0
from fcu.math.vec import Vec3, mtv
from sitl.kernels import elementary, streams
from sitl.navigation import (
    FIELDS_ACCEL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    ImuSample,
    isa_pressure_hpa,
    isa_temperature_c,
)
from sitl.plant import ROTORS, PlantState

#: HIL_SENSOR.fields_updated bit 31: the sensors were reset (power cycle, re-initialisation).
FIELDS_RESET = 1 << 31

UT_PER_GAUSS = 100.0  # 1 gauss = 100 uT
_TWO_PI = 2.0 * math.pi

#: The IMU's streams (module docstring) and their salts (xor-ed into the key's second word).
S_POWER, S_GYRO, S_ACCEL, S_MAG, S_BARO = 0, 1, 2, 3, 4
SALTS = (0x3C6EF372, 0xA54FF53A, 0x510E527F, 0x9B05688C, 0x1F83D9AB)
#: First power-up draw of each triad (S_POWER) and of the rotor phases.
J_POWER = {S_GYRO: 0, S_ACCEL: 16, S_MAG: 32}
J_PHASE = 48


@dataclass(frozen=True)
class AxisModel:
    """Datasheet figures of one triad (3 axes of one sensor), in the sensor's SI unit u
    (rad/s for a gyro, m/s^2 for an accelerometer, gauss for a magnetometer).

    noise_density (u/sqrt(Hz)), bandwidth_hz (output noise bandwidth, Hz), bias_turn_on (u,
    +- per axis), bias_random_walk (u/sqrt(s)), scale_error (fraction, +- per axis),
    cross_axis (fraction, +- per off-diagonal term), full_scale (u, +-; 0: no saturation),
    lsb (u per count; 0: no quantisation), rate_hz (output data rate).
    """

    noise_density: float
    bandwidth_hz: float
    bias_turn_on: float
    bias_random_walk: float
    scale_error: float
    cross_axis: float
    full_scale: float
    lsb: float
    rate_hz: float


#: ICM-42688-P gyro (DS-000347): rate noise 0.0028 deg/s/sqrt(Hz); ZRO +-0.5 deg/s; sensitivity
#: tolerance +-0.5 %; cross-axis +-1.25 %; FS +-2000 deg/s at 16.4 LSB/(deg/s). Random walk
#: assumed (5e-5 rad/s/sqrt(s)); bandwidth: ODR/2 at 1 kHz.
ICM42688_GYRO = AxisModel(
    noise_density=0.0028 * DEG, bandwidth_hz=500.0, bias_turn_on=0.5 * DEG,
    bias_random_walk=5e-5, scale_error=0.005, cross_axis=0.0125,
    full_scale=2000.0 * DEG, lsb=DEG / 16.4, rate_hz=1000.0)

#: ICM-42688-P accelerometer (DS-000347): noise 70 ug/sqrt(Hz); zero-g offset +-20 mg;
#: sensitivity tolerance +-0.5 %; cross-axis +-1 %; FS +-16 g at 2048 LSB/g. Random walk assumed
#: (2e-4 m/s^2/sqrt(s)); bandwidth ODR/2 at 1 kHz.
ICM42688_ACCEL = AxisModel(
    noise_density=70e-6 * G0, bandwidth_hz=500.0, bias_turn_on=0.020 * G0,
    bias_random_walk=2e-4, scale_error=0.005, cross_axis=0.01,
    full_scale=16.0 * G0, lsb=G0 / 2048.0, rate_hz=1000.0)

#: PNI RM3100 at cycle count 200: noise 15 nT, gain 75 LSB/uT, range +-800 uT, linearity
#: +-0.5 % (used as the scale error); no turn-on bias (the sensor itself has no offset; the
#: vehicle's hard iron is ``Magnetometer.hard_iron_ut``). Cross-axis assumed 0.5 %.
#: Noise given as an RMS per sample: noise_density = rms / sqrt(bandwidth).
RM3100_MAG = AxisModel(
    noise_density=0.015 / UT_PER_GAUSS / math.sqrt(50.0), bandwidth_hz=50.0, bias_turn_on=0.0,
    bias_random_walk=0.0, scale_error=0.005, cross_axis=0.005,
    full_scale=800.0 / UT_PER_GAUSS, lsb=1.0 / 75.0 / UT_PER_GAUSS, rate_hz=100.0)


@dataclass(frozen=True)
class BaroModel:
    """Barometer: pressure noise (hPa RMS per sample), resolution (hPa), rate (Hz).
    Defaults: MS5611-01BA03 at OSR 4096, resolution RMS 0.012 mbar, output in 0.01 mbar."""

    noise_hpa: float = 0.012
    lsb_hpa: float = 0.01
    rate_hz: float = 50.0


@dataclass(frozen=True)
class Vibration:
    """Motor vibration at the IMU, per rotor at the hover force (scaled by F_i / F_hover).

    accel_mps2: amplitude of the 1/rev imbalance in the body x-y plane (m/s^2); gyro_rps: the
    same on the gyro (rad/s, about body x and y); blade_pass: amplitude of the 2/rev component on
    body z relative to the 1/rev one; hover_rotor_rps: rotor speed at hover (rad/s); hover_force_n:
    rotor force at hover (N). Defaults: a well-mounted 250-450 mm quad (about 2 m/s^2 RMS per
    axis at hover, PX4's "good" vibration level is below ~3 m/s^2 RMS per axis).
    """

    accel_mps2: float = 1.5
    gyro_rps: float = 0.02
    blade_pass: float = 0.5
    hover_rotor_rps: float = 2.0 * math.pi * 120.0
    hover_force_n: float = 1.0


@dataclass(frozen=True)
class EarthField:
    """Local Earth magnetic field: total intensity (uT), inclination (rad, positive down) and
    declination (rad, east of true north). Default: 23 uT, -36 deg, -8.5 deg (about Buenos
    Aires, where the thesis was written)."""

    intensity_ut: float = 23.0
    inclination: float = -36.0 * DEG
    declination: float = -8.5 * DEG

    def ned_gauss(self) -> Vec3:
        """The field in NED, gauss."""
        h = self.intensity_ut / UT_PER_GAUSS
        ci = math.cos(self.inclination)
        return (h * ci * math.cos(self.declination), h * ci * math.sin(self.declination),
                h * math.sin(self.inclination))


@dataclass(frozen=True)
class ImuConfig:
    """The whole sensor set. home_alt_m: altitude (m AMSL) of the NED origin; temperature_c:
    not modelled on the inertial parts (the barometer reports ISA temperature)."""

    gyro: AxisModel = ICM42688_GYRO
    accel: AxisModel = ICM42688_ACCEL
    mag: AxisModel = RM3100_MAG
    baro: BaroModel = BaroModel()
    vibration: Vibration = Vibration()
    field: EarthField = EarthField()
    hard_iron_ut: Vec3 = (0.0, 0.0, 0.0)
    home_alt_m: float = 0.0
    g: float = G0


def box_muller(u1: float, u2: float) -> tuple[float, float]:
    """Two independent N(0, 1) numbers from two uniform numbers in (0, 1) (sitl.kernels.
    elementary's logarithm, sine and cosine; ``block_normals`` repeats this line in numpy)."""
    r = math.sqrt(-2.0 * elementary.ln_unit(u1))
    s, c = elementary.sincos_turns(u2)
    return r * c, r * s


def normal_pair(base: int, j: int) -> tuple[float, float]:
    """Two independent N(0, 1) numbers from draws j, j + 1 of a measurement's base word."""
    return box_muller(streams.unit(base, j), streams.unit(base, j + 1))


def read_normals(base: int, walk: bool) -> tuple[float, float, float, float, float, float]:
    """The N(0, 1) numbers of one triad read (``triad_read``'s z): with a bias walk, draws
    0-5 (the walk's three, then the white noise's three), else draws 0-3 (the noise's three
    first, the fourth unused and the walk's zero). One return, the third pair always drawn:
    the kernels' loops over lanes vectorise it (sitl.kernels.blocks' rules)."""
    a0, a1 = normal_pair(base, 0)
    b0, b1 = normal_pair(base, 2)
    c0, c1 = normal_pair(base, 4)
    return (a0, a1, b0, b1 if walk else 0.0, c0 if walk else 0.0, c1 if walk else 0.0)


def power_up(base: int, j0: int, scale_error: float, cross_axis: float, bias_turn_on: float
             ) -> tuple[tuple[float, float, float, float, float, float, float, float, float],
                        tuple[float, float, float]]:
    """A triad's power-up errors from draws j0 ... j0 + 11 of base: M = (I + S)(I + C)
    (row-major; S diagonal within +-scale_error, C off-diagonal within +-cross_axis) and the
    turn-on bias b_0 (each axis within +-bias_turn_on, the sensor's unit)."""
    s0 = 1.0 + scale_error * (2.0 * streams.unit(base, j0) - 1.0)
    s1 = 1.0 + scale_error * (2.0 * streams.unit(base, j0 + 1) - 1.0)
    s2 = 1.0 + scale_error * (2.0 * streams.unit(base, j0 + 2) - 1.0)
    c0 = cross_axis * (2.0 * streams.unit(base, j0 + 3) - 1.0)
    c1 = cross_axis * (2.0 * streams.unit(base, j0 + 4) - 1.0)
    c2 = cross_axis * (2.0 * streams.unit(base, j0 + 5) - 1.0)
    c3 = cross_axis * (2.0 * streams.unit(base, j0 + 6) - 1.0)
    c4 = cross_axis * (2.0 * streams.unit(base, j0 + 7) - 1.0)
    c5 = cross_axis * (2.0 * streams.unit(base, j0 + 8) - 1.0)
    M = (s0, s0 * c0, s0 * c1, s1 * c2, s1, s1 * c3, s2 * c4, s2 * c5, s2)
    b = (bias_turn_on * (2.0 * streams.unit(base, j0 + 9) - 1.0),
         bias_turn_on * (2.0 * streams.unit(base, j0 + 10) - 1.0),
         bias_turn_on * (2.0 * streams.unit(base, j0 + 11) - 1.0))
    return M, b


def triad_read(M: tuple[float, ...], b: Vec3, x0: float, x1: float, x2: float, v0: float,
               v1: float, v2: float, sig_n: float, sig_rw: float, lo: float, hi: float,
               lsb: float, z: tuple[float, float, float, float, float, float]
               ) -> tuple[float, float, float, Vec3]:
    """One output sample of a triad (y = Q(sat(M x + b + n + v)), module docstring) for the
    true value x and the vibration v (the sensor's unit), with the measurement's normal
    numbers z (``read_normals``): (y0, y1, y2, the bias walked by sig_rw N(0, 1) per axis).
    sig_n: white-noise sigma; lo, hi: the output range; lsb: 0 for no quantisation."""
    b0, b1, b2 = b
    if sig_rw > 0.0:
        b0 += sig_rw * z[0]
        b1 += sig_rw * z[1]
        b2 += sig_rw * z[2]
        n0, n1, n2 = z[3], z[4], z[5]
    else:
        n0, n1, n2 = z[0], z[1], z[2]
    y0 = M[0] * x0 + M[1] * x1 + M[2] * x2 + b0 + v0 + sig_n * n0
    y1 = M[3] * x0 + M[4] * x1 + M[5] * x2 + b1 + v1 + sig_n * n1
    y2 = M[6] * x0 + M[7] * x1 + M[8] * x2 + b2 + v2 + sig_n * n2
    y0 = lo if y0 < lo else hi if y0 > hi else y0
    y1 = lo if y1 < lo else hi if y1 > hi else y1
    y2 = lo if y2 < lo else hi if y2 > hi else y2
    if lsb > 0.0:
        y0 = math.floor(y0 / lsb + 0.5) * lsb
        y1 = math.floor(y1 / lsb + 0.5) * lsb
        y2 = math.floor(y2 / lsb + 0.5) * lsb
    return y0, y1, y2, (b0, b1, b2)


def _rotor(Fi: float, ph: float, dt: float, f_hover: float, nu_hover: float
           ) -> tuple[float, float, float, float, float]:
    """One rotor's imbalance at force Fi (N) over dt (s) from phase ph (turns, in [0, 1)):
    (F/F_hover, the new phase, its cos, sin and cos of twice it); nu_hover: the rotor speed
    at hover (turns/s). With the motor off (or a force that is not a number) F/F_hover is 0
    and the phase stands; a phase that is not finite starts again at 0."""
    r = Fi / f_hover if Fi > 0.0 else 0.0
    w = ph + nu_hover * math.sqrt(r) * dt
    w = w if w < 4503599627370496.0 else 0.0  # 2^52: an infinite or NaN phase (not <)
    w = w if w >= 0.0 else 0.0
    p = w - math.floor(w)  # exact
    s, c = elementary.sincos_turns(p)
    return r, p, c, s, 2.0 * c * c - 1.0


def vibration(F: tuple[float, float, float, float], ph: tuple[float, float, float, float],
              spin: tuple[float, float, float, float], dt: float, f_hover: float,
              nu_hover: float, a_amp: float, blade: float, g_amp: float
              ) -> tuple[float, float, float, float, float,
                         tuple[float, float, float, float]]:
    """Motor vibration (Vibration) for rotor forces F (N), advancing the rotor phases ph
    (turns) by dt (s) at nu_hover sqrt(F/F_hover) (nu_hover turns/s: omega_hover / 2 pi);
    spin: each rotor's sense (+-1). Returns (accel x, y, z m/s^2, gyro x, y rad/s, the new
    phases)."""
    r0, p0, c0, s0, d0 = _rotor(F[0], ph[0], dt, f_hover, nu_hover)
    r1, p1, c1, s1, d1 = _rotor(F[1], ph[1], dt, f_hover, nu_hover)
    r2, p2, c2, s2, d2 = _rotor(F[2], ph[2], dt, f_hover, nu_hover)
    r3, p3, c3, s3, d3 = _rotor(F[3], ph[3], dt, f_hover, nu_hover)
    rc = r0 * c0 + r1 * c1 + r2 * c2 + r3 * c3
    rs = r0 * spin[0] * s0 + r1 * spin[1] * s1 + r2 * spin[2] * s2 + r3 * spin[3] * s3
    rd = r0 * d0 + r1 * d1 + r2 * d2 + r3 * d3
    return (a_amp * rc, a_amp * rs, a_amp * blade * rd, g_amp * rs, g_amp * rc,
            (p0, p1, p2, p3))


def due(t_us: int, next_us: int, period_us: int) -> tuple[bool, int]:
    """Whether a sensor with the given period (us) samples at t_us (us), and its next sample
    time: period_us after the last, or t_us when calls came late."""
    took = t_us >= next_us
    nxt = next_us + period_us
    nxt = nxt if nxt > t_us else t_us
    return took, nxt if took else next_us  # one return: sitl.kernels' loops vectorise it


def baro_read(h_m: float, noise_hpa: float, lsb_hpa: float, z: float) -> tuple[float, float]:
    """Barometer at altitude h (m AMSL) with the measurement's N(0, 1) number z: (pressure hPa
    with white noise, quantised; the pressure altitude, m: the inverse of sitl.navigation's
    ISA formula)."""
    p = isa_pressure_hpa(h_m) + noise_hpa * z
    p = math.floor(p / lsb_hpa + 0.5) * lsb_hpa
    return p, (1.0 - (p / 1013.25) ** (1.0 / 5.25588)) / 2.25577e-5


def rotor_phases(base: int) -> tuple[float, float, float, float]:
    """The rotor phases at power-on (turns, uniform in (0, 1)) from base's S_POWER draws."""
    return (streams.unit(base, J_PHASE), streams.unit(base, J_PHASE + 1),
            streams.unit(base, J_PHASE + 2), streams.unit(base, J_PHASE + 3))


def imu_key(seed: int | random.Random) -> tuple[int, int]:
    """The IMU's stream key of a run's seed (a random.Random: two words drawn from it)."""
    if isinstance(seed, random.Random):
        return seed.getrandbits(32), seed.getrandbits(32)
    return streams.stream_key(f"imu:{seed}")


#: Reads whose normal numbers a Triad draws at once (numpy, the same stream functions).
BLOCK = 256


def block_normals(k0: int, k1: int, n0: int, count: int, walk: bool) -> list[tuple[float, ...]]:
    """``read_normals`` of measurements n0 ... n0 + count - 1 of the stream (k0, k1), the
    integer hashing vectorised: streams.base_word and streams.unit on a numpy uint64 array
    (their operators are numpy's then, the same integers), and ``box_muller``'s arithmetic on
    the arrays (elementary's ``_array`` functions; numpy's +, -, *, / and sqrt are IEEE's,
    element by element: the same doubles)."""
    bases = streams.base_word(k0, k1, np.arange(n0, n0 + count, dtype=np.uint64))
    z = []
    for j in range(0, 6 if walk else 4, 2):
        r = np.sqrt(-2.0 * elementary.ln_unit_array(streams.unit(bases, j)))
        s, c = elementary.sincos_turns_array(streams.unit(bases, j + 1))
        z.extend(((r * c).tolist(), (r * s).tolist()))
    if walk:
        return list(zip(*z, strict=True))
    zero = [0.0] * count
    return list(zip(z[0], z[1], z[2], zero, zero, zero, strict=True))


class Triad:
    """One 3-axis sensor (stream sid) with its power-up draws (M, b_0) and its running bias
    walk; ``n`` counts its reads (its stream's measurement index), their normal numbers
    drawn BLOCK at a time (``block_normals``)."""

    __slots__ = ("model", "sid", "_k0", "_k1", "M", "b", "n", "_sig_n", "_sig_rw", "_lo",
                 "_hi", "_lsb", "period_us", "_z", "_zi")

    def __init__(self, model: AxisModel, key: tuple[int, int], sid: int) -> None:
        self.model = model
        self.sid = sid
        self._k0, self._k1 = key[0], key[1] ^ SALTS[sid]
        self.n = 0
        self.period_us = round(1e6 / model.rate_hz)
        self._sig_n, self._sig_rw, self._lo, self._hi = triad_constants(model, self.period_us)
        self._lsb = model.lsb
        self._z: list[tuple[float, ...]] = []
        self._zi = 0
        self.power_up(streams.base_word(key[0], key[1] ^ SALTS[S_POWER], 0))

    def power_up(self, base: int) -> None:
        """Draw the turn-on bias, scale factors and cross-axis terms (S_POWER base word)."""
        m = self.model
        self.M, self.b = power_up(base, J_POWER[self.sid], m.scale_error, m.cross_axis,
                                  m.bias_turn_on)

    def read(self, x: Vec3, vib: Vec3) -> Vec3:
        """One output sample for the true value x and the vibration vib (both in u)."""
        i = self._zi
        if i == len(self._z):
            self._z = block_normals(self._k0, self._k1, self.n, BLOCK, self._sig_rw > 0.0)
            i = 0
        self._zi = i + 1
        self.n += 1
        y0, y1, y2, self.b = triad_read(self.M, self.b, x[0], x[1], x[2], vib[0], vib[1],
                                        vib[2], self._sig_n, self._sig_rw, self._lo, self._hi,
                                        self._lsb, self._z[i])
        return (y0, y1, y2)


def triad_constants(model: AxisModel, period_us: int) -> tuple[float, float, float, float]:
    """(white-noise sigma N sqrt(B), random-walk step K sqrt(period), output range lo, hi)
    of a triad sampled every period_us (us). Two's complement ADC: -FS .. +FS - 1 LSB; no
    saturation when full_scale is 0."""
    fs = model.full_scale
    return (model.noise_density * math.sqrt(model.bandwidth_hz),
            model.bias_random_walk * math.sqrt(period_us * 1e-6),
            -fs if fs > 0.0 else -math.inf, fs - model.lsb if fs > 0.0 else math.inf)


class Imu:
    """The sensor set of one vehicle, sampled from the plant's true state (seeded).

    ``sample(t_us, state, accel_ned)`` is called at the plant's rate (or any rate); each
    sensor produces a new reading when its period has elapsed, otherwise its field holds the
    last reading and its ``fields_updated`` bits are clear. Returns None when no sensor was due.
    """

    def __init__(self, config: ImuConfig = ImuConfig(), seed: int | random.Random = 0) -> None:
        self.config = config
        self.key = key = imu_key(seed)
        self._n_power = 0
        self.gyro = Triad(config.gyro, key, S_GYRO)
        self.accel = Triad(config.accel, key, S_ACCEL)
        self.mag = Triad(config.mag, key, S_MAG)
        self._k_baro = key[1] ^ SALTS[S_BARO]
        self._n_baro = 0
        self.baro_period_us = round(1e6 / config.baro.rate_hz)
        self.mag_ned = config.field.ned_gauss()
        hi = config.hard_iron_ut
        self._hard_iron = (hi[0] / UT_PER_GAUSS, hi[1] / UT_PER_GAUSS, hi[2] / UT_PER_GAUSS)
        v = config.vibration
        self._phase = rotor_phases(streams.base_word(key[0], key[1] ^ SALTS[S_POWER], 0))
        self._spin = tuple(float(s) for (_, _, s) in ROTORS)
        self._vib = (v.hover_force_n, v.hover_rotor_rps / _TWO_PI, v.accel_mps2, v.blade_pass,
                     v.gyro_rps)  # the rotor speed in turns/s (``vibration``)
        self._next = [0, 0, 0, 0]  # gyro, accel, mag, baro
        self._last_t: int | None = None
        self._reset_pending = False
        self._last = ImuSample(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                               isa_pressure_hpa(config.home_alt_m), 0.0, config.home_alt_m,
                               isa_temperature_c(config.home_alt_m), 0)

    def power_cycle(self, t_us: int) -> None:
        """Re-draw the power-up errors (the next S_POWER measurement), restart every sensor at
        t_us and flag the next sample with the reset bit (31)."""
        self._n_power += 1
        k0, k1 = self.key
        base = streams.base_word(k0, k1 ^ SALTS[S_POWER], self._n_power)
        for tr in (self.gyro, self.accel, self.mag):
            tr.power_up(base)
        self._next = [t_us] * 4
        self._reset_pending = True

    def sample(self, t_us: int, s: PlantState, accel_ned: Vec3) -> ImuSample | None:
        """The HIL_SENSOR fields at t_us for the true state s and the true inertial
        acceleration accel_ned (m/s^2, NED; zeros on a stand / attitude-only plant)."""
        nxt, cfg = self._next, self.config
        lt = self._last_t
        self._last_t = t_us
        if lt is not None and t_us > lt:
            ax, ay, az, gx, gy, self._phase = vibration(s.F, self._phase, self._spin,
                                                        (t_us - lt) * 1e-6, *self._vib)
        else:
            ax = ay = az = gx = gy = 0.0
        last = self._last
        bits = 0
        R = None
        acc = (last.xacc, last.yacc, last.zacc)
        gyr = (last.xgyro, last.ygyro, last.zgyro)
        mag = (last.xmag, last.ymag, last.zmag)
        p_hpa, alt, temp = last.abs_pressure, last.pressure_alt, last.temperature
        if t_us >= nxt[0]:
            nxt[0] = due(t_us, nxt[0], self.gyro.period_us)[1]
            gyr = self.gyro.read(s.Omega, (gx, gy, 0.0))
            bits |= FIELDS_GYRO
        if t_us >= nxt[1]:
            nxt[1] = due(t_us, nxt[1], self.accel.period_us)[1]
            R = quat_to_mat(s.q)
            f = mtv(R, (accel_ned[0], accel_ned[1], accel_ned[2] - cfg.g))  # specific force
            acc = self.accel.read(f, (ax, ay, az))
            bits |= FIELDS_ACCEL
        if t_us >= nxt[2]:
            nxt[2] = due(t_us, nxt[2], self.mag.period_us)[1]
            R = R or quat_to_mat(s.q)
            m = mtv(R, self.mag_ned)
            hi = self._hard_iron
            mag = self.mag.read((m[0] + hi[0], m[1] + hi[1], m[2] + hi[2]), (0.0, 0.0, 0.0))
            bits |= FIELDS_MAG
        if t_us >= nxt[3]:
            nxt[3] = due(t_us, nxt[3], self.baro_period_us)[1]
            b = cfg.baro
            h = cfg.home_alt_m - s.p[2]
            base = streams.base_word(self.key[0], self._k_baro, self._n_baro)
            self._n_baro += 1
            p_hpa, alt = baro_read(h, b.noise_hpa, b.lsb_hpa, normal_pair(base, 0)[0])
            temp = isa_temperature_c(h)
            bits |= FIELDS_BARO
        if not bits:
            return None
        if self._reset_pending:
            bits |= FIELDS_RESET
            self._reset_pending = False
        out = ImuSample(t_us, acc[0], acc[1], acc[2], gyr[0], gyr[1], gyr[2], mag[0], mag[1],
                        mag[2], p_hpa, 0.0, alt, temp, bits)
        self._last = out
        return out


#: The functions the kernels compile (sitl.kernels.compiled registers each with numba).
KERNELS = (box_muller, normal_pair, read_normals, power_up, triad_read, _rotor, vibration,
           due, rotor_phases)
