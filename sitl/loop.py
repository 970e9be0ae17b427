"""The one simulation loop of the SITL, and what both of its controller sides record.

The model is rotorpy's ``simulate()``: one loop over components with one-method contracts.
In whole microseconds, at every plant step t = k h:

1. when t reaches the controller side's next sample time, the state is checked
   (``state_lost``); if the controller's zero-order hold is due (fcu.math.sampling, the rule
   the fcu samples with) the navigation draws a new measurement (R_bar, Omega_bar) of the true
   state and the reference gives the command at t; both are held in between. The controller
   side then turns (t, the plant state, the measurement, the command) into the rotor forces
   held until its next sample (``ControllerSide.update``);
2. the disturbance torque at t is held over the step and the plant takes one RK4 step
   (state, forces, h).

Two controller sides fly this loop: ``sitl.runner.InProcessSide`` (the very
``fcu.math.controller.AttitudeController.tick`` the fcu runs; it samples at the ZOH's
updates) and ``sitl.bridge.LinkSide`` (an fcu process over MAVLink in lockstep; it samples
every sensor period). Both draw the same navigation samples at the same times, which is why
a run over the link reproduces the in-process run of the same seed.

What the loop is given, ``RunSpec`` (everything one run needs; ``sitl.runner`` re-exports
it with ``RunError``), and what it records live here: the plant state after every step, the
disturbance torque of every step and, at every controller update, an ``UpdateRecord`` (and an
IMU sample with ``RunSpec.imu``). ``record_arrays`` turns them into the numpy histories
``sitl.runner.finish_run`` reads.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import chain
from operator import attrgetter, itemgetter
from typing import Any, NamedTuple, Protocol

import numpy as np

from fcu.design import bounds as design
from fcu.math.laws import Command, Gains, RobustBounds
from fcu.math.quat import quat_to_mat
from fcu.math.sampling import ZeroOrderHold
from fcu.math.vec import EYE, ZERO, Mat3, Vec3
from fcu.vehicle import Vehicle
from sitl.disturbance import Disturbance
from sitl.metrics import Outcome
from sitl.navigation import KINDS as NAV_KINDS
from sitl.navigation import ImuSample, Measurement, Navigation
from sitl.plant import Forces, Plant, PlantConfig, PlantState
from sitl.references import AttitudeHold, Reference


class RunError(ValueError):
    """A run that cannot be set up; the message is one line."""


#: Default spin limit, rad/s: well above every flight mode's Omega_max (750 deg/s).
SPIN_LIMIT = math.radians(2000.0)
#: Faults (sitl.faults) that act on the navigation model's output, not on the plant.
NAV_FAULTS = frozenset({"dropout", "gyro-stuck", "gyro-bias", "nav-error"})
#: Largest run the runner accepts, in plant steps (bounded loops; 2 h at 0.5 ms).
MAX_STEPS = 14_400_000


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs. Times in whole microseconds, angles in rad, SI units.

    ``problem`` is the design problem of the flight mode (its bounds feed the robust term:
    deltaE (4.22), deltaR, a (4.27); and the design ellipse the run is judged against).
    """

    scenario: str
    vehicle: Vehicle
    gains: Gains
    problem: design.DesignProblem
    ts_us: int
    duration_us: int
    plant_step_us: int = 500
    reference: Reference = field(default_factory=AttitudeHold)
    R0: Mat3 = EYE
    Omega0: Vec3 = ZERO
    p0: Vec3 = (0.0, 0.0, -10.0)
    law: str = "robust"  # "robust" (4.13) or "geometric" (3.21)
    nav: str = "random"  # sitl.navigation kinds
    seed: int = 0
    disturbance: str = "none"  # sitl.disturbance kinds
    attitude_only: bool = True
    altitude_hold: bool = False
    spin_limit: float = SPIN_LIMIT
    imu: bool = False
    settle_fraction: float = 0.2
    gains_source: str = "given"
    notes: tuple[str, ...] = ()
    faults: Any = None  # sitl.faults.Faults injected into the run, or None
    stand_us: int = 0  # nav "estimator": the stand phase before the release, us

    def validate(self) -> None:
        """Raise RunError (one line) for a spec that cannot run."""
        h, ts, d = self.plant_step_us, self.ts_us, self.duration_us
        for name, v in (("plant step", h), ("Ts", ts), ("duration", d)):
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise RunError(f"{name} = {v!r} us: expected a positive whole number of us")
        if ts < h:
            raise RunError(f"Ts = {ts / 1e3:g} ms is smaller than the plant step "
                           f"{h / 1e3:g} ms; expected Ts >= plant step")
        if d < h:
            raise RunError(f"duration {d / 1e6:g} s is shorter than one plant step")
        if d // h > MAX_STEPS:
            raise RunError(f"duration {d / 1e6:g} s at a {h / 1e3:g} ms step is more than "
                           f"{MAX_STEPS} plant steps")
        if self.law not in ("robust", "geometric"):
            raise RunError(f"law {self.law!r}: expected 'robust' or 'geometric'")
        if self.altitude_hold and self.attitude_only:
            raise RunError("the altitude-hold PID needs position integration "
                           "(attitude_only off)")
        if self.nav not in NAV_KINDS:
            raise RunError(f"nav {self.nav!r}: expected one of {', '.join(NAV_KINDS)}")
        st = self.stand_us
        if isinstance(st, bool) or not isinstance(st, int) or st < 0:
            raise RunError(f"stand = {st!r} us: expected a whole number of us >= 0")
        if st and self.nav != "estimator":
            raise RunError("a stand phase is for --nav estimator only (the estimator aligns "
                           "on it)")
        if self.nav == "estimator" and self.faults is not None:
            nav_faults = sorted({f.kind for f in self.faults.faults} & NAV_FAULTS)
            if nav_faults:
                raise RunError(f"fault {nav_faults[0]!r} acts on the navigation model; with "
                               "--nav estimator the controller flies on the IMU instead")
        if not 0.0 < self.settle_fraction <= 1.0:
            raise RunError("settle_fraction must be in (0, 1]")
        try:
            self.gains.check(self.problem.lambda_min, self.problem.lambda_max)
        except ValueError as exc:
            raise RunError(str(exc)) from None


class Halt(Exception):  # noqa: N818 - a request to end the run, not an error
    """Raised by a controller side to end a run early and keep what was flown.

    ``outcome``: the run's outcome (None: classify the flown part as usual); ``reason``: one
    line for the summary's stop_reason."""

    def __init__(self, outcome: Outcome | None, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


class UpdateRecord(NamedTuple):
    """One controller update, as the controller side saw and answered it. SI units:

    - ``t_us``: run time of the update, us (from 0 at the start of the run);
    - ``R``, ``Omega``: the true attitude (body->NED, row-major 3x3) and body rate, rad/s;
    - ``sensed``: the navigation output it was given (R_bar, Omega_bar rad/s, and the errors
      applied, phi rad, chi rad/s; (4.2)-(4.5));
    - ``eR_bar`` (dimensionless, |eR| = sin(theta)), ``eW_bar`` (rad/s), ``Psi_bar``
      (dimensionless, 1 - cos(theta)): the attitude, rate and configuration errors of the
      measurement (3.8), (3.12), (3.6);
    - ``torque``: the control moment M, N m, body: the law's (4.13)/(3.21) in-process, the
      one the answered rotor forces produce over the link;
    - ``F_mix``: the mixer's rotor forces, N (over the link: those of the answered controls);
    - ``controls``: the actuator commands u in [0, 1] (F = Fmax u^2);
    - ``thrust``: the collective thrust, N, along -z body;
    - ``Rd``: the commanded attitude (row-major 3x3);
    - ``saturated``: the mixer clipped a rotor (over the link: a control at 0 or 1);
    - ``F_cmd``: the rotor force commands held until the next update, N.
    """

    t_us: int
    R: Mat3
    Omega: Vec3
    sensed: Measurement
    eR_bar: Vec3
    eW_bar: Vec3
    Psi_bar: float
    torque: Vec3
    F_mix: Forces
    controls: tuple[float, ...]
    thrust: float
    Rd: Mat3
    saturated: bool
    F_cmd: Forces


#: ``new_record(UpdateRecord, (fields...))`` builds the record as its ``_make`` does, without
#: the argument handling of its ``__new__`` (a third of a microsecond per update).
new_record = tuple.__new__


class PlantSide(NamedTuple):
    """The simulated world of a run: plant, navigation and disturbance, faults installed."""

    cfg: PlantConfig
    plant: Plant
    bounds: RobustBounds
    nav: Navigation
    dist: Disturbance


def plant_side(spec: RunSpec) -> PlantSide:
    """Build a run's plant, navigation model and disturbance (seeded) with its faults
    installed; the same for both controller sides."""
    cfg = PlantConfig.from_vehicle(spec.vehicle, attitude_only=spec.attitude_only)
    try:
        cfg.check_can_lift()
    except ValueError as exc:
        raise RunError(str(exc)) from None
    plant = Plant(cfg, spec.plant_step_us)
    bounds = RobustBounds.for_design(spec.gains, spec.problem)
    nav = Navigation(spec.nav, spec.problem.kappa_max, spec.problem.chi_max, spec.seed)
    dist = Disturbance(spec.disturbance, bounds.deltaR, spec.seed)
    if spec.faults is not None:
        spec.faults.install(plant, nav, dist, spec.ts_us)
    return PlantSide(cfg, plant, bounds, nav, dist)


class ControllerSide(Protocol):
    """What turns measurements into rotor forces; one method, called by ``simulate``.

    ``period_us``: the side's sample period, us (a whole number of plant steps), or None to
    be called at the controller's updates only (the ZOH at Ts). ``records`` and
    ``imu_records`` collect an ``UpdateRecord`` (and, when the run records the IMU, an
    ``ImuSample``) per controller update."""

    period_us: int | None
    records: list[UpdateRecord]
    imu_records: list[ImuSample]

    def update(self, t_us: int, s: PlantState, R: Mat3, sensed: Measurement, cmd: Command,
               fresh: bool) -> Forces:
        """The rotor forces (N) to hold from t_us (us) on. ``s`` is the plant state, ``R``
        its attitude matrix; ``sensed`` and ``cmd`` the held measurement and command,
        ``fresh`` when the ZOH drew them at t_us (a controller update). May raise Halt."""
        ...


SideFactory = Callable[["RunSpec", PlantSide], ControllerSide]


class Flight(NamedTuple):
    """What ``simulate`` returns: the recorded histories (``record_arrays``), the robust
    bounds of the run, why it stopped early (outcome None and "" when it did not) and the
    wall time of the set-up and the loop, s (not the conversion)."""

    arrays: dict[str, np.ndarray]
    bounds: RobustBounds
    stopped: Outcome | None
    stop_reason: str
    wall_s: float
    info: dict[str, Any] = {}  # noqa: RUF012 - never mutated; the side's extra summary keys


def state_lost(R: Mat3, Omega: Vec3, t_us: int, spin2: float) -> tuple[Outcome, str] | None:
    """Why a run must stop at t_us: a non-finite attitude R or rate Omega (NAN), or
    |Omega|^2 above spin2 (rad^2/s^2, DIVERGED); None while the state is fine."""
    if not (math.isfinite(sum(R)) and math.isfinite(Omega[0] + Omega[1] + Omega[2])):
        return Outcome.NAN, f"non-finite state at t = {t_us / 1e6:g} s"
    if Omega[0] * Omega[0] + Omega[1] * Omega[1] + Omega[2] * Omega[2] > spin2:
        return Outcome.DIVERGED, (f"|Omega| above the spin limit "
                                  f"{math.degrees(math.sqrt(spin2)):g} deg/s at "
                                  f"t = {t_us / 1e6:g} s")
    return None


def end_state_lost(s: PlantState, spin2: float) -> tuple[Outcome, str] | None:
    """Why the state after the last step ends the run as lost (None: it does not)."""
    if not all(math.isfinite(x) for x in s.q + s.Omega):
        return Outcome.NAN, "non-finite state at the end"
    if sum(x * x for x in s.Omega) > spin2:
        return Outcome.DIVERGED, "|Omega| above the spin limit at the end"
    return None


def simulate(spec: RunSpec, side_for: SideFactory,
             progress: Callable[[int, int], None] | None = None, acyclic: bool = True
             ) -> Flight:
    """Fly one (validated) run: build its world, ``side_for(spec, world)`` its controller
    side, and loop (module docstring). ``progress(done_steps, total_steps)`` is called now
    and then. ``acyclic``: the side allocates no reference cycles, so the cyclic collector
    is paused over the loop and the conversion (15-20 % of the in-process wall time); else
    (pymavlink allocates cycles) one full collection and ``gc.freeze()`` before the run, the
    collector left on. Exceptions other than Halt propagate (nothing is recorded).

    A side may also have ``stand(state, min_us)`` (flown before the first step for nav
    "estimator", min_us = ``spec.stand_us``: the plant held on its stand, sitl.estimation),
    ``extra_arrays()`` (histories merged into the recorded arrays) and ``info()`` (keys for
    the summary)."""
    if not acyclic:
        gc.collect()
        gc.freeze()  # no full collections of the long-lived objects during the run
    wall0 = time.perf_counter()
    world = plant_side(spec)
    side = side_for(spec, world)
    plant = world.plant
    zoh = ZeroOrderHold(spec.ts_us)
    h_us = spec.plant_step_us
    n_steps = spec.duration_us // h_us
    period = side.period_us
    if spec.stand_us or spec.nav == "estimator":  # the estimator aligns on the stand
        stand = getattr(side, "stand", None)
        if stand is None:
            raise RunError(f"{type(side).__name__} has no stand phase")
        stand(plant.initial_state(spec.R0, ZERO, spec.p0, F=(0.0, 0.0, 0.0, 0.0)),
              spec.stand_us)
    s = plant.initial_state(spec.R0, spec.Omega0, spec.p0)
    states = [s]
    dist_rec: list[Vec3] = []
    no_dist = spec.disturbance == "none"
    dM: Vec3 = ZERO
    F_cmd: Forces = (0.0, 0.0, 0.0, 0.0)
    sensed: Any = None
    cmd: Any = None
    stopped: Outcome | None = None
    stop_reason = ""
    spin2 = spec.spin_limit ** 2
    chunk = max(1, n_steps // 200)
    step, due, measure, ref_at = plant.step_fn, zoh.due, world.nav.measure, spec.reference.at
    dist_at, update = world.dist.at, side.update
    next_t = 0  # the side's next sample time: a cheap local test per plant step
    n_done = 0
    gc_was_enabled = gc.isenabled()
    if acyclic:
        gc.disable()
    try:
        try:
            for k in range(n_steps):  # bounded: n_steps <= MAX_STEPS
                t = k * h_us
                if t >= next_t:
                    R = quat_to_mat(s.q)
                    Om = s.Omega
                    lost = state_lost(R, Om, t, spin2)
                    if lost is not None:
                        stopped, stop_reason = lost
                        break
                    fresh = due(t)
                    if fresh:
                        sensed = measure(R, Om)
                        cmd = ref_at(t)
                    F_cmd = update(t, s, R, sensed, cmd, fresh)
                    next_t = zoh.next_us if period is None else t + period
                if progress is not None and k % chunk == 0:
                    progress(k, n_steps)
                if not no_dist:
                    dM = dist_at(t)
                    dist_rec.append(dM)
                s = step(s, F_cmd, dM)
                states.append(s)
                n_done = k + 1
        except Halt as halt:
            stopped, stop_reason = halt.outcome, halt.reason
        if stopped is None and not stop_reason and n_done == n_steps:
            stopped, stop_reason = end_state_lost(states[-1], spin2) or (None, "")
        if progress is not None:
            progress(n_steps, n_steps)
        wall = time.perf_counter() - wall0
        # Still without the collector (in-process): waking it over ~5 tuples per step would
        # cost more than the conversion itself.
        arrays = record_arrays(states, dist_rec, side.records,
                               side.imu_records if spec.imu else [], h_us, spec.attitude_only)
        del states
        extra = getattr(side, "extra_arrays", None)
        if extra is not None:
            arrays.update(extra())
    finally:
        if acyclic and gc_was_enabled:
            gc.enable()
    info = getattr(side, "info", None)
    return Flight(arrays, world.bounds, stopped, stop_reason, wall,
                  {} if info is None else info())


def record_arrays(states: list[PlantState], dist: list[Vec3], ticks: list[UpdateRecord],
                  imu: list[ImuSample], h_us: int, attitude_only: bool
                  ) -> dict[str, np.ndarray]:
    """Plant-grid histories (one row per plant sample) and ``tick_*`` histories (one row per
    controller update); 3x3 matrices are kept temporarily under ``_R*`` keys."""
    n = len(states)
    a: dict[str, np.ndarray] = {}
    a["t_us"] = np.arange(n, dtype=np.int64) * h_us
    a["t_s"] = a["t_us"] / 1e6

    def col(i: int, width: int) -> np.ndarray:
        flat = chain.from_iterable(map(itemgetter(i), states))
        return np.fromiter(flat, dtype=float, count=width * n).reshape(n, width)

    a["q"] = col(0, 4)
    a["Omega"] = col(1, 3)
    if not attitude_only:
        a["p"] = col(2, 3)
        a["v"] = col(3, 3)
    a["F_applied"] = col(4, 4)
    if dist:
        d = np.array(dist, dtype=float)
        a["DeltaM"] = np.vstack([d, d[-1:]])
    add_tick_arrays(a, ticks, imu)
    return a


def add_tick_arrays(a: dict[str, np.ndarray], ticks: list[UpdateRecord], imu: list[ImuSample]
                    ) -> None:
    """Add the ``tick_*`` histories of the records (one row per controller update), the held
    commands ``F_cmd`` on the plant grid ``a["t_us"]`` and the ``imu_*`` samples to the
    plant-grid arrays ``a`` (record_arrays' second half)."""
    m = len(ticks)

    def tick(name: str, *shape: int) -> np.ndarray:
        return np.array(list(map(attrgetter(name), ticks)), dtype=float).reshape(m, *shape)

    cols = {"t_us": np.array(list(map(attrgetter("t_us"), ticks)), dtype=np.int64)}
    for name, shape in TICK_SHAPES.items():
        cols[name] = tick(f"sensed.{name}" if name in Measurement._fields else name, *shape)
    cols["saturated"] = np.array(list(map(attrgetter("saturated"), ticks)), dtype=bool)
    add_tick_columns(a, cols)
    if imu:
        for j, nm in enumerate(ImuSample._fields):
            a[f"imu_{nm}"] = np.array([x[j] for x in imu])


#: The float columns of the controller updates (UpdateRecord's fields; sensed.* by their
#: own names) and the shape of one row.
TICK_SHAPES: dict[str, tuple[int, ...]] = {
    "R": (3, 3), "Omega": (3,), "R_bar": (3, 3), "Omega_bar": (3,), "phi": (3,), "chi": (3,),
    "eR_bar": (3,), "eW_bar": (3,), "Psi_bar": (), "torque": (3,), "F_mix": (4,),
    "controls": (4,), "thrust": (), "Rd": (3, 3), "F_cmd": (4,)}


def add_tick_columns(a: dict[str, np.ndarray], c: dict[str, np.ndarray]) -> None:
    """Add the ``tick_*`` arrays and the held commands ``F_cmd`` on the plant grid
    ``a["t_us"]`` from columns ``c`` of the controller updates: ``t_us`` (int64), the
    TICK_SHAPES floats and ``saturated`` (bool); also used by sitl.kernel_run."""
    a["tick_t_us"] = c["t_us"]
    a["tick_t_s"] = a["tick_t_us"] / 1e6
    a["_R_tick"] = c["R"]
    for name in ("Omega", "Omega_bar"):
        a[f"tick_{name}"] = c[name]
    a["_R_bar"] = c["R_bar"]
    for name in ("phi", "chi", "eR_bar", "eW_bar", "Psi_bar", "torque", "F_mix", "controls",
                 "thrust"):
        a[f"tick_{name}"] = c[name]
    a["_R_tick_d"] = c["Rd"]
    a["tick_saturated"] = c["saturated"]
    # Rotor force commands held over [t_k, t_k+1) (F = Fmax u^2 of the controls: the ZOH
    # output); the final sample repeats the last one.
    fc = c["F_cmd"]
    a["tick_F_cmd"] = fc
    m = len(fc)
    if m:
        idx = np.searchsorted(a["tick_t_us"], a["t_us"], side="right") - 1
        a["F_cmd"] = fc[np.clip(idx, 0, m - 1)]
    else:
        a["F_cmd"] = np.zeros((len(a["t_us"]), 4))
