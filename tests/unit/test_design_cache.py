"""The design cache (sitl.design_cache): a warm entry gives the search's design exactly,
without the optimiser; every input changes the key; a missing, corrupt, foreign or
unwritable entry only costs a recomputation; an infeasible request is cached as such. And the
processes that must not load scipy's optimiser, special functions or linear algebra (nor
numpy.f2py, which scipy.linalg imports) do not: the fcu's flight configuration, and a warm
``sitl run stabilize`` (numba's BLAS probe answered without scipy.linalg, sitl.kernels.start),
which loads no pymavlink either.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from fcu.design import search
from fcu.design.search import InfeasibleError
from fcu.vehicle import thesis_vehicle
from sitl import design_cache
from sitl.scenarios import problem_for
from tests.support import ENV, PY

P = problem_for(thesis_vehicle(), "stable")


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path / "so3_attitude" / "designs"


def _gains(d: search.Design) -> tuple[float, ...]:
    return (d.kR, d.kW, d.c, d.ts_max)


def test_a_warm_entry_is_the_search_s_design(cache: Path) -> None:
    want = search.best_for_ts(P, 0.01)
    cold = design_cache.design("best_for_ts", P, 0.01)
    files = list(cache.glob("*.json"))
    assert len(files) == 1 and files[0].stem == design_cache.key("best_for_ts", P, 0.01)
    warm = design_cache.design("best_for_ts", P, 0.01)
    assert _gains(cold) == _gains(warm) == _gains(want)  # floats exact through JSON
    assert (warm.request, warm.target, warm.problem) == (want.request, want.target, P)
    entry = json.loads(files[0].read_text())
    assert entry["ts_max_s"] == want.ts_max
    assert _gains(design_cache.design("ceiling", P)) == _gains(search.ceiling(P))


def test_every_input_changes_the_key() -> None:
    keys = {design_cache.key("best_for_ts", P, 0.01), design_cache.key("best_for_ts", P, 0.02),
            design_cache.key("ceiling", P),
            design_cache.key("ceiling", problem_for(thesis_vehicle(), "acrobatic")),
            design_cache.key("ceiling", problem_for(thesis_vehicle(), "stable", "corrected")),
            design_cache.key("ceiling", replace(P, lambda_min=0.0151)),
            design_cache.key("ceiling", replace(P, chi_max=P.chi_max * 2.0))}
    assert len(keys) == 7
    assert design_cache.key("ceiling", P) == design_cache.key("ceiling", replace(P))
    with pytest.raises(ValueError, match="design request"):
        design_cache.key("best_for_error", P)


@pytest.mark.parametrize("bad", [b"", b"\xff\xfe not utf-8", b"{not json", b"[1, 2]",
                                 b'{"inputs": "someone else"}', "kR<0", "no gains"])
def test_a_corrupt_entry_is_recomputed_and_rewritten(cache: Path, bad: bytes | str) -> None:
    want = design_cache.design("best_for_ts", P, 0.01)
    path = cache / f"{design_cache.key('best_for_ts', P, 0.01)}.json"
    good = json.loads(path.read_text())
    if bad == "kR<0":
        good["design"]["kR"] = -1.0
        path.write_text(json.dumps(good))
    elif bad == "no gains":
        del good["design"]
        path.write_text(json.dumps(good))
    else:
        assert isinstance(bad, bytes)
        path.write_bytes(bad)
    again = design_cache.design("best_for_ts", P, 0.01)
    assert _gains(again) == _gains(want)
    assert json.loads(path.read_text())["design"]["kR"] == want.kR


def test_an_unwritable_cache_only_costs_the_speed_up(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "file").write_text("a regular file where the cache folder would go\n")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "file"))
    d = design_cache.design("best_for_ts", P, 0.01)
    assert _gains(d) == _gains(search.best_for_ts(P, 0.01))
    assert (tmp_path / "file").read_text().startswith("a regular file")


def test_an_infeasible_request_is_cached_as_such(cache: Path) -> None:
    fast = problem_for(thesis_vehicle(), "super-acrobatic")
    with pytest.raises(InfeasibleError) as first:
        design_cache.design("best_for_ts", fast, 0.02)
    entry = json.loads((cache / f"{design_cache.key('best_for_ts', fast, 0.02)}.json")
                       .read_text())
    assert entry["infeasible"] == str(first.value)
    with pytest.raises(InfeasibleError, match=str(first.value)[:20]):
        design_cache.design("best_for_ts", fast, 0.02)


_NO_SCIPY = """
import json, sys
{body}
print(json.dumps([m for m in {modules!r} if m in sys.modules]))
"""
_FCU = """
from fcu.flight_config import FlightConfig
from fcu.mavlink import parameters
cfg = FlightConfig.of(parameters.defaults())
assert 0.0 < cfg.ts_max_s < 1.0 and cfg.ts_warning() is None
import fcu.loop  # noqa: F401 - the fcu process's own imports
"""
_SITL = """
import contextlib, io
from sitl import cli
with contextlib.redirect_stdout(io.StringIO()) as out:
    assert cli.main(["run", "stabilize", "--duration", "0.2", "--quiet", "--json"]) == 0
assert json.loads(out.getvalue())["outcome"]
"""


SCIPY = ("scipy.optimize", "scipy.special", "scipy.linalg", "numpy.f2py")


def _loaded(body: str, env: dict[str, str], modules: tuple[str, ...] = SCIPY) -> list[str]:
    """Which of ``modules`` a fresh process running ``body`` has imported."""
    r = subprocess.run([PY, "-c", _NO_SCIPY.format(body=body, modules=modules)],
                       capture_output=True, text=True, env=env, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def test_the_fcu_and_a_warm_sitl_run_load_no_scipy_optimiser_special_or_linalg(
        tmp_path: Path) -> None:
    env = ENV | {"XDG_CACHE_HOME": str(tmp_path)}  # a cold design cache; numba's stays warm
    assert _loaded(_FCU, env) == []
    assert "scipy.optimize" in _loaded(_SITL, env)  # cold: the search runs once
    assert _loaded(_SITL, env) == []  # warm: gains from the cache, TsMAX without scipy
    # nor the MAVLink dialect, which only a run over the link needs (fcu.mavlink.signing_keys)
    assert _loaded(_SITL, env, ("pymavlink",)) == []
