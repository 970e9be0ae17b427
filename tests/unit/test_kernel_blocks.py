"""sitl.kernels.blocks (lanes flown in blocks, vectorised across lanes) against
sitl.kernels.compiled's lane-by-lane loop (itself held to the reference runner by
test_kernels.py): the same outputs to the bit, whatever the block size or the lanes' company,
including the lanes that end early and the paths the vector stages hand to scalar passes."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

pytest.importorskip("numba")

from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl.campaign import batch as cb  # noqa: E402
from sitl.campaign import cases as cc  # noqa: E402
from sitl.campaign import stats as campaign_stats  # noqa: E402
from sitl.campaign.schema import DesignChoice  # noqa: E402
from sitl.kernels import blocks as kb  # noqa: E402
from sitl.kernels import compiled as kc  # noqa: E402

VEH = thesis_vehicle()
VID = cc.vehicle_id(VEH)
STABLE = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                          VEH)


def _specs(n: int, dur_us: int = 400_000) -> list:
    out = []
    for i in range(n):
        rng = random.Random(f"blocks:{i}")
        rv, om = cc._axes_ic(rng.uniform(0.0, 170.0), rng.uniform(0.0, 300.0), rng)
        out.append(cc.Case(STABLE, (4000, 1000, 2500, 10_000)[i % 4], "random-axes", rv, om,
                           ("random", "bias", "none", "random")[i % 4], i,
                           ("none", "constant", "random")[i % 3],
                           ("robust", "robust", "robust")[i % 3], dur_us, 1000, 0.2,
                           VID).spec(VEH))
    return out


def _fly_lanes(inp: dict, lanes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    N = inp["n"]
    out_f, out_i = np.zeros((N, kc.NO)), np.zeros((N, 3), dtype=np.int64)
    kc.fly_serial(lanes, *inp["args"], out_f, out_i, np.zeros((1, 7)), False, cb.est_rows(inp))
    return out_f, out_i


def _fly_blocks(inp: dict, lanes: np.ndarray, block: int, parallel: bool = False
                ) -> tuple[np.ndarray, np.ndarray]:
    N = inp["n"]
    out_f, out_i = np.zeros((N, kc.NO)), np.zeros((N, 3), dtype=np.int64)
    fly = kb.fly_blocks if parallel else kb.fly_blocks_serial
    fly(lanes, block, inp["args"][:kb.N_ARGS], out_f, out_i)
    return out_f, out_i


def _same(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray],
          lanes: np.ndarray) -> None:
    assert np.array_equal(a[0][lanes], b[0][lanes], equal_nan=True)
    assert np.array_equal(a[1][lanes], b[1][lanes])


def _bad_inputs() -> dict:
    """A batch whose lanes cover the stages' scalar passes and early ends: NaN and
    diverging states, a request the mixer refuses (an infinite gain), a design without an
    ellipse (the 2-degree box: every sample takes its angle), a tilted, moving command."""
    inp = cb._inputs(_specs(12))
    lf = inp["args"][0]
    lf[1, kc.F_Q:kc.F_Q + 4] = math.nan
    lf[3, kc.F_W] = math.radians(2500.0)  # above the spin limit at the first update
    lf[5, kc.F_KR] = math.inf  # the law's torque is not finite: the mixer refuses it
    lf[6, kc.F_EXISTS] = 0.0
    lf[7, kc.F_RD:kc.F_RD + 9] = (0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # yaw 90 deg
    lf[7, kc.F_WD:kc.F_WD + 3] = (0.0, 0.0, 0.3)
    lf[9, kc.F_W] = 1e200  # overflows within the first step
    return inp


@pytest.mark.parametrize("block", [1, 3, 4, 5, 32, 64])  # 64: clamped to BLOCK
def test_blocks_fly_every_lane_as_the_lane_loop_does(block: int) -> None:
    inp = _bad_inputs()
    lanes = np.arange(inp["n"], dtype=np.int64)
    ref = _fly_lanes(inp, lanes)
    _same(_fly_blocks(inp, lanes, block), ref, lanes)
    # the early ends happened, each to its own lane
    assert ref[1][1, 1] == kc.NAN and ref[1][3, 1] == kc.DIVERGED
    assert ref[1][5, 1] == kc.NAN and ref[1][9, 1] in (kc.NAN, kc.DIVERGED)
    assert (ref[1][[0, 2, 4, 6, 7, 8, 10, 11], 1] == kc.RUNNING).all()


def test_a_lane_is_the_same_in_any_company_and_on_both_cores() -> None:
    inp = _bad_inputs()
    lanes = np.arange(inp["n"], dtype=np.int64)
    whole = _fly_blocks(inp, lanes, 32)
    rng = np.random.default_rng(7)
    for _ in range(3):  # a shuffled subset, in blocks of 4, 8 lanes over both threads
        sub = rng.permutation(lanes)[:8]
        _same(_fly_blocks(inp, sub, 4, parallel=True), whole, sub)


def test_block_sizes_fill_every_thread_and_stay_in_four_lane_steps() -> None:
    assert kb.block_size(1000, 2) == kb.BLOCK
    assert kb.block_size(16, 2) == 8
    assert kb.block_size(10, 2) == 8  # 5 per thread, rounded up to the AVX2 width
    assert kb.block_size(1, 1) == 4
    assert kb.block_size(16, 1) == 16



@pytest.mark.parametrize("variant", ["geometric", "motor lag", "non-diagonal J", "tilted"])
def test_block_lanes_are_the_reference_runs_on_the_plants_other_paths(variant: str) -> None:
    """The branches of the shared functions that a hold with the robust law on the thesis
    vehicle does not take (the geometric law (3.21), the motor lag's stages, the general
    inertia products, the general command), each in a batch of 6 lanes through the blocks,
    row for row the reference runner's (sitl.runner.run)."""
    from dataclasses import replace

    from fcu.math.so3 import rodrigues
    from sitl.references import AttitudeHold
    from sitl.runner import run

    veh = VEH
    if variant == "motor lag":
        veh = replace(VEH, motor_tau_s=0.02)
    elif variant == "non-diagonal J":
        veh = replace(VEH, inertia_kgm2=((0.015, 2e-4, -1e-4), (2e-4, 0.016, 3e-4),
                                         (-1e-4, 3e-4, 0.025)))
    info = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                            veh)
    law = "geometric" if variant == "geometric" else "robust"
    specs = []
    for i in range(6):
        rv, om = cc._axes_ic(30.0 * i, 40.0 * i, random.Random(f"variant:{variant}:{i}"))
        sp = cc.Case(info, 4000, "random-axes", rv, om, ("random", "bias", "none")[i % 3], i,
                     ("none", "constant", "random")[i % 3], law, 200_000, 1000, 0.2,
                     cc.vehicle_id(veh)).spec(veh)
        if variant == "tilted":
            sp = replace(sp, reference=AttitudeHold(rodrigues((0.2, -0.1, 0.3 * i))))
        specs.append(sp)
    rows = cb.run_batch(specs, threads=1)
    assert rows == [cb.row_of_result(run(sp)) for sp in specs]


def _est_specs(n: int, dur_us: int = 300_000) -> list:
    out = []
    for i in range(n):
        rng = random.Random(f"est-blocks:{i}")
        # rates up to 400 deg/s: above the estimator's accel gate (2 rad/s) and bias-learning
        # limit, so its update leaves the common path's defaults (estimator_blocks' _fast_*)
        rv, om = cc._axes_ic(rng.uniform(0.0, 60.0), rng.uniform(0.0, (60.0, 400.0)[i % 3 > 0]),
                             rng)
        out.append(cc.Case(STABLE, (4000, 1000, 2500, 10_000)[i % 4], "random-axes", rv, om,
                           "estimator", i, ("none", "constant", "random")[i % 3],
                           "robust", dur_us, 1000, 0.2, VID,
                           stand_us=(0, 200_000)[i % 2]).spec(VEH))
    return out


def _est_bad_inputs() -> dict:
    """Estimator lanes (Ts 4, 1, 2.5 and 10 ms: IMU periods of 1 ms and 0.5 ms, sensed at
    every plant sample; stands of 0 and 0.2 s at least) with the early ends: a NaN attitude
    (its stand never aligns: STAND_FAILED, no sample), a spin above the limit at release
    (DIVERGED at the first check), a request the mixer refuses (an infinite gain: NAN at the
    first law update), a rate that overflows within the first step."""
    inp = cb._inputs(_est_specs(10))
    lf = inp["args"][0]
    lf[1, kc.F_Q:kc.F_Q + 4] = math.nan
    lf[3, kc.F_W] = math.radians(2500.0)
    lf[5, kc.F_KR] = math.inf
    lf[8, kc.F_W] = 1e200
    return inp


def _numpy_stats(est_out: np.ndarray, n_est: np.ndarray) -> np.ndarray:
    """est_stats (compiled.NEST columns) of the lane loop's rows by numpy.percentile and
    numpy.max (sitl.campaign.stats.error_stats), None as NaN."""
    out = np.full((est_out.shape[0], kc.NEST), np.nan)
    h = kc.NEST // 2  # the attitude error's columns, then the rate error's
    for i, n in enumerate(n_est.tolist()):
        for m in (0, 1):
            st = campaign_stats.error_stats(est_out[i, m, :n])
            out[i, h * m:h * m + h] = [np.nan if v is None else v for v in st.values()]
    return out


def _fly_est(inp: dict, lanes: np.ndarray, block: int | None = None, parallel: bool = False
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The lanes through the lane loop (block None: its estimation rows reduced by numpy) or
    sitl.kernels.estimator_blocks (the rows reduced in the kernel): out_f, out_i, est_stats."""
    from sitl.kernels import estimator_blocks as keb

    N = inp["n"]
    out_f, out_i = np.zeros((N, kc.NO)), np.zeros((N, 3), dtype=np.int64)
    if block is None:
        est_out = cb.est_rows(inp)
        kc.fly_serial(lanes, *inp["args"], out_f, out_i, np.zeros((1, 7)), False, est_out)
        est_stats = _numpy_stats(est_out, out_i[:, 2])
        compiled = np.full_like(est_stats, np.nan)  # the single vehicle's (batch.fly_one) way
        kc.est_stats_of(est_out, out_i[:, 2].copy(), compiled)
        assert np.array_equal(compiled[lanes], est_stats[lanes], equal_nan=True)
    else:
        est_stats = np.full((N, kc.NEST), np.nan)
        fly = keb.fly_est_blocks if parallel else keb.fly_est_blocks_serial
        fly(lanes, block, inp["args"], out_f, out_i, est_stats)
    return out_f, out_i, est_stats


def _same_est(a: tuple, b: tuple, lanes: np.ndarray) -> None:
    _same(a[:2], b[:2], lanes)
    assert np.array_equal(a[2][lanes], b[2][lanes], equal_nan=True)  # the estimation stats


@pytest.mark.parametrize("block", [1, 3, 4, 32, 64])  # 64: clamped to BLOCK
def test_estimator_blocks_fly_every_lane_as_the_lane_loop_does(block: int) -> None:
    """sitl.kernels.estimator_blocks against compiled._fly's estimator lanes (held to the
    reference runner by test_kernels_estimator.py): outputs, outcomes and every estimation
    row to the bit, with the stands flown in the block too."""
    inp = _est_bad_inputs()
    lanes = np.arange(inp["n"], dtype=np.int64)
    ref = _fly_est(inp, lanes)
    _same_est(_fly_est(inp, lanes, block), ref, lanes)
    from sitl.kernels import estimator_lane as el
    out = ref[1][:, 1]
    assert out[1] == el.STAND_FAILED and ref[1][1, 0] == 0
    assert out[3] == kc.DIVERGED and out[5] == kc.NAN and out[8] in (kc.NAN, kc.DIVERGED)
    assert (out[[0, 2, 4, 6, 7, 9]] == kc.RUNNING).all()
    # estimation rows were written: one per 1 kHz gyro sample of the 0.3 s flight, 299-300
    # (one fewer when the release falls between two of the gyro's samples)
    assert (ref[1][[0, 2, 4, 6, 7, 9], 2] > 250).all()


def test_an_estimator_lane_is_the_same_in_any_company_and_on_both_cores() -> None:
    inp = _est_bad_inputs()
    lanes = np.arange(inp["n"], dtype=np.int64)
    whole = _fly_est(inp, lanes, 32)
    rng = np.random.default_rng(11)
    for _ in range(2):  # a shuffled subset, in blocks of 3, over both threads
        sub = rng.permutation(lanes)[:7]
        _same_est(_fly_est(inp, sub, 3, parallel=True), whole, sub)
