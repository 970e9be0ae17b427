"""sitl.kernels.imu_compiled.CompiledImu against sitl.imu.Imu: the same HIL_SENSOR samples,
bit for bit, on a tumbling, accelerating, climbing trajectory with the rotors changing, late
and repeated calls, and a power cycle mid-run (the reference is the interpreted Imu itself)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

pytest.importorskip("numba")

from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl import estimation  # noqa: E402
from sitl import imu as si  # noqa: E402
from sitl.kernels.imu_compiled import CompiledImu  # noqa: E402
from sitl.plant import PlantConfig, PlantState  # noqa: E402


def _trajectory(n: int):
    """(t_us, state, accel_ned) samples: 1 kHz with a late call, a repeated time and a gap."""
    t = 0
    for k in range(n):
        a = 0.003 * k
        ux, uy, uz = math.cos(a), math.sin(a) * 0.6, math.sin(a) * 0.8  # a unit axis
        h = 0.5 * 2.5 * math.sin(0.5 * a)  # half the tilt angle, up to 143 deg
        q = (math.cos(h), math.sin(h) * ux, math.sin(h) * uy, math.sin(h) * uz)
        w = (3.0 * math.sin(a), -2.0 * math.cos(0.7 * a), 0.5 + 40.0 * (k == 700))  # a spike
        F = tuple(0.0 if (k // 300) % 5 == 3 and i == 2 else 2.0 + math.sin(a + i)
                  for i in range(4))
        s = PlantState(q, w, (0.0, 0.0, -0.01 * k), (0.0, 0.0, 0.0), F)
        yield t, s, (0.3 * math.cos(a), -0.2, 9.0 * math.sin(a))
        t += 1000
        if k == 400:
            t += 7300  # late: every sensor due at once
        if k == 500:
            t -= 1000  # the same time again


@pytest.mark.parametrize("walk", [True, False])
def test_compiled_imu_gives_the_interpreted_samples(walk: bool) -> None:
    cfg = PlantConfig.from_vehicle(thesis_vehicle(), attitude_only=False)
    config = estimation.make_imu(cfg, 3).config
    if not walk:
        config = replace(config, gyro=replace(config.gyro, bias_random_walk=0.0),
                         accel=replace(config.accel, bias_random_walk=0.0))
    ref, fast = si.Imu(config, seed=3), CompiledImu(config, seed=3)
    n_same = 0
    for k, (t, s, acc) in enumerate(_trajectory(1500)):
        if k == 900:
            ref.power_cycle(t)
            fast.power_cycle(t)
        a, b = ref.sample(t, s, acc), fast.sample(t, s, acc)
        assert a == b, (k, a, b)
        if a is not None:
            n_same += 1
            assert all(type(x) is type(y) for x, y in zip(a, b, strict=True))
    assert n_same >= 1400
