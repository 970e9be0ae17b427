"""The thesis's experiments (7.5-7.6) and a few more, as named scenarios.

A scenario turns options (Ts, gains, mode, seed, duration, ...) into one or more RunSpecs,
runs them, and summarises. Decisions where the thesis is silent or ambiguous:

- Euler angles "(0, 0, 45 deg)" of 7.6.1 are read in the thesis's own tuple order (2.31),
  (psi, theta, phi) = (yaw, pitch, roll): a 45 deg roll, R0 = exp(45 deg e1). (It also matches
  "similar to the attitude seen in Figure 7.9", a visibly tilted craft; both readings start
  45 deg from Rd = I.) The "20 deg/s pitching angular velocity" is Omega0 = (0, 20 deg/s, 0).
- Gains "as the thesis chose them": best_for_ts(mode, Ts) (fcu.design.search, through the
  disk cache of sitl.design_cache: a warm run does not search) for
  1 ms <= Ts <= the mode's TsMAX ceiling; below 1 ms the 1 ms design (Fig 7.10 draws only the
  1, 10, 20 and 30 ms ellipses; 0.5 ms is the near-continuous reference of the 1 ms run);
  beyond the ceiling, the design for the largest of the thesis's Ts = 1, 10, 20, 30 ms that
  the mode reaches (the 30 ms design in stable mode, as the thesis did), and when none does
  (super-acrobatic: TsMAX tops out at about 4.2 ms under the 'thesis' reading) the ceiling
  design, the admissible gains with the largest TsMAX. Every run's JSON says which.
- Flip: the thesis flies a super-acrobatic 20 ms design that does not exist under the printed
  equations (docs/mathematics.md). Fallback: the super-acrobatic ceiling design, flown at
  Ts = 20 ms; the robust term's bounds and the ellipse are those of the super-acrobatic mode
  the flip needs.
  (The acrobatic 20 ms design is the other candidate; its ellipse does not exist in the
  super-acrobatic problem, so it is not a design for this manoeuvre. ``--kR/--kW/--c`` or
  ``--gains`` fly any other choice.)
- Random gains (Fig 7.11): kR, kW log-uniform in [1e-3, 1] (N m, N m s; Fig 7.6's gain axis
  spans 0-0.2) and c uniform in (0.01, 0.99) of its (3.49) limit, kept when admissible
  (the ellipse exists); seeded.
- ``--nav estimator``: every run (all of them start in the air) begins with a stand phase
  (``Options.stand_s``, default 2 s, and until the estimator is aligned): the plant held at R0
  with zero rate, motors off, the IMU reading gravity; then the release with Omega0 and the
  run's clock at 0 (sitl.estimation).
- Attitude-only (no position integration) for stabilize, ts-sweep, random-gains, flip and
  euler-step, as the thesis's attitude studies; the stick scenario flies in 6 DOF with the
  altitude-hold PID. ``--position`` switches 6 DOF + altitude hold on for any scenario.
"""

from __future__ import annotations

import functools
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from fcu.design import bounds as design
from fcu.design.bounds import MODES, Conventions, DesignProblem, Reading
from fcu.design.search import Design, InfeasibleError
from fcu.math import so3
from fcu.math.laws import Gains
from fcu.math.vec import ZERO, m3
from fcu.vehicle import Vehicle
from sitl import design_cache
from sitl.estimation import STAND_S, uses_estimator
from sitl.references import (
    AttitudeHold,
    EulerStep,
    PitchManoeuvre,
    flip_and_backflip,
    stick_script,
)
from sitl.runner import RunResult, RunSpec, run

#: Sample times (ms) at which the thesis chose gains from its curves (7.6.1).
THESIS_DESIGN_TS_MS = (1.0, 10.0, 20.0, 30.0)
#: The sweep of Fig 7.10, ms.
SWEEP_TS_MS = (0.5, 1.0, 10.0, 20.0, 30.0, 50.0, 75.0, 100.0, 150.0, 200.0, 500.0, 1000.0)
#: Initial condition of 7.6.1: Euler (yaw, pitch, roll) = (0, 0, 45 deg), 20 deg/s pitch rate.
STABILIZE_EULER_DEG = (0.0, 0.0, 45.0)  # (yaw, pitch, roll) as (2.31) orders them
STABILIZE_RATE_DPS = (0.0, 20.0, 0.0)
#: Flip and back-flip start times, s (Fig 7.16: the flip starts at t = 3 s).
FLIP_START_S, FLIP_BACK_S = 3.0, 9.0
#: Random gains search box (Fig 7.11), N m and N m s.
RANDOM_LOG10_RANGE = (-3.0, 0.0)


class ScenarioError(ValueError):
    """Options a scenario cannot run with; the message is one line."""


@dataclass(frozen=True)
class Options:
    """What the command line (or a test) asks of a scenario. None: the scenario's default."""

    vehicle: Vehicle
    ts_ms: tuple[float, ...] | None = None
    gains: Gains | None = None
    gains_source: str = ""
    mode: str | None = None
    reading: str = "thesis"
    seed: int = 1
    duration_s: float | None = None
    plant_step_ms: float = 0.5
    nav: str = "random"
    disturbance: str = "none"
    law: str = "robust"
    position: bool = False
    imu: bool = False
    n_random: int = 8
    stand_s: float = STAND_S  # nav "estimator": stand phase before the release, s


@dataclass(frozen=True)
class ScenarioPlan:
    """What a scenario's builder makes of the options: the runs to fly, in order, with a
    label each, the scenario's notes, and the extra keys of its JSON summary (``multi``:
    report a list of runs even when there is one)."""

    specs: tuple[RunSpec, ...]
    labels: tuple[str, ...]
    notes: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.specs) != len(self.labels):
            raise ValueError(f"{len(self.specs)} runs but {len(self.labels)} labels")

    def result(self, scenario: str, runs: list[RunResult]) -> ScenarioResult:
        """The ScenarioResult of these runs (flown in-process or over the link)."""
        return ScenarioResult(scenario, runs, list(self.labels), list(self.notes),
                              dict(self.extra))


@dataclass
class ScenarioResult:
    """The runs of a scenario and what it says about them."""

    scenario: str
    runs: list[RunResult]
    labels: list[str]
    notes: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """One JSON object: a single run's summary, or {'scenario', 'runs': [...]}."""
        if len(self.runs) == 1 and not self.extra.get("multi"):
            out = dict(self.runs[0].summary)
            out["notes"] = list(dict.fromkeys(out.get("notes", []) + self.notes))
            out.update({k: v for k, v in self.extra.items() if k != "multi"})
            return out
        return {"scenario": self.scenario, "notes": self.notes,
                **{k: v for k, v in self.extra.items() if k != "multi"},
                "runs": [dict(r.summary, label=lb) for r, lb in
                         zip(self.runs, self.labels, strict=True)],
                "sim_seconds": sum(r.summary["sim_seconds"] for r in self.runs),
                "wall_seconds": sum(r.summary["wall_seconds"] for r in self.runs)}


Progress = Callable[[str, int, int], None]
Builder = Callable[["Options", "Scenario"], ScenarioPlan]


@dataclass(frozen=True)
class Scenario:
    """A named experiment: its one-line description, the flight mode, Ts (ms) and duration
    (s) it flies by default, and the builder that turns options into a ScenarioPlan."""

    name: str
    description: str
    mode: str
    ts_ms: float
    duration_s: float
    builder: Builder

    def plan(self, opts: Options) -> ScenarioPlan:
        """The runs these options ask for (ScenarioError for options it cannot run with)."""
        return self.builder(opts, self)

    def run(self, opts: Options, progress: Progress | None = None) -> ScenarioResult:
        """Plan and fly every run in-process (``progress(label, done, total)``)."""
        plan = self.plan(opts)
        runs = []
        for spec, label in zip(plan.specs, plan.labels, strict=True):
            cb = None if progress is None else functools.partial(progress, label)
            runs.append(run(spec, cb))
        return plan.result(self.name, runs)


# --------------------------------------------------------------------------------------------
# Design problem and the gain policy
# --------------------------------------------------------------------------------------------

def problem_for(vehicle: Vehicle, mode: str, reading: str = "thesis") -> DesignProblem:
    """The design problem of a vehicle (inertia and navigation bounds) in a flight mode."""
    if mode not in MODES:
        raise ScenarioError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")
    try:
        conv = Conventions(Reading(reading))
    except ValueError:
        raise ScenarioError(f"unknown reading {reading!r}; expected thesis or corrected") \
            from None
    return DesignProblem(lambda_min=vehicle.lambda_min, lambda_max=vehicle.lambda_max,
                         kappa_max=vehicle.kappa_max, chi_max=vehicle.chi_max,
                         mode=MODES[mode], delta_r=vehicle.delta_r_nm, conventions=conv)


@functools.lru_cache(maxsize=64)
def _ceiling(p: DesignProblem) -> Design:
    return design_cache.design("ceiling", p)  # fcu.design.search.ceiling, cached on disk


@functools.lru_cache(maxsize=256)
def _best(p: DesignProblem, ts_ms: float) -> Design:
    return design_cache.design("best_for_ts", p, ts_ms * 1e-3)  # search.best_for_ts


def thesis_design(p: DesignProblem, ts_ms: float) -> tuple[Design, str, list[str]]:
    """The design the thesis's policy picks for Ts (module docstring): (design, source,
    notes). In order: below 1 ms the 1 ms design; above 30 ms the 30 ms design when the mode
    reaches 30 ms (7.6.1); up to the mode's TsMAX ceiling best_for_ts(Ts); beyond it the
    ceiling design."""
    try:
        ceil = _ceiling(p)
    except InfeasibleError as exc:
        raise ScenarioError(str(exc)) from None
    ceil_ms = ceil.ts_max * 1e3
    lo, hi = THESIS_DESIGN_TS_MS[0], THESIS_DESIGN_TS_MS[-1]
    want = max(ts_ms, lo)
    where = f"{p.mode.name} mode, {p.conventions.name} reading"
    notes = []
    if want != ts_ms:
        notes.append(f"Ts = {ts_ms:g} ms flies the {want:g} ms design (the thesis's smallest "
                     "design point; Fig 7.10 draws the 1, 10, 20 and 30 ms ellipses only)")
    if want > hi and hi <= ceil_ms:
        notes.append(f"Ts = {ts_ms:g} ms is beyond the thesis's last design point: flying the "
                     f"{hi:g} ms design, as the thesis did beyond 30 ms (7.6.1)")
        return _best(p, hi), f"best_for_ts({where}, {hi:g} ms)", notes
    if want <= ceil_ms:
        return _best(p, want), f"best_for_ts({where}, {want:g} ms)", notes
    notes.append(f"no admissible design reaches TsMAX >= {ts_ms:g} ms ({where}; the largest "
                 f"TsMAX is {ceil_ms:.3g} ms): fallback to the ceiling design (the admissible "
                 f"gains with the largest TsMAX), flown at Ts = {ts_ms:g} ms")
    return ceil, f"ceiling({where}), TsMAX {ceil_ms:.3g} ms", notes


def gains_for(opts: Options, p: DesignProblem, ts_ms: float) -> tuple[Gains, str, list[str]]:
    """Explicit gains when given, else the thesis's policy."""
    if opts.gains is not None:
        return opts.gains, opts.gains_source or "given", []
    d, src, notes = thesis_design(p, ts_ms)
    return d.gains, src, notes


def random_admissible_gains(p: DesignProblem, n: int, seed: int,
                            max_tries: int = 10_000) -> list[Gains]:
    """n seeded random admissible gain sets (module docstring)."""
    rng = random.Random(f"random-gains:{seed}")
    out: list[Gains] = []
    for _ in range(max_tries):
        if len(out) >= n:
            break
        kR = 10.0 ** rng.uniform(*RANDOM_LOG10_RANGE)
        kW = 10.0 ** rng.uniform(*RANDOM_LOG10_RANGE)
        c = rng.uniform(0.01, 0.99) * float(design.c_limit(kR, kW, p.lambda_min, p.lambda_max))
        if bool(design.evaluate(kR, kW, c, p).admissible):
            out.append(Gains(kR, kW, c))
    if len(out) < n:
        raise ScenarioError(f"found only {len(out)} admissible random gain sets of {n}")
    return out


# --------------------------------------------------------------------------------------------
# Builders
# --------------------------------------------------------------------------------------------

def _us(ms: float, what: str) -> int:
    us = ms * 1e3
    if not (math.isfinite(us) and us > 0.0):
        raise ScenarioError(f"{what} = {ms!r} ms: expected a positive number")
    n = round(us)
    if abs(us - n) > 1e-6 or n <= 0:
        raise ScenarioError(f"{what} = {ms:g} ms is not a whole number of microseconds")
    return n


def _single_ts(opts: Options, sc: Scenario) -> float:
    if opts.ts_ms is None:
        return sc.ts_ms
    if len(opts.ts_ms) != 1:
        raise ScenarioError(f"{sc.name} takes one Ts; got {len(opts.ts_ms)}")
    return opts.ts_ms[0]


def _base(opts: Options, sc: Scenario, p: DesignProblem, ts_ms: float, gains: Gains,
          source: str, notes: Sequence[str], **kw: Any) -> RunSpec:
    dur = opts.duration_s if opts.duration_s is not None else sc.duration_s
    if not (math.isfinite(dur) and dur > 0.0):
        raise ScenarioError(f"duration = {dur!r} s: expected a positive number of seconds")
    h_us = _us(opts.plant_step_ms, "plant step")
    ts_us = _us(ts_ms, "Ts")
    if ts_us < h_us:
        raise ScenarioError(f"Ts = {ts_ms:g} ms is smaller than the plant step "
                            f"{opts.plant_step_ms:g} ms")
    dur_us = round(dur * 1e6)
    if dur_us < h_us:
        raise ScenarioError(f"duration = {dur:g} s is shorter than one plant step")
    position = opts.position or kw.pop("position", False)
    stand_us = 0
    if uses_estimator(opts.nav):
        st = opts.stand_s
        if not (math.isfinite(st) and 0.0 <= st <= 3600.0):
            raise ScenarioError(f"--stand-s {st!r}: expected 0 ... 3600 seconds")
        stand_us = round(st * 1e6)
        kw["stand_us"] = stand_us
    return RunSpec(scenario=sc.name, vehicle=opts.vehicle, gains=gains, problem=p,
                   ts_us=ts_us, duration_us=dur_us, plant_step_us=h_us, law=opts.law,
                   nav=opts.nav, seed=opts.seed, disturbance=opts.disturbance,
                   attitude_only=not position, altitude_hold=position, imu=opts.imu,
                   gains_source=source, notes=tuple(notes), **kw)


def _stabilize_ic() -> dict[str, Any]:
    yaw, pitch, roll = (math.radians(x) for x in STABILIZE_EULER_DEG)
    return {"R0": m3(so3.euler_zyx_to_R(roll, pitch, yaw)),
            "Omega0": tuple(math.radians(x) for x in STABILIZE_RATE_DPS),
            "reference": AttitudeHold()}


def _mode(opts: Options, sc: Scenario) -> str:
    return opts.mode or sc.mode


def build_stabilize(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    ts = _single_ts(opts, sc)
    g, src, notes = gains_for(opts, p, ts)
    spec = _base(opts, sc, p, ts, g, src, notes, **_stabilize_ic())
    return ScenarioPlan((spec,), (f"Ts={ts:g}ms",))


def build_ts_sweep(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    tss = opts.ts_ms if opts.ts_ms is not None else SWEEP_TS_MS
    specs, labels = [], []
    for ts in tss:
        g, src, notes = gains_for(opts, p, ts)
        specs.append(_base(opts, replace(sc, name="ts-sweep"), p, ts, g, src, notes,
                           **_stabilize_ic()))
        labels.append(f"Ts={ts:g}ms")
    ellipses = {}
    if opts.gains is None:
        for t in THESIS_DESIGN_TS_MS:
            try:
                d, _, _ = thesis_design(p, t)
            except ScenarioError:
                continue
            ellipses[f"{t:g}"] = {"kR": d.kR, "kW": d.kW, "c": d.c}
    return ScenarioPlan(tuple(specs), tuple(labels),
                        extra={"multi": True, "design_ellipses_ms": ellipses})


def build_random_gains(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    ts = _single_ts(opts, sc)
    if not (isinstance(opts.n_random, int) and 0 <= opts.n_random <= 1000):
        raise ScenarioError(f"--random-gains = {opts.n_random!r}: expected 0 ... 1000")
    g, src, notes = gains_for(opts, p, ts)
    specs = [_base(opts, sc, p, ts, g, src, notes, **_stabilize_ic())]
    labels = ["best"]
    for i, rg in enumerate(random_admissible_gains(p, opts.n_random, opts.seed)):
        specs.append(_base(opts, sc, p, ts, rg, f"random admissible #{i + 1} (seed "
                           f"{opts.seed})", [], **_stabilize_ic()))
        labels.append(f"random{i + 1}")
    return ScenarioPlan(tuple(specs), tuple(labels), extra={"multi": True})


def build_flip(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    ts = _single_ts(opts, sc)
    g, src, notes = gains_for(opts, p, ts)
    m = p.mode
    t_flip = PitchManoeuvre(0.0, 2.0 * math.pi, m.dOmegad_max, m.Omegad_max).duration_s
    # The thesis: flip from t = 3 s (Fig 7.16), back-flip later (Fig 7.12 spans 15 s; we
    # start it at 9 s, or 3 s after the flip ends in slower modes), 3 s to rest after it.
    back = max(FLIP_BACK_S, FLIP_START_S + t_flip + 3.0)
    ref = flip_and_backflip(m.dOmegad_max, m.Omegad_max, FLIP_START_S, back)
    if opts.duration_s is None:
        opts = replace(opts, duration_s=max(sc.duration_s, back + t_flip + 3.0))
    spec = _base(opts, sc, p, ts, g, src, notes, reference=ref)
    extra = {"flip_duration_s": t_flip, "flip_start_s": FLIP_START_S, "backflip_start_s": back,
             "flip_domegad_max_dps2": math.degrees(m.dOmegad_max),
             "flip_omegad_max_dps": math.degrees(m.Omegad_max)}
    return ScenarioPlan((spec,), (f"Ts={ts:g}ms",), extra=extra)


def build_euler_step(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    ts = _single_ts(opts, sc)
    g, src, notes = gains_for(opts, p, ts)
    ref = EulerStep(1.0, math.radians(20.0), math.radians(-10.0), math.radians(30.0))
    spec = _base(opts, sc, p, ts, g, src, notes, reference=ref)
    return ScenarioPlan((spec,), (f"Ts={ts:g}ms",))


#: The stick scenario's script: (t s, roll deg, pitch deg, yaw deg, height m).
STICK_SCRIPT = ((0.0, 0.0, 0.0, 0.0, 10.0), (1.0, 0.0, 0.0, 0.0, 10.0),
                (2.0, 10.0, 0.0, 0.0, 10.0), (4.0, 10.0, 0.0, 0.0, 10.0),
                (5.0, 0.0, -10.0, 0.0, 12.0), (7.0, 0.0, -10.0, 45.0, 12.0),
                (8.0, 0.0, 0.0, 45.0, 12.0), (12.0, 0.0, 0.0, 45.0, 12.0))


def build_stick(opts: Options, sc: Scenario) -> ScenarioPlan:
    p = problem_for(opts.vehicle, _mode(opts, sc), opts.reading)
    ts = _single_ts(opts, sc)
    g, src, notes = gains_for(opts, p, ts)
    ref = stick_script(STICK_SCRIPT)
    spec = _base(opts, sc, p, ts, g, src, notes, reference=ref, p0=(0.0, 0.0, -10.0),
                 Omega0=ZERO, position=True)
    return ScenarioPlan((spec,), (f"Ts={ts:g}ms",))


SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("stabilize", "7.6.1: from Euler (0, 0, 45 deg) and a 20 deg/s pitch rate to "
             "Rd = I, stable mode", "stable", 10.0, 30.0, build_stabilize),
    Scenario("ts-sweep", "Fig 7.10: stabilize for Ts = 0.5 ... 1000 ms, gains as the thesis "
             "chose them", "stable", 0.0, 30.0, build_ts_sweep),
    Scenario("random-gains", "Fig 7.11: Ts = 100 ms, best gains versus random admissible "
             "gains", "stable", 100.0, 30.0, build_random_gains),
    Scenario("flip", "Figs 7.12-7.16: flip and back-flip in pitch at 1500 deg/s^2, Ts = 20 ms",
             "super-acrobatic", 20.0, 15.0, build_flip),
    Scenario("euler-step", "an Euler-angle step (roll 20, pitch -10, yaw 30 deg at t = 1 s)",
             "acrobatic", 4.0, 8.0, build_euler_step),
    Scenario("stick", "a scripted stick input (roll, pitch, yaw, height) in 6 DOF with the "
             "altitude-hold PID", "stable", 4.0, 12.0, build_stick),
)}


def get(name: str) -> Scenario:
    """The scenario of that name (ScenarioError naming the choices otherwise)."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ScenarioError(f"unknown scenario {name!r}; expected one of "
                            f"{', '.join(SCENARIOS)}") from None
