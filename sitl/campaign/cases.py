"""Campaign cases: the grid or the seeded random sample of a campaign, one ``Case`` each.

A case is plain numbers and names (gains, Ts, initial attitude and rate, noise kind and seed,
disturbance, law, duration, plant step, vehicle fingerprint). Its ``case_id`` is a hash of
exactly that content, so it is stable across runs, machines and backends and independent of
labels and of the order of generation; resuming a campaign matches finished cases by it.

Every random number a case needs is drawn here, at generation, from seeded generators
(``random.Random`` with string seeds, as sitl does), never in a worker: the same campaign file
gives the same cases everywhere.

A case flies one of three manoeuvres (``MANOEUVRES``): ``hold`` (every campaign before the
manoeuvre axis: attitude only, hold Rd = I from the initial condition; sitl's stabilize),
``stick`` (sitl's stick scenario: the scripted roll, pitch, yaw and height input in 6 DOF
with the altitude-hold PID, from rest at 10 m) or ``flip`` (sitl's flip scenario: a 360 deg
flip and a back-flip in pitch at the mode's limits, attitude only, from rest). The stick and
flip cases ignore the initial-condition axis and last at least their script (stick: 12 s;
flip: until 3 s after the back-flip). A nav ``estimator`` case has a stand phase of
sitl.estimation.STAND_S before the release (the estimator aligns on it). Both enter the
content (and so the id) only when they differ from the old cases' (hold, no stand): the ids
of existing campaigns do not change.

Per design (mode, gains) the analytic numbers are computed once: TsMAX (5.16) under both
readings of Table 5.1 (MATH.md), the error measure (7.1) and the ellipse extremes (4.38).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import random
from dataclasses import dataclass
from typing import Any

from fcu.design import bounds as design
from fcu.math import so3
from fcu.math.laws import Gains
from fcu.math.vec import m3
from fcu.vehicle import Vehicle
from sitl.campaign.schema import MANOEUVRES as MANOEUVRES
from sitl.campaign.schema import Campaign, DesignChoice, InitialSpec, Range
from sitl.disturbance import random_direction
from sitl.estimation import STAND_S, uses_estimator
from sitl.references import AttitudeHold, PitchManoeuvre, flip_and_backflip, stick_script
from sitl.runner import RunSpec
from sitl.scenarios import (
    FLIP_BACK_S,
    FLIP_START_S,
    STABILIZE_EULER_DEG,
    STABILIZE_RATE_DPS,
    STICK_SCRIPT,
    problem_for,
)

#: Bump when the meaning of a case's content changes (invalidates finished results).
CASE_VERSION = 1
#: Start height of a stick case, m (NED p0 = (0, 0, -10), as sitl's stick scenario).
STICK_P0 = (0.0, 0.0, -10.0)


@dataclass(frozen=True)
class DesignInfo:
    """A design and what the thesis's analysis says about it (ms, deg, deg/s)."""

    design_id: str
    label: str
    source: str
    mode: str
    kR: float  # N m
    kW: float  # N m s
    c: float  # N m s
    c_frac: float  # c / c_max of (3.49)
    tsmax_thesis_ms: float  # TsMAX (5.16), 'thesis' reading of Table 5.1
    tsmax_corrected_ms: float  # TsMAX (5.16), 'corrected' reading
    error_bound_deg: float  # e of (7.1)-(7.2), k1 = 1, k2 = 1 s
    ellipse_eR_deg: float  # asin(x_max) of the ellipse (4.37)-(4.38)
    ellipse_eW_dps: float  # y_max of the ellipse

    @classmethod
    def of(cls, d: DesignChoice, vehicle: Vehicle) -> DesignInfo:
        ev = {rd: design.evaluate(d.kR, d.kW, d.c, problem_for(vehicle, d.mode, rd))
              for rd in ("thesis", "corrected")}
        e = ev["thesis"]
        did = _digest({"mode": d.mode, "kR": d.kR, "kW": d.kW, "c": d.c,
                       "vehicle": vehicle_id(vehicle)})[:10]
        return cls(did, d.label, d.source, d.mode, d.kR, d.kW, d.c,
                   float(d.c / e.c_max), float(ev["thesis"].ts_max * 1e3),
                   float(ev["corrected"].ts_max * 1e3), float(e.error_deg),
                   math.degrees(math.asin(float(e.x_max))), math.degrees(float(e.y_max)))


@dataclass(frozen=True)
class Case:
    """One run of a campaign. Times in whole us, angles in rad, rates in rad/s, gains SI."""

    design: DesignInfo
    ts_us: int
    ic: str  # "thesis" (7.6.1), "random-axes" or "rest" (stick and flip)
    rotvec0: tuple[float, float, float]  # initial attitude R0 = exp(hat(rotvec0)), rad (2.23)
    omega0: tuple[float, float, float]  # initial body rate, rad/s
    nav: str
    seed: int
    disturbance: str
    law: str
    duration_us: int
    plant_step_us: int
    settle_fraction: float
    vehicle_id: str
    manoeuvre: str = "hold"
    stand_us: int = 0  # nav "estimator": the stand phase before the release, us

    def content(self) -> dict[str, Any]:
        """What the simulation depends on, and nothing else (the id's input)."""
        d = self.design
        out = {"v": CASE_VERSION, "mode": d.mode, "kR": d.kR, "kW": d.kW, "c": d.c,
               "ts_us": self.ts_us, "rotvec0": list(self.rotvec0),
               "omega0": list(self.omega0), "nav": self.nav, "seed": self.seed,
               "disturbance": self.disturbance, "law": self.law,
               "duration_us": self.duration_us, "plant_step_us": self.plant_step_us,
               "settle_fraction": self.settle_fraction, "vehicle": self.vehicle_id}
        # Only when they differ from the old cases' (hold, no stand): old ids unchanged.
        if self.manoeuvre != "hold":
            out["manoeuvre"] = self.manoeuvre
        if self.stand_us:
            out["stand_us"] = self.stand_us
        return out

    @functools.cached_property
    def case_id(self) -> str:
        """A stable id: 16 hex digits of the SHA-256 of the content (computed once per case:
        the case is frozen, and the campaign asks for it several times)."""
        return _digest(self.content())[:16]

    def spec(self, vehicle: Vehicle, problem: design.DesignProblem | None = None) -> RunSpec:
        """The sitl.runner RunSpec of this case (hold: attitude only, Rd = I; stick and
        flip: the sitl scenarios' references, module docstring). ``problem``: the vehicle's
        design problem in this case's mode (sitl.scenarios.problem_for), when the caller has
        it already."""
        d = self.design
        if problem is None:
            problem = problem_for(vehicle, d.mode)
        kw: dict[str, Any] = {"reference": AttitudeHold(), "attitude_only": True}
        if self.manoeuvre == "flip":
            kw["reference"] = flip_reference(problem.mode)
        elif self.manoeuvre == "stick":
            kw.update(reference=stick_script(STICK_SCRIPT), attitude_only=False,
                      altitude_hold=True, p0=STICK_P0)
        return RunSpec(scenario="campaign", vehicle=vehicle, gains=Gains(d.kR, d.kW, d.c),
                       problem=problem, ts_us=self.ts_us,
                       duration_us=self.duration_us, plant_step_us=self.plant_step_us,
                       R0=m3(so3.exp(self.rotvec0)),
                       Omega0=self.omega0, law=self.law, nav=self.nav, seed=self.seed,
                       disturbance=self.disturbance,
                       settle_fraction=self.settle_fraction, gains_source=d.label,
                       stand_us=self.stand_us, **kw)

    def columns(self) -> dict[str, Any]:
        """The case's columns of the table (inputs and the design's analytic numbers)."""
        d = self.design
        ts_ms = self.ts_us / 1e3
        return {
            "case_id": self.case_id, "design_id": d.design_id, "design": d.label,
            "source": d.source, "mode": d.mode, "kR": d.kR, "kW": d.kW, "c": d.c,
            "c_frac": d.c_frac, "ts_ms": ts_ms,
            "tsmax_thesis_ms": d.tsmax_thesis_ms, "tsmax_corrected_ms": d.tsmax_corrected_ms,
            "ts_over_tsmax_thesis": ts_ms / d.tsmax_thesis_ms,
            "ts_over_tsmax_corrected": ts_ms / d.tsmax_corrected_ms,
            "error_bound_deg": d.error_bound_deg, "ellipse_eR_deg": d.ellipse_eR_deg,
            "ellipse_eW_dps": d.ellipse_eW_dps, "ic": self.ic,
            "attitude0_deg": math.degrees(math.sqrt(sum(x * x for x in self.rotvec0))),
            "rate0_dps": math.degrees(math.sqrt(sum(x * x for x in self.omega0))),
            "rotvec0_x": self.rotvec0[0], "rotvec0_y": self.rotvec0[1],
            "rotvec0_z": self.rotvec0[2], "omega0_x": self.omega0[0],
            "omega0_y": self.omega0[1], "omega0_z": self.omega0[2], "nav": self.nav,
            "seed": self.seed, "disturbance": self.disturbance, "law": self.law,
            "duration_s": self.duration_us / 1e6, "plant_step_ms": self.plant_step_us / 1e3,
            "manoeuvre": self.manoeuvre, "stand_s": self.stand_us / 1e6,
        }


#: Column order of the case part of the table.
CASE_COLUMNS: tuple[str, ...] = (
    "case_id", "design_id", "design", "source", "mode", "kR", "kW", "c", "c_frac", "ts_ms",
    "tsmax_thesis_ms", "tsmax_corrected_ms", "ts_over_tsmax_thesis", "ts_over_tsmax_corrected",
    "error_bound_deg", "ellipse_eR_deg", "ellipse_eW_dps", "ic", "attitude0_deg", "rate0_dps",
    "rotvec0_x", "rotvec0_y", "rotvec0_z", "omega0_x", "omega0_y", "omega0_z", "nav", "seed",
    "disturbance", "law", "duration_s", "plant_step_ms")
#: Case columns added with the manoeuvre axis and nav estimator (appended after the result
#: columns, so older tables keep their column order: sitl.campaign.store).
CASE_COLUMNS_2: tuple[str, ...] = ("manoeuvre", "stand_s")


def flip_reference(mode: design.FlightMode) -> Any:
    """sitl's flip scenario's reference in a mode: a 360 deg pitch flip from FLIP_START_S and
    a back-flip from max(FLIP_BACK_S, 3 s after the flip ends), at the mode's limits."""
    t_flip = PitchManoeuvre(0.0, 2.0 * math.pi, mode.dOmegad_max, mode.Omegad_max).duration_s
    back = max(FLIP_BACK_S, FLIP_START_S + t_flip + 3.0)
    return flip_and_backflip(mode.dOmegad_max, mode.Omegad_max, FLIP_START_S, back)


def manoeuvre_duration_us(manoeuvre: str, mode: design.FlightMode, duration_us: int,
                          h_us: int) -> int:
    """A case's duration (us): the campaign's, or longer for a manoeuvre's script (stick:
    its last key frame; flip: 3 s after the back-flip ends), rounded up to the plant step."""
    if manoeuvre == "stick":
        need = STICK_SCRIPT[-1][0]
    elif manoeuvre == "flip":
        ms = flip_reference(mode).manoeuvres
        need = max(m.start_s + m.duration_s for m in ms) + 3.0
    else:
        return duration_us
    need_us = -(-round(need * 1e6) // h_us) * h_us
    return max(duration_us, need_us)


def _digest(obj: Any) -> str:
    """SHA-256 hex of canonical JSON (floats by repr, so equal numbers hash equally)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


def vehicle_id(vehicle: Vehicle) -> str:
    """A fingerprint of every vehicle field (12 hex digits)."""
    return _digest(json.loads(json.dumps(dataclasses.asdict(vehicle))))[:12]


def thesis_ic() -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The initial condition of 7.6.1 as (rotation vector rad, body rate rad/s): Euler
    (0, 0, 45 deg) in the thesis's (yaw, pitch, roll) order (2.31) and a 20 deg/s pitch rate
    (sitl.scenarios' constants)."""
    yaw, pitch, roll = (math.radians(x) for x in STABILIZE_EULER_DEG)
    rv = so3.log(so3.euler_zyx_to_R(roll, pitch, yaw))
    return (float(rv[0]), float(rv[1]), float(rv[2])), tuple(  # type: ignore[return-value]
        math.radians(x) for x in STABILIZE_RATE_DPS)


def _axes_ic(att_deg: float, rate_dps: float, rng: random.Random
             ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A rotation of att_deg about a random axis and a rate of rate_dps along a random
    direction (both uniform on the sphere, drawn from rng in that order)."""
    a, w = math.radians(att_deg), math.radians(rate_dps)
    n, m = random_direction(rng), random_direction(rng)
    return (a * n[0], a * n[1], a * n[2]), (w * m[0], w * m[1], w * m[2])


def generate(camp: Campaign) -> list[Case]:
    """The campaign's cases in a fixed order (grid: designs x Ts x manoeuvre x initial x noise
    x seeds x disturbance, stick and flip from rest whatever the initial axis; random: as
    drawn, ``samples`` distinct ones), duplicates (same id) dropped."""
    vid = vehicle_id(camp.vehicle)
    infos = [DesignInfo.of(d, camp.vehicle) for d in camp.designs]
    common = {"law": camp.law, "plant_step_us": camp.plant_step_us,
              "settle_fraction": camp.settle_fraction, "vehicle_id": vid}
    stand_us = round(STAND_S * 1e6)
    out: dict[str, Case] = {}

    def add(info: DesignInfo, ts_us: int, ic: str, rv: Any, om: Any, nav: str, seed: int,
            dist: str, man: str) -> None:
        dur = manoeuvre_duration_us(man, design.MODES[info.mode], camp.duration_us,
                                    camp.plant_step_us)
        case = Case(info, ts_us, ic, rv, om, nav, seed, dist, duration_us=dur,
                    manoeuvre=man, stand_us=stand_us if uses_estimator(nav) else 0,
                    **common)  # type: ignore[arg-type]
        out.setdefault(case.case_id, case)

    rest = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    if camp.sampling == "grid":
        assert isinstance(camp.ts, list)
        for info in infos:
            for ts_us in camp.ts:
                for man in camp.manoeuvres:
                    for j, ic in enumerate(camp.initial if man == "hold" else (None,)):
                        for nav in camp.noise:
                            for seed in camp.seeds:
                                if ic is None:
                                    kind, (rv, om) = "rest", rest
                                else:
                                    kind, (rv, om) = ic.kind, _ic_grid(ic, j, seed)
                                for dist in camp.disturbance:
                                    add(info, ts_us, kind, rv, om, nav, seed, dist, man)
        return list(out.values())
    rng = random.Random(f"campaign:{camp.name}:{camp.seed}")
    assert camp.samples is not None
    # Draw until `samples` distinct cases (a draw can repeat one, say a Ts that rounds to
    # the same plant step), within a bounded number of draws.
    for _ in range(10 * camp.samples):
        if len(out) >= camp.samples:
            break
        info = rng.choice(infos)
        ts_us = _draw_ts(camp, rng)
        ic = rng.choice(camp.initial)
        if ic.kind == "thesis":
            rv, om = thesis_ic()
        else:
            att = _draw(ic.attitude_deg, rng)
            rate = _draw(ic.rate_dps, rng)
            rv, om = _axes_ic(att, rate, rng)
        nav = rng.choice(camp.noise)
        seed = (rng.randint(*camp.seed_range) if camp.seed_range is not None
                else rng.choice(camp.seeds))
        dist = rng.choice(camp.disturbance)
        # drawn last, and only with a manoeuvre axis: older samples draw what they drew
        man = rng.choice(camp.manoeuvres) if camp.manoeuvres != ("hold",) else "hold"
        kind = ic.kind
        if man != "hold":
            kind, (rv, om) = "rest", rest
        add(info, ts_us, kind, rv, om, nav, seed, dist, man)
    return list(out.values())


def _ic_grid(ic: InitialSpec, j: int, seed: int
             ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A grid's initial condition: the same for every design and Ts (comparable sweeps); its
    axes drawn from the entry's index and the noise seed."""
    if ic.kind == "thesis":
        return thesis_ic()
    assert not isinstance(ic.attitude_deg, Range) and not isinstance(ic.rate_dps, Range)
    return _axes_ic(ic.attitude_deg, ic.rate_dps, random.Random(f"campaign-ic:{j}:{seed}"))


def _draw(v: float | Range, rng: random.Random) -> float:
    return v.draw(rng.random()) if isinstance(v, Range) else v


def _draw_ts(camp: Campaign, rng: random.Random) -> int:
    """A random sample's Ts (us): from the list, or from the range rounded to a whole
    multiple of the plant step (at least one step)."""
    h = camp.plant_step_us
    if isinstance(camp.ts, list):
        return rng.choice(camp.ts)
    return max(1, round(camp.ts.draw(rng.random()) * 1e3 / h)) * h
