"""sitl.imu's Imu, its per-sample work compiled: the lockstep plant's IMU (sitl.bridge).

``CompiledImu`` is an ``Imu`` (same constructor, same ``config``, ``key``, triads' periods and
power-up draws) whose ``sample`` runs one compiled call, ``_sample``, built from sitl.imu's own
plain functions (``vibration``, ``due``, ``triad_read``, ``read_normals``, ``baro_read``,
``normal_pair``) and the counter-based streams: the numbers are the Imu's, bit for bit
(tests/unit/test_imu_compiled.py), because each read's normal numbers come from its own
measurement index (the Imu draws the same ones 256 reads at a time, in numpy and math). The
running state lives in two arrays instead of the triads and the Imu's attributes:

- ``fs`` (floats): M and b of the gyro, accel and mag (9 + 3 each: the bias walks), the four
  rotor phases (rad), the last sample's fields (acc 3, gyro 3, mag 3, pressure hPa, pressure
  altitude m, temperature C);
- ``ist`` (ints): reads of the gyro, accel, mag and baro (their stream indices), their next
  sample times (us), the last sample time (us), whether there is one, a pending reset bit.

After a sample the triads' ``b`` and ``n`` attributes are the power-up ones (the arrays hold
the running values); ``power_cycle`` re-draws through the Imu and copies the draws in. One
call costs about 2 us in CPython against about 9-10 us for Imu.sample (benchmarks/README.md,
"MAVLink link"): the lockstep's plant side is mostly this and pymavlink-free packing.
"""

from __future__ import annotations

import numba
import numpy as np

from fcu.math.quat import quat_to_mat
from fcu.math.vec import mtv
from sitl import imu as si
from sitl.kernels import compiled, streams
from sitl.navigation import (
    FIELDS_ACCEL,
    FIELDS_BARO,
    FIELDS_GYRO,
    FIELDS_MAG,
    ImuSample,
    isa_temperature_c,
)
from sitl.plant import PlantState

assert compiled.CACHE_DIR  # the kernels' cache folder and registrations come first

#: fs layout: M, b per triad at 12 * triad; rotor phases; the last sample's 12 fields.
FS_PH, FS_LAST, NFS = 36, 40, 52
#: ist layout: reads (4), next sample times (4), last time, has a last time, reset pending.
IS_N, IS_NEXT, IS_LT, IS_HAS, IS_RESET, NIS = 0, 4, 8, 9, 10, 11
#: cf layout: per triad sig_n, sig_rw, lo, hi, lsb at 5 * triad; vibration (5), rotor senses
#: (4), the field in NED and the hard iron (gauss, 3 + 3), g, home altitude, baro noise, LSB.
CF_VIB, CF_SPIN, CF_MAG, CF_G, CF_HOME, CF_BARO, NCF = 15, 20, 24, 30, 31, 32, 34
#: ci layout: k0, the salted second key word of the gyro, accel, mag and baro streams; the
#: four periods (us).
CI_K1, CI_PER, NCI = 1, 5, 9


@numba.njit(cache=True)
def _triad(fs, o, cf, c, x0, x1, x2, v0, v1, v2, base):  # pragma: no cover - compiled
    """One read of the triad whose M, b start at fs[o] (constants at cf[c]): its output; the
    walked bias written back."""
    M = (fs[o], fs[o + 1], fs[o + 2], fs[o + 3], fs[o + 4], fs[o + 5], fs[o + 6], fs[o + 7],
         fs[o + 8])
    b = (fs[o + 9], fs[o + 10], fs[o + 11])
    y0, y1, y2, b = si.triad_read(M, b, x0, x1, x2, v0, v1, v2, cf[c], cf[c + 1], cf[c + 2],
                                  cf[c + 3], cf[c + 4], si.read_normals(base, cf[c + 1] > 0.0))
    fs[o + 9], fs[o + 10], fs[o + 11] = b
    return y0, y1, y2


@numba.njit(cache=True)
def _sample(fs, ist, cf, ci, t, q0, q1, q2, q3, w0, w1, w2, F0, F1, F2, F3, pz, a0, a1, a2,
            out):  # pragma: no cover - compiled
    """sitl.imu.Imu.sample at t (us) for the true attitude q, rate w (rad/s), rotor forces F
    (N), down position pz (m) and inertial acceleration a (m/s^2, NED): its 12 fields into
    out (the last values where a sensor was not due); returns fields_updated (0: none due)."""
    lt, has = ist[IS_LT], ist[IS_HAS] != 0
    ist[IS_LT] = t
    ist[IS_HAS] = 1
    ax = ay = az = gx = gy = 0.0
    if has and t > lt:
        ph = (fs[FS_PH], fs[FS_PH + 1], fs[FS_PH + 2], fs[FS_PH + 3])
        spin = (cf[CF_SPIN], cf[CF_SPIN + 1], cf[CF_SPIN + 2], cf[CF_SPIN + 3])
        ax, ay, az, gx, gy, ph = si.vibration((F0, F1, F2, F3), ph, spin, (t - lt) * 1e-6,
                                              cf[CF_VIB], cf[CF_VIB + 1], cf[CF_VIB + 2],
                                              cf[CF_VIB + 3], cf[CF_VIB + 4])
        fs[FS_PH], fs[FS_PH + 1], fs[FS_PH + 2], fs[FS_PH + 3] = ph
    for j in range(12):
        out[j] = fs[FS_LAST + j]
    bits = 0
    k0 = ci[0]
    took, ist[IS_NEXT] = si.due(t, ist[IS_NEXT], ci[CI_PER])
    if took:
        base = streams.base_word(k0, ci[CI_K1], ist[IS_N])
        ist[IS_N] += 1
        out[3], out[4], out[5] = _triad(fs, 0, cf, 0, w0, w1, w2, gx, gy, 0.0, base)
        bits |= FIELDS_GYRO
    took_a, ist[IS_NEXT + 1] = si.due(t, ist[IS_NEXT + 1], ci[CI_PER + 1])
    took_m, ist[IS_NEXT + 2] = si.due(t, ist[IS_NEXT + 2], ci[CI_PER + 2])
    if took_a or took_m:
        R = quat_to_mat((q0, q1, q2, q3))
        if took_a:
            f = mtv(R, (a0, a1, a2 - cf[CF_G]))  # specific force
            base = streams.base_word(k0, ci[CI_K1 + 1], ist[IS_N + 1])
            ist[IS_N + 1] += 1
            out[0], out[1], out[2] = _triad(fs, 12, cf, 5, f[0], f[1], f[2], ax, ay, az, base)
            bits |= FIELDS_ACCEL
        if took_m:
            m = mtv(R, (cf[CF_MAG], cf[CF_MAG + 1], cf[CF_MAG + 2]))
            base = streams.base_word(k0, ci[CI_K1 + 2], ist[IS_N + 2])
            ist[IS_N + 2] += 1
            out[6], out[7], out[8] = _triad(fs, 24, cf, 10, m[0] + cf[CF_MAG + 3],
                                            m[1] + cf[CF_MAG + 4], m[2] + cf[CF_MAG + 5],
                                            0.0, 0.0, 0.0, base)
            bits |= FIELDS_MAG
    took, ist[IS_NEXT + 3] = si.due(t, ist[IS_NEXT + 3], ci[CI_PER + 3])
    if took:
        h = cf[CF_HOME] - pz
        base = streams.base_word(k0, ci[CI_K1 + 3], ist[IS_N + 3])
        ist[IS_N + 3] += 1
        out[9], out[10] = si.baro_read(h, cf[CF_BARO], cf[CF_BARO + 1],
                                       si.normal_pair(base, 0)[0])
        out[11] = isa_temperature_c(h)
        bits |= FIELDS_BARO
    if bits == 0:
        return 0
    if ist[IS_RESET] != 0:
        bits |= si.FIELDS_RESET
        ist[IS_RESET] = 0
    for j in range(12):
        fs[FS_LAST + j] = out[j]
    return bits


class CompiledImu(si.Imu):
    """An Imu whose ``sample`` is one compiled call (module docstring): the same samples."""

    def __init__(self, config: si.ImuConfig | None = None, seed: int = 0) -> None:
        super().__init__(si.ImuConfig() if config is None else config, seed)
        cfg = self.config
        cf: list[float] = []
        for tr in (self.gyro, self.accel, self.mag):
            cf.extend((tr._sig_n, tr._sig_rw, tr._lo, tr._hi, tr._lsb))
        cf.extend(self._vib)
        cf.extend(self._spin)
        cf.extend(self.mag_ned)
        cf.extend(self._hard_iron)
        cf.extend((cfg.g, cfg.home_alt_m, cfg.baro.noise_hpa, cfg.baro.lsb_hpa))
        self._cf = np.array(cf, dtype=float)
        k0 = self.key[0]
        self._ci = np.array([k0, self.gyro._k1, self.accel._k1, self.mag._k1, self._k_baro,
                             self.gyro.period_us, self.accel.period_us, self.mag.period_us,
                             self.baro_period_us], dtype=np.int64)
        self._fs = np.zeros(NFS)
        self._fs[FS_PH:FS_PH + 4] = self._phase
        last = self._last
        self._fs[FS_LAST:] = (last.xacc, last.yacc, last.zacc, last.xgyro, last.ygyro,
                              last.zgyro, last.xmag, last.ymag, last.zmag, last.abs_pressure,
                              last.pressure_alt, last.temperature)
        self._ist = np.zeros(NIS, dtype=np.int64)
        self._out = np.zeros(12)
        self._load_power_up()

    def _load_power_up(self) -> None:
        for i, tr in enumerate((self.gyro, self.accel, self.mag)):
            self._fs[12 * i:12 * i + 9] = tr.M
            self._fs[12 * i + 9:12 * i + 12] = tr.b

    def power_cycle(self, t_us: int) -> None:
        """Imu.power_cycle: the next power-up draws, every sensor restarted at t_us, the next
        sample flagged with the reset bit."""
        super().power_cycle(t_us)
        self._load_power_up()
        self._ist[IS_NEXT:IS_NEXT + 4] = t_us
        self._ist[IS_RESET] = 1
        self._reset_pending = False

    def sample(self, t_us: int, s: PlantState, accel_ned: tuple[float, float, float]
               ) -> ImuSample | None:
        """Imu.sample, compiled: the HIL_SENSOR fields at t_us, or None when none was due."""
        q, w, F = s.q, s.Omega, s.F
        bits = _sample(self._fs, self._ist, self._cf, self._ci, t_us, q[0], q[1], q[2], q[3],
                       w[0], w[1], w[2], F[0], F[1], F[2], F[3], s.p[2], accel_ned[0],
                       accel_ned[1], accel_ned[2], self._out)
        if not bits:
            return None
        o = self._out.tolist()
        return ImuSample(t_us, o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9],
                         0.0, o[10], o[11], bits)
