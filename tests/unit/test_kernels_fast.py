"""The shortcuts inside the general functions against the full arithmetic they skip: the
same bits (up to the sign of a zero state component, which no output sees), interpreted and
compiled. sitl.plant.rk4_step for a diagonal J against its full products; the statistics of
sitl.kernels.trace (the hold command's X = R^T, one atan2 only where a maximum may change, the
final window's first sample found once) against a plain statement of TraceStats' reductions
with an atan2 and the window test at every sample.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from fcu.math.so3 import rodrigues
from fcu.vehicle import thesis_vehicle
from sitl import plant as sp
from sitl.kernels import trace

numba = pytest.importorskip("numba")
from sitl.campaign import batch as cb  # noqa: E402
from tests.unit.kernel_helpers import gauss_vec, jitted, plant_constants  # noqa: E402

kc = cb.kernels()
VEH = thesis_vehicle()
I3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("lag", [0.0, 0.02])
@pytest.mark.parametrize("attitude_only", [True, False])
def test_diagonal_rk4_is_the_full_products(lag: float, attitude_only: bool) -> None:
    veh = replace(VEH, motor_tau_s=lag) if lag else VEH
    cfg, plant, c = plant_constants(veh, attitude_only)
    assert c[-1] == 1.0  # the thesis vehicle's J is diagonal
    full = (*c[:-1], 0.0)  # the same constants, every product formed
    step = jitted(sp.rk4_step)
    rng = random.Random("diag")
    s = plant.initial_state(rodrigues(gauss_vec(rng, 3)), gauss_vec(rng, 3, 3.0))
    for _ in range(500):
        F = tuple(rng.uniform(-1.0, 1.3 * cfg.fmax) for _ in range(4))
        dM = gauss_vec(rng, 3, 0.01)
        ref = sp.rk4_step(full, s.q, s.Omega, s.p, s.v, s.F, F, dM)
        got = sp.rk4_step(c, s.q, s.Omega, s.p, s.v, s.F, F, dM)
        assert got == ref
        assert step(c, s.q, s.Omega, s.p, s.v, s.F, F, dM) == got
        assert step(full, s.q, s.Omega, s.p, s.v, s.F, F, dM) == ref
        s = sp.PlantState(*ref)
    tilted = replace(cfg, J=(0.015, 2e-4, 0.0, 2e-4, 0.016, 0.0, 0.0, 0.0, 0.025))
    Ji = sp.inv_sym(tilted.J)
    assert sp.step_constants(tilted, plant.h, plant.rotor_torque, Ji, 0.0, 0.0)[-1] == 0.0


def _naive_update(st: tuple[float, ...], k: int, eR: float, eW: float, x: float, y: float,
                  W11: float, W12: float, W22: float, r: float, exists: bool, w0: float,
                  h_us: int) -> tuple[float, ...]:
    """TraceStats' reductions after sample k (theta deg, |eW| deg/s, |eR|, |eW| rad/s) in
    their plain form: first_eR, last_eR, last_eW, max_eR, max_eW, inside, last_out,
    win_all_in, win_max_eR, win_max_eW, win_max_q."""
    first, _, _, mx_R, mx_W, inside, last_out, win_in, wR, wW, wq = st
    q = W11 * x * x + 2.0 * W12 * x * y + W22 * y * y
    ins = exists and q <= r
    in_region = ins if exists else (eR <= 2.0 and eW <= 2.0)
    if k == 0:
        first = eR
    mx_R, mx_W = trace.nmax(mx_R, eR), trace.nmax(mx_W, eW)
    inside += 1.0 if ins else 0.0
    last_out = last_out if in_region else float(k)
    if (k * h_us) / 1e6 >= w0:
        win_in = win_in if in_region else 0.0
        wR, wW, wq = trace.nmax(wR, eR), trace.nmax(wW, eW), trace.nmax(wq, q)
    return (first, eR, eW, mx_R, mx_W, inside, last_out, win_in, wR, wW, wq)


def _full_errors(R: tuple[float, ...], Om: tuple[float, ...], Rd: tuple[float, ...],
                 Wd: tuple[float, ...]) -> tuple[float, float, float, float]:
    """sitl.metrics.true_errors for one sample, every product of X = R^T Rd formed: (theta
    deg, |eW| deg/s, |eR|, |eW| rad/s)."""
    X = [sum(R[3 * m + i] * Rd[3 * m + j] for m in range(3)) for i in range(3)
         for j in range(3)]
    e = (0.5 * ((X[5] - X[7]) - (X[7] - X[5])) * 0.5, 0.5 * ((X[6] - X[2]) - (X[2] - X[6]))
         * 0.5, 0.5 * ((X[1] - X[3]) - (X[3] - X[1])) * 0.5)
    w = [Om[i] - (X[3 * i] * Wd[0] + X[3 * i + 1] * Wd[1] + X[3 * i + 2] * Wd[2])
         for i in range(3)]
    Psi = 0.5 * (3.0 - (X[0] + X[4] + X[8]))
    nR = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    nW = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    return math.atan2(nR, 1.0 - Psi) * trace.RAD2DEG, nW * trace.RAD2DEG, nR, nW


def test_errors_and_statistics_are_the_plain_reductions() -> None:
    rng = random.Random("fast-stats")
    upd, errs = jitted(trace.update), jitted(trace.sample_errors)
    naive0 = (math.nan, math.nan, math.nan, -math.inf, -math.inf, 0.0, -1.0, 1.0, -math.inf,
              -math.inf, -math.inf)
    for trial in range(40):
        n = 400
        hold = trial % 2 == 0
        Rd = I3 if hold else rodrigues(gauss_vec(rng, 3))
        Wd = (0.0, 0.0, 0.0) if hold else gauss_vec(rng, 3, 0.3)
        assert trace.is_hold(Rd, Wd) == hold
        exists = trial % 5 != 4
        W11, W12, W22, r = 0.02, -0.007, 0.03, rng.uniform(1e-5, 1e-3)
        h_us, w0 = 1000, rng.uniform(0.0, 0.5)
        k_win = trace.window_start(w0, h_us, n - 1)
        ref, st, stc = naive0, trace.START, trace.START
        # a decaying error with noise, ties (repeated samples), a jump near pi, a NaN
        phi, om = gauss_vec(rng, 3, 2.0), gauss_vec(rng, 3, 2.0)
        for k in range(n):
            a = math.exp(-k / 80.0)
            if k in (50, 51, 52):
                v = (math.pi - 1e-9, 0.0, 0.0)
            elif k % 37 == 5:
                v = phi  # an exact tie with the start
            else:
                v = tuple(a * x + 1e-3 * rng.gauss(0.0, 1.0) for x in phi)
            R = rodrigues(v)
            if trial in (6, 7) and k == 300:  # a non-finite R takes the full products
                R = (math.nan if trial == 7 else math.inf, *R[1:])
            Om = tuple(a * x for x in om)
            e = _full_errors(R, Om, Rd, Wd)
            ref = _naive_update(ref, k, *e, W11, W12, W22, r, exists, w0, h_us)
            y, x, nW = trace.sample_errors(R, Om, Rd, Wd, hold)
            assert (y, nW) == (e[2], e[3]) or math.isnan(e[2])
            assert math.atan2(y, x) * trace.RAD2DEG == e[0] or math.isnan(e[0])
            assert errs(R, Om, Rd, Wd, hold) == (y, x, nW) or math.isnan(y)
            if hold:  # the hold's shortcut against the full products of the same command
                assert trace.sample_errors(R, Om, Rd, Wd, False) == (y, x, nW) \
                    or math.isnan(y)
            st = trace.update(st, k, y, x, nW, W11, W12, W22, r, exists, k >= k_win)
            stc = upd(stc, k, y, x, nW, W11, W12, W22, r, exists, k >= k_win)
            assert np.array_equal(trace.finish(st), ref, equal_nan=True)
            assert np.array_equal(stc, st, equal_nan=True)


def test_window_start_is_the_first_sample_of_the_window() -> None:
    for h_us in (1000, 250, 3333):
        for w0 in (0.0, 0.8, 4.0, 0.0333, 1e9):
            n = 5000
            first = next((k for k in range(n + 1) if (k * h_us) / 1e6 >= w0), n + 1)
            assert trace.window_start(w0, h_us, n) == first


def test_below_is_conservative_near_ties_and_at_pi() -> None:
    # a sample below the maximum by less than the margin takes the atan2
    assert not trace.below(math.sin(1.0 - 1e-12), math.cos(1.0 - 1e-12), math.sin(1.0),
                          math.cos(1.0))
    assert trace.below(math.sin(0.5), math.cos(0.5), math.sin(1.0), math.cos(1.0))
    assert not trace.below(math.sin(1.0), math.cos(1.0), math.sin(0.5), math.cos(0.5))
    assert not trace.below(math.nan, 1.0, 0.1, 0.9)
    # around pi / 2 and pi
    for t, tm in ((math.pi / 2 - 1e-15, math.pi / 2 + 1e-15), (math.pi - 1e-12, math.pi)):
        assert not trace.below(math.sin(t), math.cos(t), math.sin(tm), math.cos(tm))
    y, x = math.sin(0.3), math.cos(0.3)
    e = math.atan2(y, x) * trace.RAD2DEG
    assert trace.may_raise(-math.inf, 0.0, 1.0, y, x)
    m = trace.raise_max(-math.inf, 0.0, 1.0, y, x, e)
    assert m == (e, y, x)
    # a NaN sample takes its (NaN) angle and makes the maximum NaN, which then stays NaN
    assert trace.may_raise(*m, math.nan, 1.0)
    n = trace.raise_max(*m, math.nan, 1.0, math.nan)
    assert math.isnan(n[0]) and not trace.may_raise(*n, y, x)
    # a sample well below the maximum: its angle is not read (any number will do)
    assert not trace.may_raise(*m, math.sin(0.1), math.cos(0.1))
    assert trace.raise_max(*m, math.sin(0.1), math.cos(0.1), 1e300) == m


def test_non_diagonal_inertia_and_a_moving_frame_take_the_general_path() -> None:
    # a lane with a tilted command (not the hold) and a lane past overflow still match the
    # reference runner: tests/unit/test_kernels.py flies the rest.
    from sitl.campaign import cases as cc
    from sitl.campaign.schema import DesignChoice
    from sitl.references import AttitudeHold
    from sitl.runner import run

    info = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                            VEH)
    rng = random.Random("tilt")
    rv, om = cc._axes_ic(40.0, 50.0, rng)
    spec = cc.Case(info, 4000, "random-axes", rv, om, "random", 3, "none", "robust", 300_000,
                   1000, 0.2, cc.vehicle_id(VEH)).spec(VEH)
    tilted = replace(spec, reference=AttitudeHold(rodrigues((0.2, -0.1, 0.3))))
    assert cb.unsupported(tilted) is None
    ref = run(tilted)
    row, hist = cb.fly_one(tilted)
    assert np.array_equal(hist[:, :4], ref.arrays["q"])
    assert row == cb.row_of_result(ref)


def test_a_non_diagonal_inertia_flies_the_general_step() -> None:
    from sitl.campaign import cases as cc
    from sitl.campaign.schema import DesignChoice
    from sitl.runner import run

    veh = replace(VEH, inertia_kgm2=((0.015, 2e-4, -1e-4), (2e-4, 0.016, 3e-4),
                                     (-1e-4, 3e-4, 0.025)))
    info = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                            veh)
    rv, om = cc._axes_ic(90.0, 80.0, random.Random("nondiag"))
    spec = cc.Case(info, 4000, "random-axes", rv, om, "random", 4, "random", "robust",
                   300_000, 1000, 0.2, cc.vehicle_id(veh)).spec(veh)
    ref = run(spec)
    row, hist = cb.fly_one(spec)
    assert np.array_equal(hist[:, 4:], ref.arrays["Omega"])
    assert row == cb.row_of_result(ref)
