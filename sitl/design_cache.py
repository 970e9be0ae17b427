"""A disk cache of the gain designs the scenarios fly (fcu.design.search), so that a warm
``sitl run`` neither runs nor imports the optimiser (scipy.optimize).

One JSON file per design under ``$XDG_CACHE_HOME/so3_attitude/designs/`` (default
``~/.cache/so3_attitude/designs/``), named by a SHA-256 of every input of the design: the
request (``ceiling``, or ``best_for_ts`` and Ts in s), the DesignProblem (inertia bounds,
navigation bounds, the flight mode, deltaR, the reading; its repr, every float exact), the
search grid, and the source of the design code (fcu/design/search.py, bounds.py, lambert.py
and this file) with the numpy and scipy versions. An entry holds the gains (kR N m, kW and c
N m s, floats exact through JSON), the request and its target, and TsMAX (s, for a reader:
the Design recomputes everything from the gains, fcu.design.bounds.evaluate, no scipy); or,
for a request no admissible design meets, the InfeasibleError's message.

A missing, corrupt or foreign entry is recomputed (and rewritten); a cache folder that cannot
be written costs only the speed-up: the design is computed and returned, nothing is raised.
Writes go through a temporary file and a rename, so a reader never sees half an entry.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from fcu.design import bounds, lambert, search
from fcu.design.bounds import DesignProblem
from fcu.design.search import Design, InfeasibleError

#: Bumped when the entry format changes.
FORMAT = 1
KINDS = ("ceiling", "best_for_ts")


def cache_dir() -> Path:
    """The folder of the design entries (``$XDG_CACHE_HOME`` or ~/.cache, then
    so3_attitude/designs)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "so3_attitude" / "designs"


def _version_file(package: str) -> bytes:
    """The text of a package's version.py (found without importing the package), or b''."""
    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        return b""
    try:
        return (Path(spec.origin).parent / "version.py").read_bytes()
    except OSError:
        return b""


@functools.cache
def _code_hash() -> str:
    """SHA-256 of the design code and of the numerical libraries it depends on."""
    h = hashlib.sha256()
    for m in (search, bounds, lambert):
        h.update(Path(m.__file__ or "").read_bytes())
    h.update(Path(__file__).read_bytes())
    h.update(np.__version__.encode())
    h.update(_version_file("scipy"))
    return h.hexdigest()


def inputs(kind: str, p: DesignProblem, ts_s: float | None = None) -> str:
    """Every input of one design request, as one exact string (floats by repr)."""
    if kind not in KINDS:
        raise ValueError(f"design request {kind!r}: expected one of {', '.join(KINDS)}")
    return f"{FORMAT}|{kind}|{ts_s!r}|{p!r}|{search.Grid()!r}|{_code_hash()}"


def key(kind: str, p: DesignProblem, ts_s: float | None = None) -> str:
    """The entry's name: the SHA-256 of its inputs."""
    return hashlib.sha256(inputs(kind, p, ts_s).encode()).hexdigest()


def _compute(kind: str, p: DesignProblem, ts_s: float | None) -> Design:
    if kind == "ceiling":
        return search.ceiling(p)
    assert ts_s is not None
    return search.best_for_ts(p, ts_s)


def _entry(d: Design | None, error: str | None, ins: str) -> dict[str, Any]:
    if d is None:
        return {"inputs": ins, "infeasible": error}
    return {"inputs": ins, "design": {"kR": d.kR, "kW": d.kW, "c": d.c, "request": d.request,
                                      "target": d.target},
            "ts_max_s": d.ts_max if math.isfinite(d.ts_max) else None}


def _positive(x: Any) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0.0


def _read(path: Path, ins: str, p: DesignProblem) -> Design | InfeasibleError | None:
    """The entry at path, or None when it is missing, unreadable, corrupt or not for ins."""
    try:
        e = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    if not isinstance(e, dict) or e.get("inputs") != ins:
        return None
    if isinstance(e.get("infeasible"), str) and e["infeasible"]:
        return InfeasibleError(e["infeasible"])
    d = e.get("design")
    if not isinstance(d, dict) or not all(_positive(d.get(k)) for k in ("kR", "kW", "c")):
        return None
    target = d.get("target")
    if not (isinstance(d.get("request"), str) and (target is None or _positive(target))):
        return None
    return Design(p, d["kR"], d["kW"], d["c"], d["request"], target)


def _write(path: Path, entry: dict[str, Any]) -> None:
    """Write an entry atomically; any OSError is swallowed (the cache is an optimisation)."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".design-", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(entry, f, allow_nan=False)
        os.replace(tmp, path)
        tmp = None
    except (OSError, ValueError):
        pass
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def design(kind: str, p: DesignProblem, ts_s: float | None = None) -> Design:
    """``search.ceiling(p)`` (kind "ceiling") or ``search.best_for_ts(p, ts_s)`` (kind
    "best_for_ts", Ts in s), from the cache when it holds the entry, else computed and
    stored. Raises InfeasibleError as the search does (cached too)."""
    ins = inputs(kind, p, ts_s)
    path = cache_dir() / f"{hashlib.sha256(ins.encode()).hexdigest()}.json"
    hit = _read(path, ins, p)
    if isinstance(hit, InfeasibleError):
        raise hit
    if hit is not None:
        return hit
    try:
        d = _compute(kind, p, ts_s)
    except InfeasibleError as exc:
        _write(path, _entry(None, str(exc), ins))
        raise
    _write(path, _entry(d, None, ins))
    return d
