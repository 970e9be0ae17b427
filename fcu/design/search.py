"""Gain design (thesis ch. 6): the best (kR, kW, c) for a required Ts or a required error.

The search variables are u = log10 kR, v = log10 kW and f = c / c_max(kR, kW), with c_max the
bound (3.49), so that every point searched satisfies (3.49). A coarse grid (log-spaced in kR and
kW, linear in f) is evaluated at once with numpy; the best grid points then seed a local
constrained optimiser (SLSQP), so the answer does not depend on the grid (tests check this).

Problems solved (6.3-6.6):
- ``best_for_ts``: smallest error e with TsMAX >= Ts (what a designer given a loop rate asks);
- ``best_for_error``: largest TsMAX with e <= e_req, i.e. t(e) of (6.5) and its maximiser (6.6);
- ``ceiling``: largest TsMAX over all admissible gains; ``min_error``: smallest e overall;
- ``tradeoff_curve``: the whole t(e) curve of a mode (Figs 7.4-7.7).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from fcu.design import bounds as design
from fcu.design.bounds import DesignProblem, Evaluation
from fcu.math.laws import Gains

#: Search box in log10 of kR (N m) and kW (N m s), and the range of f = c / c_max.
LOG_KR = (-5.0, 2.0)
LOG_KW = (-5.0, 2.0)
F_RANGE = (1e-4, 1.0 - 1e-6)


#: A sample-time bound to search with instead of TsMAX (5.16): (kR, kW, c, problem) -> s,
#: vectorised, NaN where it does not exist (e.g. fcu.design.sampled's sound bound).
TsFunction = Callable[[np.ndarray, np.ndarray, np.ndarray, DesignProblem], np.ndarray]


def _minimize(*args: Any, **kwargs: Any) -> Any:
    """scipy.optimize.minimize, imported on the first search: importing this module (the
    Design type, cached designs: sitl.design_cache) loads no scipy."""
    from scipy.optimize import minimize

    return minimize(*args, **kwargs)


class InfeasibleError(ValueError):
    """No admissible design meets the request; the message is one line."""


@dataclass(frozen=True)
class Grid:
    """Coarse search grid: n_log points per decade-range axis and n_f cross-gain fractions."""

    n_log: int = 36
    n_f: int = 14


@dataclass(frozen=True)
class Design:
    """A design: gains, what they achieve, and what was asked."""

    problem: DesignProblem
    kR: float
    kW: float
    c: float
    request: str  # "ts", "error", "ceiling", "min-error", "evaluate"
    target: float | None = None  # Ts in s or error in deg, as the request says

    @cached_property
    def evaluation(self) -> Evaluation:
        return design.evaluate(self.kR, self.kW, self.c, self.problem)

    @property
    def gains(self) -> Gains:
        return Gains(self.kR, self.kW, self.c)

    @property
    def admissible(self) -> bool:
        return bool(self.evaluation.admissible)

    @property
    def ts_max(self) -> float:
        """TsMAX of these gains, s (nan if the bound does not exist)."""
        return float(self.evaluation.ts_max)

    @property
    def error_deg(self) -> float:
        return float(self.evaluation.error_deg)

    def to_dict(self) -> dict[str, Any]:
        """The JSON object design-gains prints (SI gains, ms, degrees)."""
        ev = self.evaluation
        p = self.problem

        def num(x: Any) -> float | None:
            x = float(x)
            return x if math.isfinite(x) else None

        out: dict[str, Any] = {
            "kR": self.kR, "kW": self.kW, "c": self.c,
            "c_max": num(ev.c_max),
            "ts_max_ms": num(ev.ts_max * 1e3),
            "ts_max_robust_ms": num(ev.ts_max_robust * 1e3),
            "error_deg": num(ev.error_deg),
            "ellipse": {
                "eR_deg": num(np.degrees(np.arcsin(ev.x_max))) if ev.x_max < 1 else None,
                "eW_dps": num(np.degrees(ev.y_max)),
                "x_max": num(ev.x_max),
                "level_r": num(ev.r),
            },
            "deltaE": num(ev.deltaE), "deltaR": num(ev.deltaR), "a": num(ev.a),
            "mode": p.mode.name,
            "conventions": p.conventions.name,
            "psi": p.conventions.psi,
            "request": self.request,
            "problem": {
                "lambda_min_kgm2": p.lambda_min, "lambda_max_kgm2": p.lambda_max,
                "kappa_max_deg": math.degrees(p.kappa_max), "chi_max_dps":
                math.degrees(p.chi_max), "delta_r_nm": p.delta_r,
                "omega_max_dps": math.degrees(p.mode.Omega_max),
                "omegad_max_dps": math.degrees(p.mode.Omegad_max),
                "domegad_max_dps2": math.degrees(p.mode.dOmegad_max),
            },
            "admissible": self.admissible,
        }
        if self.request == "ts" and self.target is not None:
            out["target_ts_ms"] = self.target * 1e3
        if self.request == "error" and self.target is not None:
            out["target_error_deg"] = self.target
        reason = ev.reason()
        if reason is not None:
            out["reason"] = reason
        return out


# --------------------------------------------------------------------------------------------
# Coordinates and the coarse grid
# --------------------------------------------------------------------------------------------

def _gains(x: np.ndarray, p: DesignProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kR, kW, c) of search coordinates x[..., (u, v, f)]."""
    kR = 10.0 ** x[..., 0]
    kW = 10.0 ** x[..., 1]
    c = x[..., 2] * design.c_limit(kR, kW, p.lambda_min, p.lambda_max)
    return kR, kW, c


@dataclass
class _Table:
    """The coarse grid evaluated once for a problem."""

    x: np.ndarray  # (N, 3)
    ts: np.ndarray  # (N,) s, nan where inadmissible
    err: np.ndarray  # (N,) deg, nan where inadmissible


def _grid_table(p: DesignProblem, grid: Grid, ts_fn: TsFunction | None = None) -> _Table:
    u = np.linspace(*LOG_KR, grid.n_log)
    v = np.linspace(*LOG_KW, grid.n_log)
    # f close to 1 matters (the largest TsMAX often sits near the (3.49) limit): cluster there.
    s = np.linspace(0.0, 1.0, grid.n_f)
    f = F_RANGE[0] + (F_RANGE[1] - F_RANGE[0]) * (1.0 - (1.0 - s) ** 2)
    U, V, Fc = np.meshgrid(u, v, f, indexing="ij")
    x = np.stack([U.ravel(), V.ravel(), Fc.ravel()], axis=-1)
    gains = _gains(x, p)
    ev = design.evaluate(*gains, p)
    ts = ev.ts_max if ts_fn is None else ts_fn(*gains, p)
    ok = ev.admissible & np.isfinite(ts)
    return _Table(x, np.where(ok, ts, np.nan), np.where(ok, ev.error_deg, np.nan))


# --------------------------------------------------------------------------------------------
# Local refinement
# --------------------------------------------------------------------------------------------

_BIG = 1e6


class _Objective:
    """Scalar error and log TsMAX at search coordinates, memoised on the last x."""

    def __init__(self, p: DesignProblem, ts_fn: TsFunction | None = None) -> None:
        self.p = p
        self.ts_fn = ts_fn
        self._x: np.ndarray | None = None
        self._val = (math.nan, math.nan)

    def __call__(self, x: np.ndarray) -> tuple[float, float]:
        if self._x is None or not np.array_equal(x, self._x):
            gains = _gains(np.asarray(x, dtype=float), self.p)
            ev = design.evaluate(*gains, self.p)
            ts = float(ev.ts_max if self.ts_fn is None else self.ts_fn(*gains, self.p))
            ok = bool(ev.admissible) and math.isfinite(ts) and ts > 0.0
            e = float(ev.error_deg) if ok else _BIG
            lt = math.log(ts) if ok else -_BIG
            self._x, self._val = np.array(x, dtype=float), (e, lt)
        return self._val

    def error(self, x: np.ndarray) -> float:
        return self(x)[0]

    def log_ts(self, x: np.ndarray) -> float:
        return self(x)[1]


_BOUNDS = [LOG_KR, LOG_KW, F_RANGE]


def _refine(obj: _Objective, x0: np.ndarray, kind: str, target: float | None) -> np.ndarray:
    """SLSQP from x0. kind 'ts': min e s.t. TsMAX >= target; 'error': max TsMAX s.t. e <=
    target; 'ceiling': max TsMAX; 'min-error': min e."""
    opts = {"maxiter": 200, "ftol": 1e-12}
    if kind == "ts":
        assert target is not None
        lt = math.log(target)
        cons = [{"type": "ineq", "fun": lambda x: obj.log_ts(x) - lt}]
        res = _minimize(obj.error, x0, method="SLSQP", bounds=_BOUNDS, constraints=cons,
                       options=opts)
    elif kind == "error":
        assert target is not None
        cons = [{"type": "ineq", "fun": lambda x: (target - obj.error(x)) / target}]
        res = _minimize(lambda x: -obj.log_ts(x), x0, method="SLSQP", bounds=_BOUNDS,
                       constraints=cons, options=opts)
    elif kind == "ceiling":
        res = _minimize(lambda x: -obj.log_ts(x), x0, method="SLSQP", bounds=_BOUNDS,
                       options=opts)
    else:
        res = _minimize(obj.error, x0, method="SLSQP", bounds=_BOUNDS, options=opts)
    return np.asarray(res.x, dtype=float)


def _feasible(obj: _Objective, x: np.ndarray, kind: str, target: float | None,
              rtol: float = 1e-6) -> bool:
    e, lt = obj(x)
    if e >= _BIG:
        return False
    if kind == "ts":
        return lt >= math.log(target) - rtol  # type: ignore[arg-type]
    if kind == "error":
        return e <= target * (1.0 + rtol)  # type: ignore[operator]
    return True


def _score(obj: _Objective, x: np.ndarray, kind: str) -> float:
    e, lt = obj(x)
    return e if kind in ("ts", "min-error") else -lt


def _solve(p: DesignProblem, kind: str, target: float | None, grid: Grid,
           table: _Table | None = None, starts: int = 4,
           x_warm: np.ndarray | None = None, ts_fn: TsFunction | None = None) -> np.ndarray:
    """Coarse grid -> best few feasible seeds -> SLSQP each -> best feasible result."""
    t = table if table is not None else _grid_table(p, grid, ts_fn)
    ok = np.isfinite(t.ts)
    if kind == "ts":
        ok &= t.ts >= target  # type: ignore[operator]
        score = t.err
    elif kind == "error":
        ok &= t.err <= target  # type: ignore[operator]
        score = -t.ts
    elif kind == "ceiling":
        score = -t.ts
    else:
        score = t.err
    obj = _Objective(p, ts_fn)
    seeds: list[np.ndarray] = []
    if x_warm is not None:
        seeds.append(x_warm)
    idx = np.flatnonzero(ok)
    if idx.size:
        order = idx[np.argsort(score[idx], kind="stable")]
        # Distinct seeds: skip grid points within one grid cell of a chosen one.
        cell = np.array([(LOG_KR[1] - LOG_KR[0]) / max(grid.n_log - 1, 1),
                         (LOG_KW[1] - LOG_KW[0]) / max(grid.n_log - 1, 1), 1.0 / grid.n_f])
        chosen: list[np.ndarray] = []
        for i in order:
            xi = t.x[i]
            if all(np.any(np.abs(xi - xc) > 1.5 * cell) for xc in chosen):
                chosen.append(xi)
            if len(chosen) >= starts:
                break
        seeds.extend(chosen)
    if not seeds:
        if kind in ("ts", "error"):
            # The grid may simply be too coarse near a narrow feasible set: try from the
            # points that come closest to feasibility before giving up.
            near = np.flatnonzero(np.isfinite(t.ts))
            if near.size:
                gap = (np.log(target) - np.log(t.ts[near]) if kind == "ts"  # type: ignore[arg-type]
                       else t.err[near] - target)  # type: ignore[operator]
                seeds = [t.x[near[int(np.argmin(gap))]]]
        if not seeds:
            raise InfeasibleError(_infeasible_message(p, kind, target))
    best: np.ndarray | None = None
    for x0 in seeds:
        x = _refine(obj, np.asarray(x0, dtype=float), kind, target)
        candidates = [x, np.asarray(x0, dtype=float)]
        for xc in candidates:
            if _feasible(obj, xc, kind, target) and (
                    best is None or _score(obj, xc, kind) < _score(obj, best, kind)):
                best = xc
    if best is None:
        raise InfeasibleError(_infeasible_message(p, kind, target))
    return best


def _infeasible_message(p: DesignProblem, kind: str, target: float | None) -> str:
    where = f"in {p.mode.name} mode under the {p.conventions.name} reading"
    if kind == "ts":
        return f"no admissible design reaches TsMAX >= {target * 1e3:g} ms {where}"  # type: ignore[operator]
    if kind == "error":
        return f"no admissible design reaches an error <= {target:g} deg {where}"
    return f"no admissible design exists {where} (the error ellipse leaves |eR| <= 1)"


def _design(p: DesignProblem, x: np.ndarray, kind: str, target: float | None) -> Design:
    kR, kW, c = _gains(x, p)
    return Design(p, float(kR), float(kW), float(c), kind, target)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

def best_for_ts(p: DesignProblem, ts_s: float, grid: Grid = Grid()) -> Design:
    """Gains with the smallest error (7.1) among those with TsMAX >= ts_s (s)."""
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise ValueError(f"Ts = {ts_s!r} s: expected a positive sample time")
    table = _grid_table(p, grid)
    if not np.any(table.ts >= ts_s):
        # Nothing on the grid reaches ts_s: the ceiling (refined) decides, and names itself.
        ceil = _design(p, _solve(p, "ceiling", None, grid, table), "ceiling", None)
        if ceil.ts_max < ts_s * (1.0 - 1e-9):
            raise InfeasibleError(_infeasible_message(p, "ts", ts_s)
                                  + f" (the largest TsMAX is {ceil.ts_max * 1e3:.3g} ms)")
    return _design(p, _solve(p, "ts", ts_s, grid, table), "ts", ts_s)


def best_for_ts_with(p: DesignProblem, ts_s: float, ts_fn: TsFunction, grid: Grid = Grid()
                     ) -> Design:
    """Gains with the smallest error (7.1) among those whose sample-time bound ts_fn is
    >= ts_s (s): ``best_for_ts`` with another bound in place of TsMAX (5.16)."""
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise ValueError(f"Ts = {ts_s!r} s: expected a positive sample time")
    table = _grid_table(p, grid, ts_fn)
    if not np.any(table.ts >= ts_s):
        x = _solve(p, "ceiling", None, grid, table, ts_fn=ts_fn)
        top = float(ts_fn(*_gains(x, p), p))
        if not top >= ts_s * (1.0 - 1e-9):
            raise InfeasibleError(_infeasible_message(p, "ts", ts_s)
                                  + f" (the largest bound is {top * 1e3:.3g} ms)")
    return _design(p, _solve(p, "ts", ts_s, grid, table, ts_fn=ts_fn), "ts", ts_s)


def best_for_error(p: DesignProblem, error_deg: float, grid: Grid = Grid()) -> Design:
    """Gains with the largest TsMAX among those with error <= error_deg (6.5-6.6)."""
    if not (math.isfinite(error_deg) and error_deg > 0.0):
        raise ValueError(f"error = {error_deg!r} deg: expected a positive error")
    return _design(p, _solve(p, "error", error_deg, grid), "error", error_deg)


def best_for_error_with(p: DesignProblem, error_deg: float, ts_fn: TsFunction,
                        grid: Grid = Grid()) -> Design:
    """Gains with the largest bound ts_fn among those with error <= error_deg: t(e) (6.5)
    with another bound in place of TsMAX (5.16)."""
    if not (math.isfinite(error_deg) and error_deg > 0.0):
        raise ValueError(f"error = {error_deg!r} deg: expected a positive error")
    return _design(p, _solve(p, "error", error_deg, grid, ts_fn=ts_fn), "error", error_deg)


def ceiling(p: DesignProblem, grid: Grid = Grid()) -> Design:
    """The admissible gains with the largest TsMAX."""
    return _design(p, _solve(p, "ceiling", None, grid), "ceiling", None)


def ceiling_with(p: DesignProblem, ts_fn: TsFunction, grid: Grid = Grid(), starts: int = 4,
                 polish: bool = False) -> Design:
    """The admissible gains with the largest bound ts_fn (``ceiling`` with another bound):
    SLSQP from ``starts`` grid seeds, then with ``polish`` a Nelder-Mead search from the
    best, kept only if it is admissible and better (a bound whose maximum sits on the edge
    of admissibility, where SLSQP's finite differences straddle the cliff, needs it)."""
    x = _solve(p, "ceiling", None, grid, starts=starts, ts_fn=ts_fn)
    if polish:
        obj = _Objective(p, ts_fn)
        lo = np.array([b[0] for b in _BOUNDS])
        hi = np.array([b[1] for b in _BOUNDS])

        def f(y: np.ndarray) -> float:
            return -obj.log_ts(np.clip(y, lo, hi))

        res = _minimize(f, x, method="Nelder-Mead",
                       options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 3000})
        y = np.clip(np.asarray(res.x, dtype=float), lo, hi)
        if _feasible(obj, y, "ceiling", None) and f(y) < f(x):
            x = y
    return _design(p, x, "ceiling", None)


def bound_of(d: Design, ts_fn: TsFunction | None = None) -> float:
    """The sample-time bound of a design, s: TsMAX (5.16), or ts_fn's (nan where none)."""
    if ts_fn is None:
        return d.ts_max
    return float(ts_fn(np.float64(d.kR), np.float64(d.kW), np.float64(d.c), d.problem))


def min_error(p: DesignProblem, grid: Grid = Grid()) -> Design:
    """The admissible gains with the smallest error, whatever their TsMAX."""
    return _design(p, _solve(p, "min-error", None, grid), "min-error", None)


def evaluate(p: DesignProblem, kR: float, kW: float, c: float) -> Design:
    """A Design for given gains (no search)."""
    return Design(p, float(kR), float(kW), float(c), "evaluate", None)


@dataclass
class Curve:
    """The trade-off t(e) of one problem: designs ordered by increasing error and TsMAX."""

    problem: DesignProblem
    designs: list[Design] = field(default_factory=list)
    #: The bound the curve was searched with (None: TsMAX (5.16)).
    ts_fn: TsFunction | None = None

    @property
    def error_deg(self) -> np.ndarray:
        return np.array([d.error_deg for d in self.designs])

    @property
    def ts_max_s(self) -> np.ndarray:
        return np.array([d.ts_max for d in self.designs])

    @property
    def bound_s(self) -> np.ndarray:
        """The searched bound of each design, s (``ts_max_s`` unless ts_fn was given)."""
        return np.array([bound_of(d, self.ts_fn) for d in self.designs])

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.problem.mode.name,
            "conventions": self.problem.conventions.name,
            "points": [{"error_deg": d.error_deg, "ts_max_ms": d.ts_max * 1e3, "kR": d.kR,
                        "kW": d.kW, "c": d.c} for d in self.designs],
        }


def tradeoff_curve(p: DesignProblem, n: int = 25, grid: Grid = Grid(),
                   ts_min_s: float = 0.5e-3, ts_fn: TsFunction | None = None) -> Curve:
    """t(e) (6.5) as n designs, from TsMAX = ts_min_s to the TsMAX ceiling (with ``ts_fn``:
    that bound in place of TsMAX throughout).

    The smallest error of a mode is approached only as the gains grow without bound
    (TsMAX -> 0), so the curve starts at a least useful sample time instead: 0.5 ms, the
    thesis's reference plant step and the fcu's smallest Ts. Each point is the best design for
    its TsMAX (which gives t(e) at that design's error), warm-started from its neighbour and
    seeded from one shared grid.
    """
    table = _grid_table(p, grid, ts_fn)
    hi = _design(p, _solve(p, "ceiling", None, grid, table, ts_fn=ts_fn), "ceiling", None)
    top = bound_of(hi, ts_fn)
    if top <= ts_min_s:
        return Curve(p, [hi], ts_fn)
    curve = Curve(p, ts_fn=ts_fn)
    x_prev: np.ndarray | None = None
    for t in np.linspace(ts_min_s, top, n)[:-1]:
        x = _solve(p, "ts", float(t), grid, table, starts=2, x_warm=x_prev, ts_fn=ts_fn)
        x_prev = x
        curve.designs.append(_design(p, x, "ts", float(t)))
    curve.designs.append(hi)
    return curve


def best_for_ts_on_slice(p: DesignProblem, ts_s: float, c: float, n: int = 60,
                         kR_range: tuple[float, float] = (1e-3, 1.0),
                         kW_range: tuple[float, float] = (1e-4, 1.0)) -> Design:
    """Smallest error with TsMAX >= ts_s on the plane of constant cross gain c (Fig 7.2's
    P0 is this point for the acrobatic mode, c = 0.002, Ts = 10 ms). kR and kW are searched
    on a log grid of n x n inside the given ranges, then refined with SLSQP."""
    lo = np.log10([kR_range[0], kW_range[0]])
    hi = np.log10([kR_range[1], kW_range[1]])
    U, V = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n),
                       indexing="ij")
    ev = design.evaluate(10.0**U, 10.0**V, c, p)
    ok = ev.admissible & (ev.ts_max >= ts_s)
    if not np.any(ok):
        raise InfeasibleError(_infeasible_message(p, "ts", ts_s) + f" on the slice c = {c:g}")
    i = np.unravel_index(np.nanargmin(np.where(ok, ev.error_deg, np.inf)), U.shape)
    x0 = np.array([U[i], V[i]])

    def err(x: np.ndarray) -> float:
        e = design.evaluate(10.0 ** x[0], 10.0 ** x[1], c, p)
        return float(e.error_deg) if bool(e.admissible) else _BIG

    def log_ts(x: np.ndarray) -> float:
        e = design.evaluate(10.0 ** x[0], 10.0 ** x[1], c, p)
        return math.log(float(e.ts_max)) - math.log(ts_s) if bool(e.admissible) else -_BIG

    res = _minimize(err, x0, method="SLSQP", bounds=list(zip(lo, hi, strict=True)),
                   constraints=[{"type": "ineq", "fun": log_ts}],
                   options={"maxiter": 200, "ftol": 1e-12})
    x = res.x if (log_ts(res.x) >= -1e-6 and err(res.x) <= err(x0)) else x0
    return Design(p, float(10.0 ** x[0]), float(10.0 ** x[1]), float(c), "ts", ts_s)
