"""fcu.math.estimator.update_state (the compiled SITL's estimator update) is
AttitudeEstimator.update: the same estimate, bias, rate and alignment after every sample of
a sequence that goes through the whole policy (alignment restarts while moving, the
alignment, rejected gyro/accel/mag samples, time going backwards or repeated, gaps clamped to
dt_max, accel gating at high rates and off-g, the magnetometer's inclination gate), and the
same event counters and health flags (a clipping gyro, a frozen gyro, a persistent accel
disagreement, a reset when the quaternion leaves its bounds)."""

from __future__ import annotations

import math
import random
from dataclasses import astuple

from fcu.math import estimator as fe
from sitl import estimation


def _sequence(rng: random.Random, n: int):
    """(t_us, gyro, accel or None, mag or None) samples at 1 kHz with every kind of event."""
    t = 0
    g = 9.80665
    for k in range(n):
        t += 1000
        if k % 997 == 500:
            t += 80_000  # a gap longer than dt_max
        if k % 1499 == 700:
            t -= 3000  # backwards
        if k % 1733 == 900:
            t -= 1000  # repeated
        moving = 200 < k < 260 or 2500 < k < 3200
        w = 0.8 if moving else 0.01
        gyro = tuple(rng.gauss(0.0, w) for _ in range(3))
        if k % 611 == 0:
            gyro = (math.nan, 0.0, 0.0)
        if k % 877 == 3:
            gyro = (0.0, 100.0, 0.0)  # beyond range
        if 4000 < k < 4003:
            gyro = (0.0, 0.0, 34.5)  # at the clip level (0.98 of 2000 deg/s), in range
        if 4200 < k < 4300:
            gyro = (0.001, 0.002, -0.001)  # frozen: 99 identical samples
        tilt = 0.3 + 0.01 * rng.gauss(0.0, 1.0)
        if 4500 < k < 6200:
            tilt += math.pi  # the accel upside down for 1.7 s: a persistent disagreement
        scale = 1.4 if 3300 < k < 3400 else 1.0  # off-g: gated
        acc = (0.0, -g * math.sin(tilt) * scale, -g * math.cos(tilt) * scale)
        acc = tuple(a + rng.gauss(0.0, 0.05) for a in acc)
        if k % 733 == 5:
            acc = (math.inf, 0.0, 0.0)
        mag = None
        if k % 10 == 0:
            mag = (0.18, -0.03, 0.14) if k % 70 else (0.0, 0.0, 0.3)  # some off-inclination
            if k % 1010 == 0:
                mag = (0.0, 0.0, 0.0)
        yield t, gyro, (None if k % 53 == 7 else acc), mag


def test_update_state_is_the_class_sample_by_sample() -> None:
    est = estimation.make_estimator()
    K, KM = est._k, est._km
    st = fe.initial_state(K[4])
    advanced = 0
    for t, gyro, acc, mag in _sequence(random.Random("state"), 6000):
        ok = est.update(t, gyro, acc, mag)
        st, ok2 = fe.update_state(st, t, *gyro, acc is not None, *(acc or (0.0,) * 3),
                                  mag is not None, *(mag or (0.0,) * 3), K, KM)
        assert ok == ok2
        advanced += ok
        assert st[0] == est.q and st[1] == est.bias and st[2] == est.rate
        assert st[5] == est.aligned and (st[3] if st[4] else None) == est.t_us
        assert st[6] == est._anorm
        hl = st[8]
        assert hl[0] == astuple(est.counters)
        assert fe.state_degraded(st, est.cfg.frozen_n) == est.degraded
        assert hl[6] == est.accel_disagree
    c = est.counters
    assert c.gyro_clipped and c.gyro_frozen and c.accel_disagree
    # the sequence went through the policy's branches
    assert advanced > 4000 and c.rejected_gyro and c.rejected_accel and c.rejected_mag
    assert c.time_backwards and c.time_repeated and c.gaps and c.accel_gated and c.mag_disagree


def test_a_reset_keeps_the_counts() -> None:
    """A quaternion out of its bounds (integrate's ok False: impossible with range-checked
    inputs, forced here in both through an estimate that is not a unit quaternion) resets
    the state as AttitudeEstimator.reset resets the class: realign, counts kept, ``resets``
    one up."""
    est = estimation.make_estimator()
    K, KM = est._k, est._km
    st = fe.initial_state(K[4])
    rest = (0.0, 0.0, 0.0, True, 0.0, 0.0, -9.8, False, 0.0, 0.0, 0.0)
    for k in range(600):  # aligned at rest
        est.update(1000 * k, rest[:3], rest[4:7])
        st, _ = fe.update_state(st, 1000 * k, *rest, K, KM)
    assert st[5] and est.aligned
    est._q = (0.1, 0.0, 0.0, 0.0)
    assert not est.update(600_000, rest[:3], rest[4:7])
    out, ok = fe.update_state(((0.1, 0.0, 0.0, 0.0), *st[1:]), 600_000, *rest, K, KM)
    assert not ok and not out[5] and not out[4] and not est.aligned and est.t_us is None
    assert est.counters.resets == 1 and out[8][0] == astuple(est.counters)
    assert out[8][0] == fe.bump(st[8][0], fe.C_RESETS)
    assert out[:8] == fe.initial_state(K[4])[:8]


def test_the_counters_are_the_classes_fields() -> None:
    assert tuple(estimation.counters_dict(estimation.make_estimator())) == fe.COUNTERS
    assert len(fe.NO_COUNTS) == 13  # bump's width
    one = fe.bump(fe.NO_COUNTS, fe.C_GAPS)
    assert one[fe.COUNTERS.index("gaps")] == 1 and sum(one) == 1
