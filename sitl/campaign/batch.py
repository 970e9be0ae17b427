"""The batched runner: many campaign runs in the compiled kernels (sitl.kernels.compiled).

Each run is one lane: the kernels fly sitl.runner.run's loop (the same law, mixer, plant step,
navigation draws: the same Python functions, compiled by numba, see sitl.kernels.compiled),
lanes spread over the cores with ``prange`` (or one after the other, ``threads=1``, in a pool
worker that is itself one of many). Lanes never mix: a case gives the same bits alone, in a
batch of any size, on any backend and worker count; tests/unit/test_kernels.py checks them
against the reference runner's, bit for bit. A lane that produces a NaN or spins past the
limit ends there with its outcome (NAN / DIVERGED); the others go on.

Histories are not kept: the kernels take the statistics of sitl.campaign.stats sample by
sample (sitl.kernels.trace) as they integrate. Reference runs are reduced by the very same
functions (``row_of_result``), so a row is the same whichever runner produced it.

Scope (``unsupported`` says why a spec is not in it): attitude only, hover thrust, a constant
attitude command (sitl.references.AttitudeHold), navigation none/random/bias/estimator,
disturbance none/constant/random, no faults, no IMU recording; and numba installed. The
campaign falls back to the reference runner for anything else (and says so). ``--nav
estimator`` lanes are the reference runner's EstimatorSide (sitl.kernels.estimator_lane: the
stand, sitl.imu's IMU, fcu.math.estimator's update, the law on the estimate); their
estimation-error columns come from the same per-update errors as the reference run's.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from fcu.math.laws import RobustLaw
from fcu.math.mixer import QuadXMixer
from fcu.math.vec import inv_sym
from sitl import estimation
from sitl import imu as si
from sitl.altitude import HoverThrust
from sitl.campaign import stats as campaign_stats
from sitl.campaign.stats import TraceStats
from sitl.disturbance import Disturbance
from sitl.kernels import estimator_lane, streams, trace
from sitl.metrics import Ellipse, Outcome
from sitl.navigation import Navigation
from sitl.plant import Plant, PlantConfig, step_constants
from sitl.references import AttitudeHold
from sitl.runner import EstimatorSide, RunError, RunResult, RunSpec, build_law

#: Kept for callers of the numpy runner's signature (statistics are no longer chunked).
CHUNK = 256
_NAV = {"none": streams.NAV_NONE, "random": streams.NAV_RANDOM, "bias": streams.NAV_BIAS,
        estimation.ESTIMATOR: streams.NAV_NONE}  # estimator lanes: lane_i[:, I_EST]
_KERNEL_DISTURBANCES = ("none", "constant", "random")


@functools.cache
def kernels() -> Any:
    """The sitl.kernels.compiled module, or None when numba is not installed. Imported once,
    the collector paused and what the import made frozen (sitl.kernels.start)."""
    from sitl.kernels import start

    try:
        with start.collector_paused(freeze=True):
            from sitl.kernels import compiled
    except ImportError:
        return None
    return compiled


@functools.cache
def blocks() -> Any:
    """The sitl.kernels.blocks module (needs numba: call after kernels() is not None)."""
    from sitl.kernels import blocks as kb
    return kb


def estimator_blocks() -> Any:
    """The sitl.kernels.estimator_blocks module (needs numba, as ``blocks``)."""
    from sitl.kernels import estimator_blocks as keb
    return keb


def unsupported(spec: RunSpec) -> str | None:
    """Why the kernels cannot run a spec (None: they can)."""
    if not spec.attitude_only or spec.altitude_hold:
        return "6 DOF / altitude hold"
    if spec.imu:
        return "IMU recording"
    if not isinstance(spec.reference, AttitudeHold):
        return "a time-varying reference"
    if spec.nav not in _NAV:
        return f"--nav {spec.nav}"
    if spec.disturbance not in _KERNEL_DISTURBANCES:
        return f"disturbance {spec.disturbance}"
    if spec.faults is not None:
        return "faults"
    if kernels() is None:
        return "numba not installed"
    return None


def batch_key(spec: RunSpec) -> tuple[Any, ...]:
    """Specs with equal keys can share one batch (one plant grid, one vehicle, one law)."""
    return (spec.plant_step_us, spec.duration_us, spec.vehicle, spec.law, spec.spin_limit,
            spec.settle_fraction)


def _plant(spec: RunSpec) -> tuple[PlantConfig, Plant]:
    cfg = PlantConfig.from_vehicle(spec.vehicle, attitude_only=True)
    try:
        cfg.check_can_lift()
    except ValueError as exc:
        raise RunError(str(exc)) from None
    return cfg, Plant(cfg, spec.plant_step_us)


def _inputs(specs: Sequence[RunSpec]) -> dict[str, Any]:
    """The kernels' arguments for specs of one batch_key."""
    K = kernels()
    s0 = specs[0]
    for sp in specs:
        sp.validate()
        why = unsupported(sp)
        if why is not None:
            raise RunError(f"the batched runner does not run {why}")
        if batch_key(sp) != batch_key(s0):
            raise RunError("a batch needs one plant step, duration, vehicle, law and limits")
    cfg, plant = _plant(s0)
    veh = s0.vehicle
    N = len(specs)
    memo: dict[Any, Any] = {}  # per design: the law's bounds (4.22)/(4.27) and the ellipse

    def design_of(sp: RunSpec) -> Any:
        key = (sp.gains, sp.problem, sp.law)
        try:
            hit = memo.get(key)
        except TypeError:  # an unhashable problem: no memo
            return build_law(sp), Ellipse.of(sp.gains, sp.problem)
        if hit is None:
            hit = memo[key] = (build_law(sp), Ellipse.of(sp.gains, sp.problem))
        return hit

    designs = [design_of(sp) for sp in specs]
    built = [d[0] for d in designs]
    law0 = built[0][0]
    J = law0.J
    Ji = law0.J_inv if isinstance(law0, RobustLaw) else inv_sym(J)
    mixer = QuadXMixer(veh.arm_m, veh.km_m, veh.fmax_n)
    h_us = s0.plant_step_us
    n_steps = s0.duration_us // h_us
    period = Disturbance("none", 0.0).period_us
    n_draws = s0.duration_us // period + 2
    lf = np.zeros((N, K.NF))
    li = np.zeros((N, K.NI), dtype=np.int64)
    tabled = [i for i, sp in enumerate(specs) if sp.disturbance == "random"]
    dtab = np.zeros((N, n_draws if tabled else 1, 3))
    ellipses = []
    for i, (sp, (_, b)) in enumerate(zip(specs, built, strict=True)):
        s = plant.initial_state(sp.R0, sp.Omega0, sp.p0)
        cmd = sp.reference.at(0)  # AttitudeHold: one command for every t
        lf[i, K.F_Q:K.F_Q + 4] = s.q
        lf[i, K.F_W:K.F_W + 3] = s.Omega
        lf[i, K.F_RD:K.F_RD + 9] = cmd.Rd
        lf[i, K.F_WD:K.F_WD + 3] = cmd.Omega_d
        lf[i, K.F_DWD:K.F_DWD + 3] = cmd.dOmega_d
        lf[i, K.F_KR], lf[i, K.F_KW], lf[i, K.F_C] = sp.gains.kR, sp.gains.kW, sp.gains.c
        lf[i, K.F_DR], lf[i, K.F_DE], lf[i, K.F_A] = b.deltaR, b.deltaE, b.a
        nav = Navigation(sp.nav, sp.problem.kappa_max, sp.problem.chi_max, sp.seed)
        lf[i, K.F_KAPPA], lf[i, K.F_CHI] = nav.kappa_max, nav.chi_max
        li[i, K.I_DIST] = K.DIST_HELD
        if sp.disturbance == "random":  # the draws Disturbance.at makes, in its order
            dist = Disturbance(sp.disturbance, b.deltaR, sp.seed)
            for j in range(n_draws):
                dtab[i, j] = dist.at(j * period)
            li[i, K.I_DIST] = K.DIST_TABLE
        elif sp.disturbance != "none":  # "none": zero (lf's zeros), no generator to seed
            lf[i, K.F_DM:K.F_DM + 3] = Disturbance(sp.disturbance, b.deltaR, sp.seed).at(0)
        ell = designs[i][1]
        ellipses.append(ell)
        lf[i, K.F_W11], lf[i, K.F_W12], lf[i, K.F_W22] = ell.W11, ell.W12, ell.W22
        lf[i, K.F_R], lf[i, K.F_EXISTS] = ell.r, 1.0 if ell.exists else 0.0
        li[i, K.I_TS] = sp.ts_us
        li[i, K.I_NAV] = _NAV[sp.nav]
        li[i, K.I_K0], li[i, K.I_K1] = nav.key
    est = [i for i, sp in enumerate(specs) if estimation.uses_estimator(sp.nav)]
    if est:
        _estimator_lanes(lf, li, np.array(est), [specs[i] for i in est], cfg)
    stats = TraceStats(ellipses, h_us, n_steps + 1, s0.settle_fraction)
    P = step_constants(cfg, plant.h, plant.rotor_torque, plant.J_inv, plant._lag_half,
                       plant._lag_full)
    hf = min(cfg.hover_force, cfg.fmax)
    args = (lf, li, dtab, P, tuple(J), tuple(Ji), s0.law == "robust", float(HoverThrust(cfg).T),
            mixer.fmax, mixer._k_rp, mixer._k_yaw, hf, s0.spin_limit ** 2, h_us, n_steps,
            period, stats.w0, *_estimator_constants(cfg))
    return {"args": args, "stats": stats, "n": N, "n_steps": n_steps}


def est_rows(inp: dict[str, Any]) -> np.ndarray:
    """The lane loop's (compiled.fly_serial's) estimation-error rows for ``_inputs``' lanes:
    (lanes, 2, rows), every estimator update after the release (at most one per plant step;
    one row when no lane flies the estimator)."""
    K = kernels()
    li = inp["args"][1]
    return np.zeros((inp["n"], 2, inp["n_steps"] + 1 if li[:, K.I_EST].any() else 1))


def _estimator_lanes(lf: np.ndarray, li: np.ndarray, idx: np.ndarray, specs: list[RunSpec],
                     cfg: PlantConfig) -> None:
    """Lanes idx fly specs on the estimator (sitl.runner.EstimatorSide): each one's IMU's
    power-up state (M and b_0 of each triad, the rotor phases: what the Imu the reference
    runner builds, sitl.estimation.make_imu, draws at construction), IMU period, stand and
    stream key. The power-up draws of every lane at once: sitl.imu.power_up and
    rotor_phases on numpy arrays of the lanes' base words (the same integers, and doubles
    element by element; tests/unit/test_kernels_estimator.py), the batch's one IMU
    configuration from one Imu."""
    K = kernels()
    imu = estimation.make_imu(cfg, specs[0].seed)
    keys = np.array([si.imu_key(sp.seed) for sp in specs], dtype=np.uint64).reshape(-1, 2)
    base = streams.base_word(keys[:, 0], keys[:, 1] ^ np.uint64(si.SALTS[si.S_POWER]),
                             np.zeros(len(specs), dtype=np.uint64))
    cols: list[Any] = []
    for tr in (imu.gyro, imu.accel, imu.mag):
        m = tr.model
        M, b0 = si.power_up(base, si.J_POWER[tr.sid], m.scale_error, m.cross_axis,
                            m.bias_turn_on)
        cols.extend((*M, *b0))
    cols.extend(si.rotor_phases(base))
    lf[idx, K.F_IMU:K.F_IMU + len(cols)] = np.column_stack(cols)
    li[idx, K.I_EST] = 1
    li[idx, K.I_EPER] = [EstimatorSide.period_of(imu.gyro.period_us, sp.ts_us,
                                                 sp.plant_step_us) for sp in specs]
    li[idx, K.I_STAND] = [sp.stand_us for sp in specs]
    li[idx, K.I_IK0], li[idx, K.I_IK1] = keys[:, 0].astype(np.int64), keys[:, 1].astype(np.int64)


def _estimator_constants(cfg: PlantConfig) -> tuple[Any, ...]:
    """The estimator lanes' batch-wide constants: the estimator's (AttitudeEstimator's
    ``_k`` as floats and ``_km``) and the IMU's (estimator_lane.imu_constants)."""
    est = estimation.make_estimator()
    imf, per = estimator_lane.imu_constants(estimation.make_imu(cfg, 0))
    return (tuple(float(x) for x in est._k), est._km, imf, per)


def _rows(stats: TraceStats, out_f: np.ndarray, out_i: np.ndarray,
          est_stats: np.ndarray | None = None, est_lanes: np.ndarray | None = None
          ) -> list[dict[str, Any]]:
    """TraceStats rows from the kernels' accumulators (sitl.kernels.trace.START's order);
    for the est_lanes (bool per lane) the estimation-error columns of their est_stats rows
    (sitl.kernels.compiled.NEST columns)."""
    stats.first_eR, stats.last_eR, stats.last_eW = out_f[:, 0], out_f[:, 1], out_f[:, 2]
    stats.max_eR, stats.max_eW = out_f[:, 3], out_f[:, 4]
    stats.inside = out_f[:, 5].astype(np.int64)
    stats.last_out = out_f[:, 6].astype(np.int64)
    stats.win_all_in = out_f[:, 7] != 0.0
    stats.win_max_eR, stats.win_max_eW, stats.win_max_q = out_f[:, 8], out_f[:, 9], out_f[:, 10]
    code = {1: Outcome.NAN, 2: Outcome.DIVERGED}
    stopped = [code.get(int(c)) for c in out_i[:, 1]]
    # The estimation-error columns (sitl.campaign.stats, nav 'estimator' runs only).
    none = dict.fromkeys(campaign_stats.ESTIMATION_COLUMNS)
    rows = stats.rows(out_i[:, 0].copy(), stopped)
    est: dict[int, dict[str, Any]] = {}
    if est_lanes is not None and est_stats is not None:
        est = _estimation_columns(est_stats, out_i[:, 2], np.flatnonzero(est_lanes))
    for i, row in enumerate(rows):
        row.update(est.get(i, none))
    return rows


def _estimation_columns(est_stats: np.ndarray, n_est: np.ndarray, lanes: np.ndarray
                        ) -> dict[int, dict[str, Any]]:
    """sitl.campaign.stats.estimation_columns of each lane from the kernels' statistics of
    its n_est estimation errors (est_stats: stats.EST_STATS of the attitude error, deg, then
    of the rate error, deg/s; numpy.percentile's doubles, sitl.kernels.quantiles)."""
    m = len(campaign_stats.EST_STATS)
    S = est_stats[lanes].tolist()
    return {i: campaign_stats.estimation_columns_of(dict(zip(campaign_stats.EST_STATS, r[:m],
                                                             strict=True)),
                                                    dict(zip(campaign_stats.EST_STATS, r[m:],
                                                             strict=True)), n)
            for i, r, n in zip(lanes.tolist(), S, n_est[lanes].tolist(), strict=True)}


def _check_stands(specs: Sequence[RunSpec], out_i: np.ndarray) -> None:
    """RunError, as the reference runner raises it, for a lane whose stand never aligned."""
    for sp, code in zip(specs, out_i[:, 1], strict=True):
        if code == estimator_lane.STAND_FAILED:
            limit = sp.stand_us / 1e6 + estimation.STAND_EXTRA_MAX_S
            raise RunError(f"the estimator did not align on the stand within {limit:g} s")


def run_batch(specs: Sequence[RunSpec], chunk: int = CHUNK, threads: int = 0
              ) -> list[dict[str, Any]]:
    """Run specs that share ``batch_key`` and that ``unsupported`` accepts; return the
    result columns of each (sitl.campaign.stats), in order. ``threads``: 0 spreads the lanes
    over every core numba may use, 1 runs them on this thread (pool workers), n on n."""
    del chunk  # the kernels keep no history: nothing to chunk
    if not specs:
        return []
    kc = kernels()
    if kc is None:
        raise RunError("the batched runner needs numba (pip install numba)")
    inp = _inputs(specs)
    N = inp["n"]
    out_f = np.zeros((N, kc.NO))
    out_i = np.zeros((N, 3), dtype=np.int64)
    est_stats = np.full((N, kc.NEST), np.nan)
    args = inp["args"]
    est = args[1][:, kc.I_EST] != 0
    nav_lanes, est_lanes = np.flatnonzero(~est), np.flatnonzero(est)
    serial = threads == 1 or N == 1
    if not serial and threads > 1:
        kc.set_threads(threads)
    if len(nav_lanes):  # sitl.kernels.blocks: vectorised across lanes
        kb = blocks()
        block = kb.block_size(len(nav_lanes), 1 if serial else kc.threads())
        fly = kb.fly_blocks_serial if serial else kb.fly_blocks
        fly(nav_lanes, block, args[:kb.N_ARGS], out_f, out_i)
    if len(est_lanes):  # sitl.kernels.estimator_blocks: the IMU vectorised across lanes
        keb = estimator_blocks()
        block = keb.block_size(len(est_lanes), 1 if serial else kc.threads())
        fly = keb.fly_est_blocks_serial if serial else keb.fly_est_blocks
        fly(est_lanes, block, args, out_f, out_i, est_stats)
    _check_stands(specs, out_i)
    return _rows(inp["stats"], out_f, out_i, est_stats, args[1][:, kc.I_EST])


def fly_one(spec: RunSpec) -> tuple[dict[str, Any], np.ndarray]:
    """One run in the single-vehicle kernel: its result columns and its history, an array
    (samples, 7) of q (w, x, y, z) and Omega (rad/s) at every plant sample flown."""
    kc = kernels()
    if kc is None:
        raise RunError("the single-vehicle kernel needs numba (pip install numba)")
    inp = _inputs([spec])
    out_f = np.zeros((1, kc.NO))
    out_i = np.zeros((1, 3), dtype=np.int64)
    hist = np.zeros((inp["n_steps"] + 1, 7))
    est_out = est_rows(inp)
    kc.fly_serial(np.zeros(1, dtype=np.int64), *inp["args"], out_f, out_i, hist, True, est_out)
    _check_stands([spec], out_i)
    est_stats = np.full((1, kc.NEST), np.nan)
    kc.est_stats_of(est_out, out_i[:, 2].copy(), est_stats)
    row = _rows(inp["stats"], out_f, out_i, est_stats, inp["args"][1][:, kc.I_EST])[0]
    return row, hist[:int(out_i[0, 0])]


def row_of_result(res: RunResult) -> dict[str, Any]:
    """The result columns of a reference run (sitl.runner.run) from its q and Omega
    histories, by the kernels' own statistics (sitl.kernels.trace): the row the kernels give
    for the same case, to the bit."""
    a = res.arrays
    spec = res.spec
    n = len(a["t_us"])
    ell = res.ellipse
    n_full = spec.duration_us // spec.plant_step_us + 1
    st = TraceStats([ell], spec.plant_step_us, n_full, spec.settle_fraction)
    Rd_h, Wd_h, _ = spec.reference.batch(a["t_s"])
    Rd_h = np.ascontiguousarray(np.asarray(Rd_h, dtype=float).reshape(n, 9))
    Wd_h = np.ascontiguousarray(np.asarray(Wd_h, dtype=float).reshape(n, 3))
    q = np.ascontiguousarray(a["q"], dtype=float)
    w = np.ascontiguousarray(a["Omega"], dtype=float)
    kc = kernels()
    if kc is not None:
        acc = kc.history_trace(q, w, n, Rd_h, Wd_h, ell.W11, ell.W12, ell.W22, ell.r,
                               ell.exists, st.w0, spec.plant_step_us)
    else:  # the same functions in CPython
        acc = trace.START
        k_win = trace.window_start(st.w0, spec.plant_step_us, n - 1)
        for k, (qk, wk, Rk, Wk) in enumerate(zip(q.tolist(), w.tolist(), Rd_h.tolist(),
                                                  Wd_h.tolist(), strict=True)):
            R, Rd, Wd = trace.quat_to_mat(qk), tuple(Rk), tuple(Wk)
            y, x, nW = trace.sample_errors(R, tuple(wk), Rd, Wd, trace.is_hold(Rd, Wd))
            acc = trace.update(acc, k, y, x, nW, ell.W11, ell.W12, ell.W22, ell.r, ell.exists,
                               k >= k_win)
        acc = trace.finish(acc)
    out_f = np.array([acc], dtype=float)
    stopped = res.outcome if res.summary.get("stop_reason") else None
    code = {Outcome.NAN: 1, Outcome.DIVERGED: 2}.get(stopped, 0) if stopped else 0
    out_i = np.array([[n, code]], dtype=np.int64)
    row = _rows(st, out_f, out_i)[0]
    if stopped is not None and stopped not in (Outcome.NAN, Outcome.DIVERGED):
        row["outcome"] = stopped.value
        row["converged"] = stopped is Outcome.CONVERGED
    est = getattr(campaign_stats, "estimation_columns", None)
    return row if est is None else row | est(res)
