"""``sitl run`` on the single-vehicle compiled kernel, with the reference runner's result.

The kernel (sitl.campaign.batch.fly_one) integrates the run and returns the true attitude
and rate (q, Omega) of every plant sample flown, bit for bit those of sitl.runner.run
(tests/unit/test_kernels.py). Everything else of sitl.runner.RunResult is rebuilt from that
history by ``replay``: sitl.loop.simulate's loop once more in CPython, with the plant's RK4
step replaced by the recorded states. At each of the controller side's instants the very
same code runs as in the reference run (sitl.loop.state_lost, the ZOH, the navigation
model's counter-based draws (4.2)-(4.5), the reference, sitl.runner's side: thrust source,
fcu.math.controller tick, mixer, actuator model), so the tick_* histories, the held
commands, the applied rotor forces (clipped commands, or the exact first-order motor lag
of sitl.plant.rk4_step) and the disturbance torques are the reference run's; then
sitl.runner.finish_run makes the summary. Two replays give the same Flight: ``replay`` in
CPython drives whatever side sitl.runner.side_for gives; ``replay_compiled`` runs the
navigation-model side (sitl.runner.InProcessSide on nav none/random/bias) or the estimator's
(sitl.runner.EstimatorSide, nav estimator: its stand, the IMU and the estimator every
period, the law at each Ts on the estimate, the stand and estimator info of the summary) in
compiled loops (sitl.kernels.ticks: the same functions, registered with numba), 20-40x
faster, and is the one ``run_kernel`` takes when it fits. The run's wall time starts after
numba's one-time set-up (sitl.kernels.ticks.ready, like an import).

Routing (``runner_for``): the kernel when every check of sitl.campaign.batch.unsupported
passes (numba installed, a spec in the kernels' scope), else the reference runner; the
summary's ``runner`` says which ("kernel", or "reference: <why>"). A spec that the kernels
accept later (``--nav estimator``, say) follows automatically: the replay drives whatever
side sitl.runner.side_for gives, stand phase included, at that side's own period.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from fcu.math import estimator as fe
from fcu.math.laws import RobustLaw
from fcu.math.mixer import QuadXMixer
from fcu.math.quat import quat_to_mat
from fcu.math.sampling import ZeroOrderHold
from fcu.math.vec import ZERO, inv_sym
from sitl import estimation
from sitl.altitude import HoverThrust
from sitl.loop import (
    TICK_SHAPES,
    Flight,
    Halt,
    add_tick_arrays,
    add_tick_columns,
    end_state_lost,
    plant_side,
    state_lost,
)
from sitl.metrics import Outcome
from sitl.plant import PlantState
from sitl.references import AttitudeHold
from sitl.runner import (
    EstimatorSide,
    InProcessSide,
    RunError,
    RunResult,
    RunSpec,
    build_law,
    estimation_arrays,
    finish_run,
    run,
    side_for,
)

#: ``--runner`` choices.
RUNNERS = ("auto", "kernel", "reference")

Progress = Callable[[int, int], None]


class KernelReplayError(RuntimeError):
    """The replay of a kernel history disagreed with the kernel about where the run
    stopped (a bug: the kernel and the reference loop must agree)."""


def why_not_kernel(spec: RunSpec) -> str | None:
    """Why ``sitl run`` cannot fly spec on the kernel (None: it can). Imports the kernels
    (numba) only for a spec that passes every other check."""
    from sitl.campaign import batch

    return batch.unsupported(spec)


def runner_for(spec: RunSpec, choice: str = "auto") -> str:
    """The runner that flies spec under ``--runner choice``: "kernel" or "reference: <why>".
    RunError for ``kernel`` when the spec is out of the kernels' scope."""
    if choice not in RUNNERS:
        raise RunError(f"--runner {choice!r}: expected one of {', '.join(RUNNERS)}")
    if choice == "reference":
        return "reference: --runner reference"
    why = why_not_kernel(spec)
    if why is None:
        return "kernel"
    if choice == "kernel":
        raise RunError(f"--runner kernel: the compiled kernel does not fly {why} "
                       "(use --runner auto or reference)")
    return f"reference: {why}"


def fly(spec: RunSpec, progress: Progress | None = None, runner: str = "kernel") -> RunResult:
    """Fly spec on ``runner`` (runner_for's answer) and record it in the summary's
    ``runner``."""
    res = run_kernel(spec, progress) if runner == "kernel" else run(spec, progress)
    res.summary["runner"] = runner
    return res


def run_kernel(spec: RunSpec, progress: Progress | None = None) -> RunResult:
    """sitl.runner.run's RunResult, the run flown by the single-vehicle kernel and the rest
    replayed (module docstring). ``progress(done, total)`` at the start and the end."""
    from sitl.campaign import batch

    spec.validate()
    n_steps = spec.duration_us // spec.plant_step_us
    if progress is not None:
        progress(0, n_steps)
    if batch.kernels() is not None:  # numba's set-up, as an import: not the run's wall time
        from sitl.kernels import ticks

        ticks.ready()
    wall0 = time.perf_counter()
    _, hist = batch.fly_one(spec)
    flight = (replay_compiled if compiled_replay_fits(spec) else replay)(spec, hist, wall0)
    if progress is not None:
        progress(n_steps, n_steps)
    return finish_run(spec, *flight)


def _lagged(F: tuple[float, ...], Fc: tuple[float, ...], lag: float, n: int
            ) -> list[tuple[float, ...]]:
    """The applied rotor forces (N) after each of n plant steps from F towards the clipped
    commands Fc under the exact first-order lag (sitl.plant.rk4_step's Fb, its operations)."""
    f0, f1, f2, f3 = Fc
    a0, a1, a2, a3 = F
    out = []
    for _ in range(n):
        a0, a1, a2, a3 = (f0 + (a0 - f0) * lag, f1 + (a1 - f1) * lag, f2 + (a2 - f2) * lag,
                          f3 + (a3 - f3) * lag)
        out.append((a0, a1, a2, a3))
    return out


def replay(spec: RunSpec, hist: np.ndarray, wall0: float | None = None) -> Flight:
    """sitl.loop.simulate's Flight for spec from the kernel's history ``hist`` (samples, 7:
    q w-first, Omega rad/s) of the plant samples flown: the controller side run at its
    instants on the recorded states, the rotor forces and disturbance torques recomputed.
    ``wall0``: perf_counter at the start of the kernel's flight (the Flight's wall_s)."""
    if wall0 is None:
        wall0 = time.perf_counter()
    if not spec.attitude_only:
        raise RunError("the kernel replay needs an attitude-only run (no p, v history)")
    world = plant_side(spec)
    side = side_for(spec)(spec, world)
    plant, cfg = world.plant, world.cfg
    fmax = cfg.fmax
    lag = plant._lag_full if cfg.motor_tau > 0.0 else 0.0
    zoh = ZeroOrderHold(spec.ts_us)
    h = spec.plant_step_us
    n_steps = spec.duration_us // h
    n = len(hist)
    if not 1 <= n <= n_steps + 1:
        raise KernelReplayError(f"a history of {n} samples for {n_steps} plant steps")
    if spec.stand_us or spec.nav == "estimator":  # as simulate: the estimator's stand
        stand = getattr(side, "stand", None)
        if stand is None:
            raise RunError(f"{type(side).__name__} has no stand phase")
        stand(plant.initial_state(spec.R0, ZERO, spec.p0, F=(0.0, 0.0, 0.0, 0.0)),
              spec.stand_us)
    s0 = plant.initial_state(spec.R0, spec.Omega0, spec.p0)
    p0, v0 = s0.p, s0.v
    F_app = np.empty((n, 4))
    F_app[0] = s0.F
    F = s0.F
    period = side.period_us
    spin2 = spec.spin_limit ** 2
    due, measure, ref_at, update = zoh.due, world.nav.measure, spec.reference.at, side.update
    sensed: Any = None
    cmd: Any = None
    stopped: Outcome | None = None
    stop_reason = ""
    k = 0
    try:
        while k < n_steps:
            if k >= n:
                raise KernelReplayError(f"the kernel stopped at sample {n - 1}, before "
                                        f"the controller instant {k}")
            t = k * h
            row = hist[k].tolist()
            q, Om = tuple(row[:4]), tuple(row[4:])
            R = quat_to_mat(q)
            lost = state_lost(R, Om, t, spin2)
            if lost is not None:
                stopped, stop_reason = lost
                break
            fresh = due(t)
            if fresh:
                sensed = measure(R, Om)
                cmd = ref_at(t)
            s = PlantState(q, Om, p0, v0, F)
            F_cmd = update(t, s, R, sensed, cmd, fresh)
            next_t = zoh.next_us if period is None else t + period
            k_next = min(-(-next_t // h), n_steps, n - 1)  # first sample at or after next_t
            if k_next > k:
                Fc = tuple(0.0 if f < 0.0 else (fmax if f > fmax else f) for f in F_cmd)
                if lag:
                    seg = _lagged(F, Fc, lag, k_next - k)
                    F_app[k + 1:k_next + 1] = seg
                    F = seg[-1]
                else:
                    F_app[k + 1:k_next + 1] = Fc
                    F = Fc
            elif k_next == k:  # the history ends here, yet the reference loop flew on
                raise KernelReplayError(f"the kernel stopped at sample {k} where the "
                                        "reference loop goes on")
            k = max(-(-next_t // h), k + 1)
    except Halt as halt:
        stopped, stop_reason = halt.outcome, halt.reason
    n_flown = k + 1 if (stopped is not None or stop_reason) else n_steps + 1
    if n_flown != n:
        raise KernelReplayError(f"the kernel flew {n} samples, the replay {n_flown}")
    if stopped is None and not stop_reason:
        row = hist[-1].tolist()
        last = PlantState(tuple(row[:4]), tuple(row[4:]), p0, v0, F)
        stopped, stop_reason = end_state_lost(last, spin2) or (None, "")
    wall = time.perf_counter() - wall0
    a = _plant_arrays(spec, world, hist, F_app)
    add_tick_arrays(a, side.records, side.imu_records if spec.imu else [])
    extra = getattr(side, "extra_arrays", None)
    if extra is not None:
        a.update(extra())
    info = getattr(side, "info", None)
    return Flight(a, world.bounds, stopped, stop_reason, wall, {} if info is None else info())


def compiled_replay_fits(spec: RunSpec) -> bool:
    """Whether sitl.kernels.ticks replays spec's controller side: the in-process side on
    the navigation model (none/random/bias) or the estimator's side (nav estimator), hover
    thrust, a constant attitude command, attitude only, no faults, no IMU recording. Other
    sides are replayed in CPython (``replay``)."""
    side = side_for(spec)
    return (((side is InProcessSide and spec.nav in ("none", "random", "bias"))
             or (side is EstimatorSide and spec.nav == estimation.ESTIMATOR))
            and isinstance(spec.reference, AttitudeHold) and spec.attitude_only
            and not spec.altitude_hold and spec.faults is None and not spec.imu)


def replay_compiled(spec: RunSpec, hist: np.ndarray, wall0: float | None = None) -> Flight:
    """``replay`` for a spec that ``compiled_replay_fits``, in one compiled loop over the
    updates (sitl.kernels.ticks: ``replay``, or ``stand`` and ``replay_estimator`` for the
    estimator's side): the same Flight, to the bit."""
    from sitl.kernels import ticks

    if wall0 is None:
        wall0 = time.perf_counter()
    if not compiled_replay_fits(spec):
        raise RunError("the compiled replay flies the in-process side on the navigation "
                       "model or the estimator only")
    world = plant_side(spec)
    cfg, plant, nav = world.cfg, world.plant, world.nav
    law, b = build_law(spec)
    robust = isinstance(law, RobustLaw)
    J = tuple(law.J)
    Ji = tuple(law.J_inv) if robust else inv_sym(J)  # type: ignore[attr-defined]
    veh = spec.vehicle
    mixer = QuadXMixer(veh.arm_m, veh.km_m, veh.fmax_n)
    cmd = spec.reference.at(0)  # AttitudeHold: one command for every t
    h = spec.plant_step_us
    n_steps = spec.duration_us // h
    n = len(hist)
    if not 1 <= n <= n_steps + 1:
        raise KernelReplayError(f"a history of {n} samples for {n_steps} plant steps")
    s0 = plant.initial_state(spec.R0, spec.Omega0, spec.p0)
    n_upd = -(-spec.duration_us // spec.ts_us) + 1
    out, F_app = ticks.buffers(n_upd, n)
    thrust = float(HoverThrust(cfg).T)
    ctl = (tuple(cmd.Rd), tuple(cmd.Omega_d), tuple(cmd.dOmega_d), J, tuple(Ji), robust,
           spec.gains.kR, spec.gains.kW, spec.gains.c, b.deltaR, b.deltaE, b.a, thrust,
           mixer.fmax, mixer._k_rp, mixer._k_yaw, cfg.motor_tau > 0.0, plant._lag_full,
           tuple(s0.F), spec.spin_limit ** 2)
    hist = np.ascontiguousarray(hist)
    extra: dict[str, np.ndarray] = {}
    info: dict[str, Any] = {}
    if spec.nav == estimation.ESTIMATOR:
        m, code, k_end, extra, info = _replay_estimator(spec, world, hist, ctl, out, F_app)
    else:
        k0, k1 = nav.key
        m, code, k_end = ticks.replay(hist, n, spec.ts_us, h, n_steps, nav.kind_code, k0, k1,
                                      nav.kappa_max, nav.chi_max, *ctl, out, F_app)
    n_flown = n_steps + 1 if code == ticks.STOP_NONE else k_end + 1
    if code < 0 or n_flown != n:
        raise KernelReplayError(f"the kernel flew {n} samples, the replay {n_flown}")
    stopped: Outcome | None = None
    stop_reason = ""
    row = hist[min(k_end, n - 1)].tolist()
    q, Om = tuple(row[:4]), tuple(row[4:])
    if code in (ticks.STOP_NAN_STATE, ticks.STOP_SPIN):
        lost = state_lost(quat_to_mat(q), Om, k_end * h, spec.spin_limit ** 2)
        if lost is None:
            raise KernelReplayError(f"the compiled replay stopped at sample {k_end} on a "
                                    "state sitl.loop.state_lost accepts")
        stopped, stop_reason = lost
    elif code == ticks.STOP_NAN_CONTROL:  # InProcessSide's Halt
        stopped, stop_reason = Outcome.NAN, f"non-finite control at t = {k_end * h / 1e6:g} s"
    else:
        last = PlantState(q, Om, s0.p, s0.v, s0.F)
        stopped, stop_reason = end_state_lost(last, spec.spin_limit ** 2) or (None, "")
    wall = time.perf_counter() - wall0
    a = _plant_arrays(spec, world, hist, F_app)
    add_tick_columns(a, _tick_columns(out[:m], h, thrust, cmd.Rd))
    a.update(extra)
    return Flight(a, world.bounds, stopped, stop_reason, wall, info)


def _replay_estimator(spec: RunSpec, world: Any, hist: np.ndarray, ctl: tuple, out: np.ndarray,
                      F_app: np.ndarray
                      ) -> tuple[int, int, int, dict[str, np.ndarray], dict[str, Any]]:
    """sitl.kernels.ticks' replay of the estimator's side (sitl.runner.EstimatorSide, its
    stand included) with ``ctl`` the law's, the mixer's and the plant's constants: (updates,
    stop code, sample index of the stop, the est_* arrays, the side's summary keys)."""
    from sitl.kernels import estimator_lane as el
    from sitl.kernels import ticks

    h = spec.plant_step_us
    imu = estimation.make_imu(world.cfg, spec.seed)
    est = estimation.make_estimator(imu.config.field)
    ek = tuple(float(x) for x in est._k)  # one type for numba (sitl.campaign.batch's too)
    imf, per = el.imu_constants(imu)
    k0, k1 = imu.key
    period = EstimatorSide.period_of(imu.gyro.period_us, spec.ts_us, h)
    stand_q = estimation.stand_state(world.plant, spec.R0, spec.p0).q
    wall0 = time.perf_counter()
    ist, st, t0, t_al = ticks.stand(el.imu_state(imu), fe.initial_state(ek[4]), stand_q, k0,
                                    k1, imf, per, ek, est._km, period,
                                    estimation.stand_grid_us(spec.ts_us, period),
                                    spec.stand_us, spec.stand_us + el.STAND_EXTRA_US)
    if t0 < 0:
        raise RunError(f"the estimator did not align on the stand within "
                       f"{(spec.stand_us + el.STAND_EXTRA_US) / 1e6:g} s")
    stand = estimation.stand_info(t0, spec.stand_us, None if t_al < 0 else t_al, st[1],
                                  time.perf_counter() - wall0)
    rows = ticks.estimation_buffer(len(hist))  # at most one gyro sample per plant sample
    m, n_est, code, k_end, st = ticks.replay_estimator(
        hist, len(hist), spec.ts_us, h, spec.duration_us // h, period, t0, ist, st, k0, k1,
        imf, per, ek, est._km, *ctl, out, rows, F_app)
    cols = _columns(rows[:n_est], ticks.EST_COLUMNS)
    extra = estimation_arrays(cols["t_us"][:, 0].astype(np.int64), cols["q_true"],
                              cols["q_est"], cols["w_true"], cols["w_est"])
    health = st[8]
    info = {"stand": stand, "estimator": estimation.estimator_info(
        bool(st[5]), bool(fe.state_degraded(st, est.cfg.frozen_n)), bool(health[6]), st[1],
        dict(zip(fe.COUNTERS, (int(x) for x in health[0]), strict=True)))}
    return m, code, k_end, extra, info


def _columns(out: np.ndarray, layout: tuple[tuple[str, int], ...]
             ) -> dict[str, np.ndarray]:
    """The columns of the compiled replay's rows ``out`` (``layout``: name and width of
    each), each a contiguous (rows, width) array."""
    cols: dict[str, np.ndarray] = {}
    i = 0
    for name, width in layout:
        cols[name] = np.ascontiguousarray(out[:, i:i + width])
        i += width
    return cols


def _tick_columns(out: np.ndarray, h_us: int, thrust: float, Rd: tuple[float, ...]
                  ) -> dict[str, np.ndarray]:
    """sitl.loop.add_tick_columns' columns from the compiled replay's update rows
    (sitl.kernels.ticks.COLUMNS) and the constant thrust (N) and command."""
    from sitl.kernels import ticks

    m = len(out)
    cols = _columns(out, ticks.COLUMNS)
    c: dict[str, np.ndarray] = {}
    for name, shape in TICK_SHAPES.items():
        if name == "thrust":
            c[name] = np.full(m, thrust)
        elif name == "Rd":
            c[name] = np.broadcast_to(np.array(Rd, dtype=float).reshape(3, 3), (m, 3, 3)).copy()
        else:
            c[name] = cols[name].reshape(m, *shape)
    c["saturated"] = cols["saturated"][:, 0] != 0.0
    c["t_us"] = cols["t_us"][:, 0].astype(np.int64)  # whole us, exact in a float
    return c


def _plant_arrays(spec: RunSpec, world: Any, hist: np.ndarray, F_app: np.ndarray
                  ) -> dict[str, np.ndarray]:
    """The plant-grid arrays of sitl.loop.record_arrays (attitude only) from the history,
    the applied forces and the disturbance torques of the steps flown (Disturbance.at at
    every step, in order, as the reference loop calls it)."""
    n = len(hist)
    h = spec.plant_step_us
    a: dict[str, np.ndarray] = {}
    a["t_us"] = np.arange(n, dtype=np.int64) * h
    a["t_s"] = a["t_us"] / 1e6
    a["q"] = np.ascontiguousarray(hist[:, :4])
    a["Omega"] = np.ascontiguousarray(hist[:, 4:])
    a["F_applied"] = F_app
    if spec.disturbance != "none" and n > 1:
        at = world.dist.at
        d = np.array([at(k * h) for k in range(n - 1)], dtype=float)
        a["DeltaM"] = np.vstack([d, d[-1:]])
    return a

