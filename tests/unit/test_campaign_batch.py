"""The batched runner (sitl.campaign.batch, the compiled kernels) against the reference runner.

The kernels compile the reference's own functions (sitl.kernels.compiled), so the expected
numbers here are the reference runner's own results, compared for exact equality: outcomes,
errors, ellipse fractions, settle times, reduced by the one statistics code
(batch.row_of_result). Cases cover the navigation kinds (4.2)-(4.5), the disturbance kinds
(gusts fall back to the reference), both laws (3.21)/(4.13), sample times from one plant step
to far above TsMAX (diverging runs), a run stopped at once by the spin limit, and batches of
any composition and thread count.
"""

from __future__ import annotations

import math
import random

import pytest

from fcu.vehicle import thesis_vehicle
from sitl.campaign import batch as cb
from sitl.campaign import cases as cc
from sitl.campaign import execute as cx
from sitl.campaign.schema import DesignChoice
from sitl.campaign.stats import stats_of_result
from sitl.metrics import Outcome
from sitl.runner import run
from sitl.scenarios import problem_for

VEH = thesis_vehicle()
VID = cc.vehicle_id(VEH)


def _info(mode: str, kR: float, kW: float, c: float) -> cc.DesignInfo:
    return cc.DesignInfo.of(DesignChoice(mode, mode, kR, kW, c, "test"), VEH)


# The stable-mode design for TsMAX = 10 ms ('thesis' reading) that fcu.design.search gives;
# any admissible gains would do, these fly slowly enough to diverge at Ts = 1 s.
STABLE = _info("stable", 0.06243, 0.03433, 0.006371)
FAST = _info("super-acrobatic", 0.336, 0.155, 0.0118)


def _cases(law: str = "robust", duration_us: int = 2_000_000) -> list[cc.Case]:
    rng = random.Random("test-batch")
    out = []
    for info in (STABLE, FAST):
        for ts in (1000, 4000, 50_000, 400_000):
            for nav, dist in (("random", "none"), ("bias", "constant"), ("none", "random"),
                              ("random", "gust")):
                rv, om = cc._axes_ic(rng.uniform(0.0, 170.0), rng.uniform(0.0, 200.0), rng)
                out.append(cc.Case(info, ts, "random-axes", rv, om, nav, rng.randint(0, 999),
                                   dist, law, duration_us, 1000, 0.2, VID))
    # One run the spin limit (2000 deg/s, sitl.runner.SPIN_LIMIT) stops at the first update.
    out.append(cc.Case(STABLE, 4000, "random-axes", (0.1, 0.0, 0.0),
                       (math.radians(2500.0), 0.0, 0.0), "random", 1, "none", law,
                       duration_us, 1000, 0.2, VID))
    return out


@pytest.mark.parametrize("law", ["robust", "geometric"])
def test_batched_rows_equal_the_reference_runner_s(law):
    cases = _cases(law)
    specs = [c.spec(VEH) for c in cases]
    ref = []
    for sp in specs:
        r = run(sp)
        row = stats_of_result(r)
        # The statistics reproduce the reference's own summary and outcome (sitl.metrics).
        assert row["outcome"] == r.outcome.value
        assert row["inside_fraction"] == r.summary["inside_ellipse_fraction"]
        assert row["max_eR_deg"] == r.summary["max_eR_deg"]
        assert row["final_eW_dps"] == r.summary["final_eW_dps"]
        assert row["settle_time_s"] == r.summary["time_in_region_from_s"]
        # The campaign's scalar statistics (libm atan2) agree with numpy's to rounding.
        mine = cb.row_of_result(r)
        for k, v in row.items():
            if isinstance(v, float) and not isinstance(v, bool):
                assert mine[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
            else:
                assert mine[k] == v, k
        ref.append(mine)
    ok = [i for i, sp in enumerate(specs) if cb.unsupported(sp) is None]
    assert len(ok) == len(specs) - 8  # the gust cases go to the reference runner
    got = cb.run_batch([specs[i] for i in ok])
    assert got == [ref[i] for i in ok]
    assert cb.run_batch([specs[i] for i in ok], threads=1) == got
    outcomes = {r["outcome"] for r in ref}
    assert {"CONVERGED", "DIVERGED"} <= outcomes  # the cases reach both ends
    assert ref[-1]["outcome"] == Outcome.DIVERGED.value and ref[-1]["sim_s"] == 0.0


def test_statistics_do_not_depend_on_chunks_or_batch_composition():
    cases = _cases(duration_us=1_000_000)
    specs = [c.spec(VEH) for c in cases if c.disturbance != "gust"]
    whole = cb.run_batch(specs, chunk=256)
    assert cb.run_batch(specs, chunk=7) == whole
    assert cb.run_batch(specs, threads=1) == whole
    sub = list(range(0, len(specs), 3))
    assert cb.run_batch([specs[i] for i in sub]) == [whole[i] for i in sub]
    assert cb.run_batch(specs[::-1], threads=2) == whole[::-1]
    for i in (0, 5, len(specs) - 1):  # alone, as one lane
        assert cb.run_batch([specs[i]]) == [whole[i]]


def test_unsupported_specs_fall_back_to_the_reference():
    from dataclasses import replace

    case = _cases(duration_us=200_000)[0]
    sp = case.spec(VEH)
    assert cb.unsupported(sp) is None
    assert cb.unsupported(replace(sp, attitude_only=False)) is not None
    assert cb.unsupported(replace(sp, imu=True)) is not None
    assert cb.unsupported(replace(sp, disturbance="gust")) is not None
    assert cb.unsupported(replace(sp, nav="estimator")) is None  # the kernels fly it too
    # run_chunk: 'auto' with too few lanes and 'batched' give the same rows as 'reference'.
    cases = _cases(duration_us=200_000)[:5]
    ref = cx.run_chunk(VEH, cases, "reference")
    assert cx.run_chunk(VEH, cases, "batched") == ref
    assert cx.run_chunk(VEH, cases, "auto") == ref


def test_thesis_initial_condition():
    """7.6.1: Euler (0, 0, 45 deg) in (yaw, pitch, roll) order (2.31), 20 deg/s pitch rate."""
    rv, om = cc.thesis_ic()
    assert rv == pytest.approx((math.radians(45.0), 0.0, 0.0), abs=1e-15)
    assert om == pytest.approx((0.0, math.radians(20.0), 0.0), abs=1e-15)
    row = cc.Case(STABLE, 10_000, "thesis", rv, om, "none", 1, "none", "robust", 10_000, 1000,
                  0.2, VID).columns()
    assert row["attitude0_deg"] == pytest.approx(45.0, abs=1e-12)
    assert row["rate0_dps"] == pytest.approx(20.0, abs=1e-12)
    assert problem_for(VEH, "stable").mode.name == row["mode"]
