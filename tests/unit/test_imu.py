"""sitl.imu: the datasheet-style IMU model (noise, bias, scale, saturation, quantisation,
vibration, rates and HIL_SENSOR bits, honest specific force)."""

from __future__ import annotations

import math
import statistics
from dataclasses import replace

import numpy as np
import pytest

from fcu.math.quat import mat_to_quat
from fcu.math.so3 import euler_zyx_to_R
from fcu.math.units import DEG, G0
from fcu.math.vec import m3, mtv
from sitl.imu import (
    FIELDS_RESET,
    ICM42688_ACCEL,
    ICM42688_GYRO,
    RM3100_MAG,
    S_ACCEL,
    S_GYRO,
    S_MAG,
    SALTS,
    AxisModel,
    BaroModel,
    EarthField,
    Imu,
    ImuConfig,
    Triad,
    Vibration,
    block_normals,
    imu_key,
    read_normals,
    triad_constants,
    triad_read,
)
from sitl.kernels import streams
from sitl.navigation import FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG
from sitl.plant import PlantState

F_HOVER = 2.5  # N per rotor in these tests


def ideal(m: AxisModel) -> AxisModel:
    """The same part without noise, bias, scale or cross-axis errors (range and LSB kept)."""
    return replace(m, noise_density=0.0, bias_turn_on=0.0, bias_random_walk=0.0,
                   scale_error=0.0, cross_axis=0.0)


def ideal_config(**kw: object) -> ImuConfig:
    return ImuConfig(gyro=ideal(ICM42688_GYRO), accel=ideal(ICM42688_ACCEL),
                     mag=ideal(RM3100_MAG), baro=BaroModel(noise_hpa=0.0),
                     vibration=Vibration(accel_mps2=0.0, gyro_rps=0.0,
                                         hover_force_n=F_HOVER), **kw)  # type: ignore[arg-type]


def state(R: object = None, W: tuple[float, float, float] = (0.0, 0.0, 0.0),
          F: float = 0.0, p_z: float = 0.0) -> PlantState:
    q = (1.0, 0.0, 0.0, 0.0) if R is None else mat_to_quat(m3(R))
    return PlantState(q, W, (0.0, 0.0, p_z), (0.0, 0.0, 0.0), (F, F, F, F))


def test_datasheet_figures_convert_to_si() -> None:
    # ICM-42688-P: 16.4 LSB/(deg/s) at +-2000 deg/s, 2048 LSB/g at +-16 g (datasheet table 1/2)
    assert ICM42688_GYRO.lsb == pytest.approx(math.radians(1.0 / 16.4))
    assert ICM42688_GYRO.full_scale == pytest.approx(math.radians(2000.0))
    assert ICM42688_ACCEL.lsb == pytest.approx(9.80665 / 2048.0)
    assert ICM42688_ACCEL.full_scale == pytest.approx(16.0 * 9.80665)
    # RM3100 at cycle count 200: 75 LSB/uT, 1 gauss = 100 uT
    assert RM3100_MAG.lsb == pytest.approx(1.0 / 7500.0)


def test_white_noise_matches_the_density() -> None:
    """Gyro at rest: sample std = N sqrt(B) (0.0028 deg/s/sqrt(Hz) over 500 Hz) with the
    quantisation's LSB^2/12 added; the mean is the turn-on bias, within +-0.5 deg/s."""
    cfg = ImuConfig(gyro=replace(ICM42688_GYRO, bias_random_walk=0.0),
                    vibration=Vibration(hover_force_n=F_HOVER))
    imu = Imu(cfg, seed=3)
    xs = []
    for k in range(4000):
        s = imu.sample(k * 1000, state(), (0.0, 0.0, 0.0))
        assert s is not None
        xs.append(s.xgyro)
    sigma = 0.0028 * DEG * math.sqrt(500.0)
    expected = math.sqrt(sigma ** 2 + ICM42688_GYRO.lsb ** 2 / 12.0)
    assert statistics.pstdev(xs) == pytest.approx(expected, rel=0.1)
    assert abs(statistics.fmean(xs)) <= 0.5 * DEG + 3 * expected / math.sqrt(4000)
    assert statistics.fmean(xs) == pytest.approx(imu.gyro.b[0], abs=4 * expected / 63.0)


def test_turn_on_errors_within_tolerance_and_seeded() -> None:
    for seed in range(50):
        tr = Triad(ICM42688_ACCEL, imu_key(seed), S_ACCEL)
        assert all(abs(b) <= 0.020 * G0 for b in tr.b)
        for i in range(3):
            assert abs(tr.M[4 * i] - 1.0) <= 0.005 + 1e-12
        assert max(abs(tr.M[j]) for j in (1, 2, 3, 5, 6, 7)) <= 0.01 * 1.005 + 1e-12
    a = Imu(ImuConfig(), seed=11).sample(0, state(), (0.0, 0.0, 0.0))
    b = Imu(ImuConfig(), seed=11).sample(0, state(), (0.0, 0.0, 0.0))
    c = Imu(ImuConfig(), seed=12).sample(0, state(), (0.0, 0.0, 0.0))
    assert a == b and a != c


def test_bias_random_walk_grows_as_sqrt_time() -> None:
    """b_rw after n samples has std K sqrt(n dt) (the random-walk definition)."""
    m = replace(ideal(ICM42688_GYRO), bias_random_walk=1e-3, lsb=0.0)
    finals = []
    for seed in range(150):
        tr = Triad(m, imu_key(seed), S_GYRO)
        for _ in range(400):
            y = tr.read((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        finals.append(y[0])
    assert statistics.pstdev(finals) == pytest.approx(1e-3 * math.sqrt(0.4), rel=0.25)


@pytest.mark.parametrize("roll,pitch,yaw", [(0.0, 0.0, 0.0), (20.0, -35.0, 120.0),
                                            (170.0, 10.0, -60.0)])
def test_specific_force_is_honest(roll: float, pitch: float, yaw: float) -> None:
    R = euler_zyx_to_R(roll * DEG, pitch * DEG, yaw * DEG)
    lsb = ICM42688_ACCEL.lsb
    # Stand / attitude-only plant (a = 0): -R^T g e3.
    s = Imu(ideal_config()).sample(0, state(R), (0.0, 0.0, 0.0))
    assert s is not None
    expect = mtv(m3(R), (0.0, 0.0, -G0))
    assert np.allclose((s.xacc, s.yacc, s.zacc), expect, atol=lsb)
    # Free flight under thrust T/m = 12 m/s^2 along -body z: a = g e3 - (T/m) R e3 reads
    # (0, 0, -T/m) whatever the attitude (the accelerometer sees no gravity in free flight).
    Rm = m3(R)
    a = (-12.0 * Rm[2], -12.0 * Rm[5], G0 - 12.0 * Rm[8])
    s = Imu(ideal_config()).sample(0, state(R), a)
    assert s is not None
    assert np.allclose((s.xacc, s.yacc, s.zacc), (0.0, 0.0, -12.0), atol=lsb)


def test_saturation_and_quantisation() -> None:
    imu = Imu(ideal_config())
    s = imu.sample(0, state(W=(50.0, -50.0, 1.0)), (0.0, 0.0, 20.0 * G0))
    assert s is not None
    fs_g, lsb_g = 2000.0 * DEG, ICM42688_GYRO.lsb
    assert s.xgyro == pytest.approx(fs_g - lsb_g, abs=lsb_g / 2)  # two's complement top
    assert s.ygyro == pytest.approx(-fs_g, abs=lsb_g / 2)
    assert s.zacc == pytest.approx(16.0 * G0 - ICM42688_ACCEL.lsb, abs=ICM42688_ACCEL.lsb / 2)
    for v, q in ((s.xgyro, lsb_g), (s.zgyro, lsb_g), (s.zacc, ICM42688_ACCEL.lsb),
                 (s.xmag, RM3100_MAG.lsb)):
        assert abs(v / q - round(v / q)) < 1e-6


def test_magnetometer_reads_the_earth_field_in_gauss() -> None:
    field = EarthField(intensity_ut=48.0, inclination=60.0 * DEG, declination=10.0 * DEG)
    s = Imu(ideal_config(field=field)).sample(0, state(), (0.0, 0.0, 0.0))
    assert s is not None
    m = (s.xmag, s.ymag, s.zmag)
    lsb = RM3100_MAG.lsb
    assert math.sqrt(sum(c * c for c in m)) == pytest.approx(0.48, abs=2 * lsb)
    assert math.degrees(math.atan2(m[1], m[0])) == pytest.approx(10.0, abs=0.05)
    assert math.degrees(math.atan2(m[2], math.hypot(m[0], m[1]))) == pytest.approx(60.0,
                                                                                   abs=0.05)
    # Yawed body by 90 deg: the field's azimuth in the body is declination - 90 deg.
    R = euler_zyx_to_R(0.0, 0.0, 90.0 * DEG)
    s = Imu(ideal_config(field=field)).sample(0, state(R), (0.0, 0.0, 0.0))
    assert s is not None
    assert math.degrees(math.atan2(s.ymag, s.xmag)) == pytest.approx(-80.0, abs=0.05)


def test_rates_and_fields_updated_bits() -> None:
    """Called every 500 us for 1 s: gyro/accel 1000, mag 100, baro 50 updates; the bits are
    the HIL_SENSOR groups; calls with nothing due return None; a power cycle sets bit 31 on
    the next sample only."""
    imu = Imu(ImuConfig(vibration=Vibration(hover_force_n=F_HOVER)), seed=2)
    counts = dict.fromkeys(("gyro", "accel", "mag", "baro", "none"), 0)
    for k in range(2000):
        s = imu.sample(k * 500, state(F=F_HOVER), (0.0, 0.0, 0.0))
        if s is None:
            counts["none"] += 1
            continue
        bits = s.fields_updated
        assert bits & ~(FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO) == 0
        for name, mask in (("gyro", FIELDS_GYRO), ("accel", FIELDS_ACCEL), ("mag", FIELDS_MAG),
                           ("baro", FIELDS_BARO)):
            if bits & mask:
                assert bits & mask == mask  # whole groups
                counts[name] += 1
    assert counts == {"gyro": 1000, "accel": 1000, "mag": 100, "baro": 50, "none": 1000}
    assert (FIELDS_ACCEL, FIELDS_GYRO, FIELDS_MAG, FIELDS_BARO) == (0x7, 0x38, 0x1C0, 0x1A00)
    imu.power_cycle(1_000_000)
    s1 = imu.sample(1_000_000, state(), (0.0, 0.0, 0.0))
    s2 = imu.sample(1_001_000, state(), (0.0, 0.0, 0.0))
    assert s1 is not None and s2 is not None
    assert s1.fields_updated & FIELDS_RESET and not s2.fields_updated & FIELDS_RESET
    assert FIELDS_RESET == 1 << 31


def test_barometer_altitude() -> None:
    imu = Imu(ideal_config(home_alt_m=100.0))
    s = imu.sample(0, state(p_z=-50.0), (0.0, 0.0, 0.0))
    assert s is not None
    # ISA: 150 m AMSL; pressure altitude recovered within the 0.01 hPa LSB (~8 cm)
    assert s.pressure_alt == pytest.approx(150.0, abs=0.1)
    assert s.temperature == pytest.approx(15.0 - 0.0065 * 150.0)


def test_vibration_follows_the_rotor_speed() -> None:
    """With only vibration on: the accel x spectrum peaks at the rotor frequency
    omega_h sqrt(F/F_h) / 2 pi (120 Hz at hover, 120 sqrt(2) Hz at twice the force), and its
    amplitude scales with F; motors off: no vibration."""
    vib = Vibration(accel_mps2=1.0, gyro_rps=0.01, blade_pass=0.5, hover_force_n=F_HOVER)
    for F, f_expect, amp in ((F_HOVER, 120.0, 4.0), (2.0 * F_HOVER, 120.0 * math.sqrt(2.0), 8.0)):
        imu = Imu(replace(ideal_config(), vibration=vib), seed=4)
        xs = []
        for k in range(2000):
            s = imu.sample(k * 1000, state(F=F), (0.0, 0.0, 0.0))
            assert s is not None
            xs.append(s.xacc)
        spec = np.abs(np.fft.rfft(np.array(xs) - np.mean(xs)))
        freqs = np.fft.rfftfreq(len(xs), 1e-3)
        assert freqs[int(np.argmax(spec))] == pytest.approx(f_expect, abs=1.0)
        # four rotors of amplitude F/F_h at random phases: |sum| <= 4 F/F_h
        assert max(abs(x) for x in xs) <= amp * 1.0 + ICM42688_ACCEL.lsb
        assert statistics.pstdev(xs) > 0.1 * amp / 4.0
    imu = Imu(replace(ideal_config(), vibration=vib), seed=4)
    zs = []
    for k in range(100):
        s = imu.sample(k * 1000, state(F=0.0), (0.0, 0.0, 0.0))
        assert s is not None
        zs.append(s.xacc)
    assert max(abs(z) for z in zs) < ICM42688_ACCEL.lsb


def test_tilted_at_rest_gyro_reads_rate_with_scale_error_bounded() -> None:
    """A constant 1 rad/s about z: each axis reads within the scale and cross-axis tolerances
    (0.5 %, 1.25 %) plus the turn-on bias (0.5 deg/s) and noise."""
    cfg = ImuConfig(vibration=Vibration(hover_force_n=F_HOVER))
    imu = Imu(cfg, seed=9)
    acc = np.zeros(3)
    n = 500
    for k in range(n):
        s = imu.sample(k * 1000, state(W=(0.0, 0.0, 1.0)), (0.0, 0.0, 0.0))
        assert s is not None
        acc += (s.xgyro, s.ygyro, s.zgyro)
    mean = acc / n
    slack = 0.5 * DEG + 1e-3
    assert abs(mean[2] - 1.0) <= 0.005 * (1 + 0.0125) + slack
    assert abs(mean[0]) <= 0.0125 * 1.005 + slack and abs(mean[1]) <= 0.0125 * 1.005 + slack


def test_block_draws_are_the_scalar_draws() -> None:
    """A Triad's normal numbers, drawn BLOCK reads at a time with numpy, are read_normals of
    each read's base word (what the compiled kernels draw), across block boundaries."""
    k0, k1 = imu_key(21)
    for model, sid in ((ICM42688_GYRO, S_GYRO), (RM3100_MAG, S_MAG)):
        tr = Triad(model, (k0, k1), sid)
        M, b = tr.M, tuple(tr.b)
        sig_n, sig_rw, lo, hi = triad_constants(model, tr.period_us)
        for n in range(600):
            x = (0.3, -0.2, 0.1)
            y = tr.read(x, (0.0, 0.0, 0.0))
            z = read_normals(streams.base_word(k0, k1 ^ SALTS[sid], n), sig_rw > 0.0)
            *expect, b = triad_read(M, b, *x, 0.0, 0.0, 0.0, sig_n, sig_rw, lo, hi,
                                    model.lsb, z)
            assert y == tuple(expect)
        assert tr.n == 600 and tuple(tr.b) == b


def test_box_muller_normals_are_standard_normal() -> None:
    """Moments of 60,000 draws (standard errors: mean 0.004, variance 0.006, kurtosis 0.02)
    and a fraction beyond 2 sigma of 4.55 % (N(0, 1)), within five standard errors."""
    k0, k1 = imu_key(0)
    z = np.array(block_normals(k0, k1, 0, 10_000, True)).ravel()
    assert abs(z.mean()) < 0.02
    assert z.var() == pytest.approx(1.0, abs=0.03)
    assert np.mean(z ** 4) / z.var() ** 2 == pytest.approx(3.0, abs=0.1)
    assert np.mean(np.abs(z) > 2.0) == pytest.approx(0.0455, abs=0.0045)


def test_a_sensor_s_numbers_do_not_depend_on_the_others() -> None:
    """The gyro and accelerometer read the same with the magnetometer and barometer at other
    rates (each sensor has its own stream: the kernels skip the barometer)."""
    base = ImuConfig(vibration=Vibration(hover_force_n=F_HOVER))
    other = replace(base, mag=replace(RM3100_MAG, rate_hz=10.0),
                    baro=replace(base.baro, rate_hz=1.0))
    a, b = Imu(base, seed=5), Imu(other, seed=5)
    for k in range(300):
        sa = a.sample(k * 1000, state(F=F_HOVER), (0.0, 0.0, 0.0))
        sb = b.sample(k * 1000, state(F=F_HOVER), (0.0, 0.0, 0.0))
        assert sa is not None and sb is not None
        assert (sa.xgyro, sa.ygyro, sa.zgyro, sa.xacc, sa.yacc, sa.zacc) == (
            sb.xgyro, sb.ygyro, sb.zgyro, sb.xacc, sb.yacc, sb.zacc)
