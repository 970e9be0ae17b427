"""Estimator lanes of the kernels are the reference runner's ``--nav estimator``
(sitl.runner.EstimatorSide, sitl.kernels.estimator_lane): sitl.imu's and fcu.math.estimator's
plain functions compiled equal themselves interpreted, bit for bit; whole runs in the kernels
equal the reference runner's, state for state, with the same result and estimation-error
columns; lanes stay independent (alone, mixed with other navigation kinds, any thread count);
the campaign runs estimator cases on the kernels and gets the reference runner's table."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from fcu.math import estimator as fe
from fcu.vehicle import thesis_vehicle
from sitl import estimation
from sitl import imu as si
from sitl.campaign import cases as cc
from sitl.campaign.schema import DesignChoice
from sitl.kernels import estimator_lane as el
from sitl.kernels import streams
from sitl.plant import PlantConfig
from sitl.runner import run

numba = pytest.importorskip("numba")
from sitl.campaign import batch as cb  # noqa: E402
from sitl.campaign import execute as cx  # noqa: E402
from tests.unit.kernel_helpers import jitted  # noqa: E402

kc = cb.kernels()  # registers the functions with numba

VEH = thesis_vehicle()
VID = cc.vehicle_id(VEH)
INFO = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371, "t"),
                        VEH)
CFG = PlantConfig.from_vehicle(VEH, attitude_only=True)




def _case(j: int, nav: str = "estimator", ts_us: int = 4000, dur: int = 1_000_000,
          h_us: int = 1000, stand_us: int = 0, dist: str = "none", law: str = "robust",
          att: float = 60.0, rate: float = 60.0) -> cc.Case:
    rng = random.Random(f"est-lanes:{j}")
    rv, om = cc._axes_ic(rng.uniform(0.0, att), rng.uniform(0.0, rate), rng)
    return cc.Case(INFO, ts_us, "random-axes", rv, om, nav, j, dist, law, dur, h_us, 0.2, VID,
                   stand_us=stand_us)


def _unit_q(rng: random.Random) -> tuple[float, float, float, float]:
    v = [rng.gauss(0.0, 1.0) for _ in range(4)]
    s = math.sqrt(sum(x * x for x in v))
    return tuple(x / s for x in v)  # type: ignore[return-value]


def test_imu_functions_compiled_equal_interpreted() -> None:
    rng = random.Random("imu-fns")
    rn, pu, tr, vib, due = (jitted(si.read_normals), jitted(si.power_up), jitted(si.triad_read),
                            jitted(si.vibration), jitted(si.due))
    k0, k1 = si.imu_key(7)
    spin = (1.0, -1.0, 1.0, -1.0)
    for n in range(2000):
        base = streams.base_word(k0, k1, n)
        walk = n % 3 != 0
        z = si.read_normals(base, walk)
        assert rn(base, walk) == z
        assert pu(base, 16, 0.005, 0.01, 0.2) == si.power_up(base, 16, 0.005, 0.01, 0.2)
        M, b = si.power_up(base, 0, 0.005, 0.0125, 0.01)
        x = tuple(rng.gauss(0.0, 20.0 if n % 5 == 0 else 1.0) for _ in range(3))
        a = (M, b, *x, 0.1, -0.2, 0.0, 0.003, 1e-5 if walk else 0.0, -30.0, 30.0,
             0.0 if n % 7 == 0 else 1e-3, z)
        assert tr(*a) == si.triad_read(*a)
        F = tuple(rng.uniform(-0.5, 6.0) for _ in range(4))
        ph = tuple(rng.uniform(0.0, 7.0) for _ in range(4))
        v = (F, ph, spin, rng.uniform(0.0, 0.01), 2.5, 750.0, 1.5, 0.5, 0.02)
        assert vib(*v) == si.vibration(*v)
        t, nxt = rng.randrange(10**7), rng.randrange(10**7)
        assert due(t, nxt, 1000) == si.due(t, nxt, 1000)


def test_estimator_functions_compiled_equal_interpreted() -> None:
    est = estimation.make_estimator()
    K, KM = tuple(float(x) for x in est._k), est._km
    corr, integ, adv, mag, upd = (jitted(fe.correction), jitted(fe.integrate), jitted(fe.advance),
                                  jitted(fe.mag_term), jitted(fe.update_state))
    rng = random.Random("est-fns")
    st = fe.initial_state(K[4])
    for n in range(3000):
        q = _unit_q(rng)
        b = tuple(rng.uniform(-0.05, 0.05) for _ in range(3))
        g = tuple(rng.gauss(0.0, 0.5 if n % 2 else 0.05) for _ in range(3))
        acc = tuple(rng.gauss(0.0, 6.0) for _ in range(3))
        m = tuple(rng.gauss(0.0, 0.2) for _ in range(3))
        args = (q, b, rng.uniform(9.0, 10.6), 1e-3, *g, n % 7 != 0, acc, K)
        c = fe.correction(*args)
        assert corr(*args) == c
        a2 = (q, b, c[0], c[1], c[2], c[3], c[7], c[8], c[9], 1e-3, K)
        assert integ(*a2) == fe.integrate(*a2)
        a3 = (q, b, 9.8, 1e-3, *g, True, acc, n % 3 == 0, m, K, KM)
        assert adv(*a3) == fe.advance(*a3)
        a4 = (*q, c[4], c[5], c[6], *m, c[7], c[8], c[9], KM)
        assert mag(*a4) == fe.mag_term(*a4)
        # a rest period at a tilt, then motion: alignment and updates
        tilt = (0.0, 0.0, -9.80665) if n < 800 else acc
        a5 = (st, n * 1000, *(x * (0.01 if n < 800 else 1.0) for x in g), True, *tilt,
              n % 10 == 0, *m, K, KM)
        out = fe.update_state(*a5)
        assert upd(*a5) == out
        st = out[0]
    assert st[5]  # aligned on the way


def test_estimation_errors_are_the_records_bits() -> None:
    """estimator_lane.errors equals the errors EstimatorSide records (numpy's arithmetic,
    sitl.kernels.elementary's arctangent) to the bit, and numpy's own arctan2 within ten
    ulps (elementary's 4 of libm's and numpy's 1, doubled)."""
    rng = random.Random("est-err")
    rec = estimation.EstimationRecord()
    rows = []
    jit = jitted(el.errors)
    for n in range(5000):
        qt = _unit_q(rng)
        d = tuple(rng.gauss(0.0, 10.0 ** rng.uniform(-6, -1)) for _ in range(4))
        qe = qt if n % 50 == 0 else tuple(a + e for a, e in zip(qt, d, strict=True))
        s = math.sqrt(sum(x * x for x in qe))
        qe = tuple(x / s for x in qe)
        wt = tuple(rng.gauss(0.0, 1.0) for _ in range(3))
        we = tuple(x + rng.gauss(0.0, 0.01) for x in wt)
        rec.add(n, qt, qe, wt, we)
        rows.append(el.errors(qt, qe, wt, we))
        assert jit(qt, qe, wt, we) == rows[-1]
    a = rec.arrays()
    qt = np.array(rec.q_true)
    att = el.attitude_errors_deg(qt, a["est_q"])
    assert np.array_equal(np.array(rows)[:, 0], att)
    assert np.array_equal(np.array(rows)[:, 1], a["est_rate_err_dps"])
    # numpy's arctan2 (sitl.estimation.quat_angle_deg) against elementary's: the two
    # arctangents' bounds against libm (4 ulp and 1), doubled
    ref = a["est_att_err_deg"]
    assert np.all(np.abs(att - ref) <= 10.0 * np.spacing(np.maximum(att, ref)))


def _assert_same_run(spec) -> dict:
    ref = run(spec)
    row_ref = cb.row_of_result(ref)
    row, hist = cb.fly_one(spec)
    assert row == row_ref
    assert np.array_equal(hist[:, :4], ref.arrays["q"])
    assert np.array_equal(hist[:, 4:], ref.arrays["Omega"])
    return row


@pytest.mark.parametrize(("ts_us", "h_us", "stand_us", "dist", "law"), [
    (4000, 1000, 2_000_000, "none", "robust"),  # sitl run stabilize --nav estimator
    (2500, 500, 0, "random", "robust"),  # IMU period 500 us: the gyro due every other call
    (10_000, 1000, 300_000, "constant", "geometric"),
])
def test_an_estimator_run_in_the_kernel_is_the_reference_run(ts_us, h_us, stand_us, dist,
                                                             law) -> None:
    spec = _case(3, ts_us=ts_us, h_us=h_us, stand_us=stand_us, dist=dist, law=law).spec(VEH)
    assert cb.unsupported(spec) is None
    row = _assert_same_run(spec)
    assert row["est_samples"] == 1000  # every gyro sample (1 kHz) after the release, 1 s
    assert 0.0 < row["est_att_p50_deg"] <= row["est_att_max_deg"] < 10.0


def test_a_diverging_estimator_run_stops_where_the_reference_stops() -> None:
    """A 170 deg recovery spins the vehicle past a 60 deg/s spin limit mid-run."""
    spec = replace(_case(5, att=170.0, rate=0.0, dur=3_000_000).spec(VEH),
                   spin_limit=math.radians(60.0))
    row = _assert_same_run(spec)
    assert row["outcome"] == "DIVERGED" and 0.1 < row["sim_s"] < 3.0
    assert row["est_samples"] == round(row["sim_s"] * 1000)


def test_estimator_lanes_are_independent_and_mix_with_other_kinds() -> None:
    specs = [_case(j, nav=("estimator", "random", "estimator", "none")[j % 4]).spec(VEH)
             for j in range(8)]
    rows = cb.run_batch(specs)
    assert cb.run_batch(specs, threads=1) == rows
    assert cb.run_batch(specs[2:5], threads=1) == rows[2:5]
    for sp, r in zip(specs, rows, strict=True):
        assert r == cb.fly_one(sp)[0]
        assert (r["est_samples"] is None) == (sp.nav != "estimator")
    assert rows[0] == cb.row_of_result(run(specs[0]))


def test_the_campaign_runs_estimator_cases_on_the_kernels_with_the_same_table() -> None:
    cases = [_case(j, stand_us=500_000, dur=500_000) for j in range(4)]
    ref = cx.run_chunk(VEH, cases, "reference")
    assert cx.run_chunk(VEH, cases, "batched") == ref
    assert all(r["est_samples"] == 500 for _, r in ref)


def test_a_stand_that_never_aligns_is_refused() -> None:
    """The alignment needs align_s (0.5 s) at rest: with a 0.2 s limit the stand gives up,
    as EstimatorSide.stand raises RunError past its limit."""
    imu = estimation.make_imu(CFG, 1)
    est = estimation.make_estimator()
    imf, per = el.imu_constants(imu)
    q = (1.0, 0.0, 0.0, 0.0)
    args = (el.imu_state(imu), fe.initial_state(est._k[4]), q, *imu.key, imf, per,
            tuple(float(x) for x in est._k), est._km, 1000, 4000, 0)
    assert el.stand(*args, 200_000)[2] == -1
    assert el.stand(*args, 10**7)[2] == 504_000  # aligned at 0.5 s, then the 4 ms grid
    with pytest.raises(cb.RunError, match="did not align"):
        cb._check_stands([replace(_case(1).spec(VEH))],
                         np.array([[0, el.STAND_FAILED, 0]], dtype=np.int64))


def test_a_batch_draws_each_lane_s_imu_power_up_as_its_imu_does() -> None:
    """The batch set-up draws every estimator lane's power-up state at once, in numpy
    (batch._estimator_lanes): each lane's row is its own Imu's (sitl.estimation.make_imu, the
    reference runner's), to the bit, and its stream key and stand are the spec's."""
    from sitl import estimation

    specs = [_case(j, stand_us=100_000 * (j % 3)).spec(VEH) for j in range(7)]
    inp = cb._inputs(specs)
    lf, li = inp["args"][0], inp["args"][1]
    for i, sp in enumerate(specs):
        imu = estimation.make_imu(CFG, sp.seed)
        st = el.imu_state(imu)
        flat = [*st[0], *st[1], *st[2], *st[3], *st[4], *st[5], *st[6]]
        assert lf[i, kc.F_IMU:kc.F_IMU + len(flat)].tolist() == flat
        assert (li[i, kc.I_IK0], li[i, kc.I_IK1]) == imu.key
        assert li[i, kc.I_STAND] == sp.stand_us and li[i, kc.I_EST] == 1
