"""The compiled kernels (sitl.kernels.compiled) against the interpreted code they compile.

One source: fcu.math.kernels (law, errors, mixer), sitl.plant.rk4_step, sitl.kernels.streams
and sitl.kernels.trace run in CPython and, registered with numba, inside the kernels. Here:
each function compiled equals itself interpreted, bit for bit (numba without fastmath keeps
IEEE operations in the source's order); whole runs in the kernels equal the reference
runner's, state for state; lanes are independent (alone, in any batch, any thread count, a
NaN or diverging neighbour); the fcu imports and flies without numba; fcu.design's Lambert W0
agrees with scipy's.
"""

from __future__ import annotations

import math
import random
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from fcu.math import kernels as fk
from fcu.math.so3 import rodrigues
from fcu.vehicle import thesis_vehicle
from sitl import plant as sp
from sitl.campaign import batch as cb
from sitl.campaign import cases as cc
from sitl.campaign.schema import DesignChoice
from sitl.kernels import streams
from sitl.metrics import Outcome
from sitl.runner import run
from tests.support import ENV, PY

numba = pytest.importorskip("numba")
from tests.unit.kernel_helpers import gauss_vec, jitted, plant_constants  # noqa: E402

kc = cb.kernels()

VEH = thesis_vehicle()
VID = cc.vehicle_id(VEH)
STABLE = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                            VEH)
FAST = cc.DesignInfo.of(DesignChoice("super-acrobatic", "super-acrobatic", 0.336, 0.155,
                                     0.0118, "t"), VEH)


def test_fcu_kernels_compiled_equal_interpreted_bit_for_bit() -> None:
    rng = random.Random("kernels")
    errs, geo = jitted(fk.attitude_errors), jitted(fk.geometric_torque)
    rob = jitted(fk.robust_torque)
    mix, ctl = jitted(fk.mix), jitted(fk.controls)
    for _ in range(3000):
        R, Rd = rodrigues(gauss_vec(rng, 3, 2.0)), rodrigues(gauss_vec(rng, 3, 2.0))
        Om, Wd, dWd = gauss_vec(rng, 3, 3.0), gauss_vec(rng, 3), gauss_vec(rng, 3)
        e = fk.attitude_errors(R, Om, Rd, Wd, dWd)
        assert errs(R, Om, Rd, Wd, dWd) == e
        J = (0.012, 1e-4, -2e-4, 1e-4, 0.013, 3e-4, -2e-4, 3e-4, 0.021)
        Ji = tuple(np.linalg.inv(np.array(J).reshape(3, 3)).ravel().tolist())
        g = (Om, e[1], e[2], e[3], J, 0.3, 0.1)
        assert geo(*g) == fk.geometric_torque(*g)
        r = (Om, e[1], e[2], e[3], J, Ji, 0.3, 0.1, 0.01, 0.02, 0.03, 0.5)
        M = fk.robust_torque(*r)
        assert rob(*r) == M
        scale = 10.0 ** rng.uniform(-6.0, 1.0)
        for m in ((rng.uniform(0.0, 40.0), M[0] * scale, M[1] * scale, M[2] * scale),
                  (rng.uniform(-5.0, 40.0), 0.0, 0.0, 0.0), (10.0, 0.0, 0.0, M[2]),
                  (10.0, M[0], -0.0, 0.0)):
            a = (*m, 8.0, 1.0 / (4.0 * 0.17), 1.0 / (4.0 * 0.016))
            out = fk.mix(*a)
            assert mix(*a) == out
            assert ctl(*out[:4], 8.0) == fk.controls(*out[:4], 8.0)


@pytest.mark.parametrize("lag", [0.0, 0.02])
@pytest.mark.parametrize("attitude_only", [True, False])
def test_plant_step_compiled_equals_interpreted(lag: float, attitude_only: bool) -> None:
    veh = replace(VEH, motor_tau_s=lag) if lag else VEH
    cfg, plant, c = plant_constants(veh, attitude_only)
    step = jitted(sp.rk4_step)
    rng = random.Random("plant")
    s = plant.initial_state(rodrigues(gauss_vec(rng, 3)), gauss_vec(rng, 3, 2.0))
    for _ in range(500):
        F = tuple(rng.uniform(-1.0, 1.3 * cfg.fmax) for _ in range(4))
        dM = gauss_vec(rng, 3, 0.01)
        nxt = sp.rk4_step(c, s.q, s.Omega, s.p, s.v, s.F, F, dM)
        assert step(c, s.q, s.Omega, s.p, s.v, s.F, F, dM) == nxt
        assert plant.step(s, F, dM) == nxt
        s = sp.PlantState(*nxt)


def _ball_one_by_one(base: int, j0: int, radius: float) -> tuple[float, float, float]:
    """Rejection from the cube, one try after the other: the plain statement of in_ball."""
    for t in range(64):
        j = j0 + 3 * t
        x, y, z = (2.0 * streams.unit(base, j + m) - 1.0 for m in range(3))
        if x * x + y * y + z * z <= 1.0:
            return (radius * x, radius * y, radius * z)
    return (0.0, 0.0, 0.0)


def test_ball_draws_are_the_first_accepted_try() -> None:
    ball = jitted(streams.in_ball)
    rng = random.Random("ball")
    k0, k1 = streams.stream_key("navigation:7")
    tries = []
    for n in range(20000):
        b = streams.base_word(k0, k1, n if n < 10000 else rng.getrandbits(32))
        for j0, radius in ((0, 0.05), (streams.J_SECOND, 0.2)):
            ref = _ball_one_by_one(b, j0, radius)
            assert streams.in_ball(b, j0, radius) == ref
            assert ball(b, j0, radius) == ref
        tries.append(next(t for t in range(64) if streams.cube(b, 3 * t)[3]))
    # every path of the batched first three tries is taken (try 0, 1, 2 and the loop)
    assert {0, 1, 2} <= set(tries) and max(tries) >= 3


def test_streams_compiled_equal_interpreted() -> None:
    nav, mix32 = jitted(streams.nav_errors), jitted(streams.mix32)
    rng = random.Random("streams")
    for _ in range(2000):
        x = rng.getrandbits(32)
        assert mix32(x) == streams.mix32(x)
        k0, k1 = streams.stream_key(f"navigation:{rng.randint(0, 10**6)}")
        n = rng.getrandbits(31)
        for kind in (streams.NAV_NONE, streams.NAV_RANDOM, streams.NAV_BIAS):
            a = (kind, k0, k1, n, 0.05, 0.2)
            assert nav(*a) == streams.nav_errors(*a)
    # the draws are uniform in the balls: bounds and moments
    k0, k1 = streams.stream_key("navigation:1")
    pts = np.array([streams.nav_errors(streams.NAV_RANDOM, k0, k1, n, 1.0, 2.0)[0]
                    for n in range(20000)])
    assert np.max(np.linalg.norm(pts, axis=1)) <= 1.0
    assert np.abs(pts.mean(axis=0)).max() < 0.02
    assert np.mean(np.sum(pts ** 2, axis=1)) == pytest.approx(0.6, abs=0.02)  # 3/5 r^2
    phi, chi = streams.nav_errors(streams.NAV_BIAS, k0, k1, 7, 0.05, 0.2)
    assert math.sqrt(sum(x * x for x in phi)) == pytest.approx(0.05, rel=1e-15)
    assert math.sqrt(sum(x * x for x in chi)) == pytest.approx(0.2, rel=1e-15)


def _case(info, ts, nav, seed, dist="none", law="robust", att=60.0, rate=100.0,
          dur=600_000, lag=None) -> cc.Case:
    rng = random.Random(f"case:{seed}:{nav}:{dist}")
    rv, om = cc._axes_ic(att, rate, rng)
    return cc.Case(info, ts, "random-axes", rv, om, nav, seed, dist, law, dur, 1000, 0.2, VID)


CASES = [(STABLE, 4000, "random", 1, "none", "robust"), (STABLE, 1000, "bias", 2, "constant",
         "robust"), (FAST, 4000, "none", 3, "random", "geometric"),
         (FAST, 10_000, "random", 4, "random", "robust"), (STABLE, 400_000, "random", 5, "none",
                                                            "robust")]


@pytest.mark.parametrize("args", CASES)
def test_a_kernel_run_is_the_reference_run_state_for_state(args) -> None:
    spec = _case(*args).spec(VEH)
    assert cb.unsupported(spec) is None
    ref = run(spec)
    row, hist = cb.fly_one(spec)
    assert np.array_equal(hist[:, :4], ref.arrays["q"])
    assert np.array_equal(hist[:, 4:], ref.arrays["Omega"])
    assert row == cb.row_of_result(ref)
    assert row["outcome"] == ref.outcome.value


def test_motor_lag_runs_in_the_kernels_too() -> None:
    veh = replace(VEH, motor_tau_s=0.02)
    spec = _case(STABLE, 4000, "random", 9).spec(veh)
    ref = run(spec)
    _, hist = cb.fly_one(spec)
    assert np.array_equal(hist[:, :4], ref.arrays["q"])


def test_a_lane_gives_the_same_row_alone_and_in_any_batch() -> None:
    specs = [_case(STABLE if i % 2 else FAST, (1000, 4000, 20_000)[i % 3],
                   ("random", "bias", "none")[i % 3], i, ("none", "constant", "random")[i % 3],
                   att=10.0 * i, dur=300_000).spec(VEH) for i in range(13)]
    whole = cb.run_batch(specs)
    for i in (0, 6, 12):
        assert cb.run_batch([specs[i]]) == [whole[i]]
    assert cb.run_batch(specs[3:9], threads=1) == whole[3:9]
    # other partners (lanes fly in pairs: sitl.kernels.compiled.WAYS), the last one alone
    assert cb.run_batch(specs[1:], threads=1) == whole[1:]
    assert cb.run_batch(specs + specs[:5], threads=2) == whole + whole[:5]


def test_a_nan_or_diverging_lane_ends_alone() -> None:
    good = [_case(STABLE, 4000, "random", i, dur=300_000).spec(VEH) for i in range(4)]
    alone = cb.run_batch(good)
    nan = replace(good[0], R0=(math.nan,) * 9)
    spin = replace(good[1], Omega0=(math.radians(2500.0), 0.0, 0.0))
    huge = replace(good[2], Omega0=(1e200, 0.0, 0.0))  # overflows to inf within the step
    rows = cb.run_batch([good[0], nan, good[1], spin, good[2], huge, good[3]])
    assert [rows[i] for i in (0, 2, 4, 6)] == alone
    assert rows[1]["outcome"] == Outcome.NAN.value and rows[1]["sim_s"] == 0.0
    assert rows[3]["outcome"] == Outcome.DIVERGED.value and rows[3]["sim_s"] == 0.0
    assert rows[5]["outcome"] in (Outcome.NAN.value, Outcome.DIVERGED.value)
    for bad, row in ((nan, rows[1]), (spin, rows[3]), (huge, rows[5])):
        assert row == cb.row_of_result(run(bad))  # what the reference runner says


def test_the_cache_directory_is_keyed_by_every_source() -> None:
    import os

    assert os.path.basename(kc.CACHE_DIR) != ""
    assert numba.config.CACHE_DIR == kc.CACHE_DIR
    names = {m.__name__ for m in kc._SOURCES}
    assert {"fcu.math.kernels", "sitl.plant", "sitl.kernels.streams",
            "sitl.kernels.trace"} <= names


_BLOCK_NUMBA = r"""
import importlib.abc, sys
class _NoNumba(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "numba" or name.startswith(("numba.", "llvmlite")):
            raise ImportError("numba is blocked for this test")
        return None
sys.meta_path.insert(0, _NoNumba())
import fcu.loop  # noqa: F401
from fcu.math.controller import AttitudeController
from fcu.math.laws import Command, Gains, RobustBounds, RobustLaw
from fcu.math.mixer import QuadXMixer
from fcu.math.so3 import rodrigues
law = RobustLaw(Gains(0.06, 0.03, 0.006), (0.012, 0, 0, 0, 0.012, 0, 0, 0, 0.02),
                RobustBounds(0.001, 0.002, 0.5))
ctl = AttitudeController(law, QuadXMixer(0.17, 0.016, 8.0))
for k in range(50):
    out = ctl.tick(rodrigues((0.3 - 0.005 * k, 0.1, 0.0)), (0.1, 0.0, 0.0), Command(), 12.0)
assert all(0.0 <= u <= 1.0 for u in out.controls)
bad = [m for m in sys.modules if m == "numba" or m.startswith(("numba.", "scipy"))]
assert not bad, bad  # the fcu imports neither numba nor scipy
from sitl.campaign import batch
assert batch.kernels() is None  # the SITL knows, and campaigns fall back to the reference
assert not [m for m in sys.modules if m == "numba" or m.startswith("numba.")]
print("ok", out.controls[0])
"""


def test_the_fcu_imports_and_flies_without_numba() -> None:
    r = subprocess.run([PY, "-c", _BLOCK_NUMBA], env=ENV, capture_output=True, text=True,
                       timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok ")


def test_lambert_w0_matches_scipy() -> None:
    from scipy.special import lambertw

    from fcu.design import bounds

    x = np.concatenate([np.logspace(-300, 300, 4001), np.linspace(-0.3, 0.0, 301),
                        [0.0, 1.0, math.e]])
    w = bounds.lambert_w0(x)
    ref = np.real(lambertw(x, 0))
    assert np.max(np.abs(w - ref) / np.maximum(np.abs(ref), 1e-300)) < 1e-15
    near = np.linspace(-1.0 / math.e + 1e-12, -0.3, 200)
    assert np.allclose(bounds.lambert_w0(near), np.real(lambertw(near, 0)), rtol=1e-13)
    assert math.isnan(bounds.lambert_w0(-1.0)) and bounds.lambert_w0(0.0) == 0.0
    # TsMAX (5.16) of a design by lambert_w0 (the fallback without scipy): to 1e-12 relative
    from sitl.scenarios import problem_for

    p = problem_for(VEH, "stable")
    k = bounds.table51(0.06243, 0.03433, 0.006371, p.lambda_min, p.lambda_max, p.conventions)
    L = k["L"]
    K = (k["c3"] / k["c4"]) * np.sqrt(np.abs(k["c1"] / k["c2"])) / (L * k["T"])
    assert float(bounds.lambert_w0(L * K) / L) == pytest.approx(
        float(bounds.ts_max_from(**k)), rel=1e-12)
