"""``sitl run`` on the compiled kernel (sitl.kernel_run) gives the reference runner's result.

For every kind of run in the kernels' scope (navigation random/bias/none, disturbances
none/constant/random, both laws, several Ts and plant steps, motor lag, a run that diverges,
runs stopped at once by a NaN or a spin above the limit; and ``--nav estimator``: stands,
Ts and plant steps with the IMU period below the step, both laws, disturbances, motor lag,
a fast spin that clips the gyro), ``run_kernel`` and ``sitl.runner.run`` return the same
arrays, bit for bit (same keys, dtypes, shapes and bytes), and the same summary but for the
wall times (the stand info and the estimator's counters and flags included): with the
compiled replay of the controller updates (sitl.kernels.ticks) and with the interpreted one
(any controller side). Then the routing of ``--runner``: auto takes the kernel in scope and
says why not otherwise, ``kernel`` out of scope is one line on stderr and exit 2, and a
replay that disagrees with the kernel's history is an error. And numba's set-up in a fresh
process (sitl.kernels.start) imports no scipy.linalg and leaves numba's BLAS as it was.
"""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from fcu.math.laws import Gains, RobustBounds
from fcu.vehicle import thesis_vehicle
from sitl import cli, kernel_run
from sitl import scenarios as sc
from sitl.campaign import batch
from sitl.disturbance import Disturbance
from sitl.runner import RunError, RunResult, RunSpec, finish_run, run
from tests.support import ENV, PY

pytest.importorskip("numba")

VEH = thesis_vehicle()


def _spec(scenario: str = "stabilize", **kw: Any) -> RunSpec:
    kw.setdefault("duration_s", 1.5)
    return sc.get(scenario).plan(sc.Options(vehicle=VEH, **kw)).specs[0]


def _same(ref: RunResult, ker: RunResult) -> None:
    """Bit-equal arrays, equal summaries (wall time and runner aside), equal outcomes."""
    assert list(ker.arrays) == list(ref.arrays)
    for k, a in ref.arrays.items():
        b = ker.arrays[k]
        assert (b.dtype, b.shape) == (a.dtype, a.shape), k
        assert b.tobytes() == a.tobytes(), k
    assert _timeless(ker.summary) == _timeless(ref.summary)
    assert ker.outcome is ref.outcome
    assert ker.ellipse == ref.ellipse


def _timeless(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary without its wall times (the run's, the stand's) and its runner."""
    out = {k: v for k, v in summary.items() if k not in ("wall_seconds", "runner")}
    if "stand" in out:
        out["stand"] = {k: v for k, v in out["stand"].items() if k != "wall_seconds"}
    return out


def _spin_along_disturbance(spec: RunSpec, dps: float) -> RunSpec:
    b = RobustBounds.for_design(spec.gains, spec.problem)
    d = Disturbance("constant", b.deltaR, spec.seed).at(0)
    n = math.sqrt(sum(x * x for x in d))
    return replace(spec, Omega0=tuple(math.radians(dps) * x / n for x in d))


CASES: dict[str, Any] = {
    "random nav, robust, 10 ms": lambda: _spec(),
    "bias nav, random torque, geometric": lambda: _spec(nav="bias", disturbance="random",
                                                         law="geometric"),
    "no nav, constant torque, 30 ms, 1 ms step": lambda: _spec(
        nav="none", disturbance="constant", ts_ms=(30.0,), plant_step_ms=1.0),
    "Ts 1 ms, 0.25 ms step": lambda: _spec(ts_ms=(1.0,), plant_step_ms=0.25, duration_s=0.5),
    "Ts 4.5 ms not a multiple of the step": lambda: _spec(ts_ms=(4.5,), plant_step_ms=1.0),
    "Ts 100 ms, seed 7, given gains": lambda: _spec(ts_ms=(100.0,), seed=7, duration_s=3.0,
                                                    gains=Gains(0.336, 0.155, 0.0118)),
    "acrobatic design, random torque": lambda: _spec(mode="acrobatic", ts_ms=(4.0,),
                                                     disturbance="random"),
    "motor lag": lambda: replace(_spec(), vehicle=replace(VEH, motor_tau_s=0.02)),
    "diverging (tiny gains)": lambda: _spin_along_disturbance(_spec(
        duration_s=2.0, gains=Gains(1e-4, 1e-4, 1e-7), law="geometric",
        disturbance="constant", nav="none"), 1999.0),
    "NaN from the start": lambda: replace(_spec(), R0=(math.nan,) * 9),
    "spin above the limit at once": lambda: replace(_spec(), Omega0=(math.radians(2500.0),
                                                                     0.0, 0.0)),
    "overflow within the first step": lambda: replace(_spec(), Omega0=(1e200, 0.0, 0.0)),
}


def _est(**kw: Any) -> RunSpec:
    kw.setdefault("stand_s", 0.6)
    return _spec(nav="estimator", **kw)


#: ``--nav estimator`` runs (sitl.runner.EstimatorSide): the stand, the IMU every period
#: (gcd of the 1 ms gyro period and Ts: below the plant step at Ts 4.5 ms / 1 ms or a 2 ms
#: step), the estimator's counters and flags in the summary.
EST_CASES: dict[str, Any] = {
    "estimator, robust, Ts 4 ms, 1 ms step": lambda: _est(ts_ms=(4.0,), plant_step_ms=1.0),
    "estimator, geometric, random torque, 2 ms step": lambda: _est(
        law="geometric", disturbance="random", plant_step_ms=2.0),
    "estimator, Ts 4.5 ms, 0.5 ms step, constant torque, stand 1.3 s": lambda: _est(
        ts_ms=(4.5,), plant_step_ms=0.5, disturbance="constant", stand_s=1.3),
    "estimator, Ts 1 ms, 0.25 ms step, seed 5": lambda: _est(
        ts_ms=(1.0,), plant_step_ms=0.25, duration_s=0.5, seed=5),
    "estimator, Ts 4.5 ms, 1 ms step": lambda: _est(ts_ms=(4.5,), plant_step_ms=1.0),
    "estimator, no stand asked (aligns first), acrobatic": lambda: _est(
        stand_s=0.0, mode="acrobatic", ts_ms=(4.0,)),
    "estimator, motor lag": lambda: replace(_est(), vehicle=replace(VEH, motor_tau_s=0.02)),
    "estimator, fast spin (gyro clipped, accel gated, degraded)": lambda: replace(
        _est(duration_s=0.8), Omega0=(math.radians(1990.0), 0.0, 0.0)),
    "estimator, NaN from the start": lambda: replace(_est(), Omega0=(math.nan, 0.0, 0.0)),
    "estimator, spin above the limit at once": lambda: replace(
        _est(), Omega0=(math.radians(2500.0), 0.0, 0.0)),
}


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("name", sorted(CASES) + sorted(EST_CASES))
def test_the_kernel_run_is_the_reference_run(name: str) -> None:
    spec = (CASES | EST_CASES)[name]()
    assert kernel_run.runner_for(spec) == "kernel"
    assert kernel_run.compiled_replay_fits(spec)
    ref = run(spec)
    _same(ref, kernel_run.run_kernel(spec))  # the compiled replay (sitl.kernels.ticks)
    _, hist = batch.fly_one(spec)  # and the interpreted one, which any side can use
    _same(ref, finish_run(spec, *kernel_run.replay(spec, hist)))


def test_the_cases_cover_the_outcomes() -> None:
    """The matrix above is not all one outcome: it has runs that end early and runs that
    diverge, so the stop handling of the replay is exercised."""
    outs = {n: run(CASES[n]()) for n in ("NaN from the start", "spin above the limit at once",
                                         "diverging (tiny gains)")}
    assert outs["NaN from the start"].outcome.value == "NAN"
    assert outs["spin above the limit at once"].outcome.value == "DIVERGED"
    assert outs["spin above the limit at once"].summary["stop_reason"]
    assert outs["diverging (tiny gains)"].outcome.value == "DIVERGED"


def test_the_estimator_cases_cover_its_summary() -> None:
    """The estimator's counters and flags in the matrix are not all zero / False: the fast
    spin clips the gyro (degraded) and gates the accel, every run learns a bias and
    counts its samples."""
    spin = run(EST_CASES["estimator, fast spin (gyro clipped, accel gated, degraded)"]())
    est = spin.summary["estimator"]
    assert est["degraded"] and est["counters"]["gyro_clipped"] > 0
    assert est["counters"]["accel_gated"] > 0 and est["counters"]["samples"] > 0
    calm = run(EST_CASES["estimator, robust, Ts 4 ms, 1 ms step"]())
    assert not calm.summary["estimator"]["degraded"]
    assert calm.summary["stand"]["align_s"] == 0.5
    assert all(calm.summary["estimator"]["bias_dps"])
    assert run(EST_CASES["estimator, NaN from the start"]()).outcome.value == "NAN"


def test_auto_routes_out_of_scope_runs_to_the_reference_and_says_why() -> None:
    stick = _spec("stick")
    assert kernel_run.runner_for(stick, "auto") == "reference: 6 DOF / altitude hold"
    assert kernel_run.runner_for(_spec("flip"), "auto") == "reference: a time-varying reference"
    assert kernel_run.runner_for(_spec(), "reference") == "reference: --runner reference"
    with pytest.raises(RunError, match="--runner kernel: the compiled kernel does not fly"):
        kernel_run.runner_for(stick, "kernel")
    res = kernel_run.fly(_spec(duration_s=0.2), None, kernel_run.runner_for(_spec(), "auto"))
    assert res.summary["runner"] == "kernel"


@pytest.mark.parametrize("how", ["replay", "replay_compiled"])
@pytest.mark.parametrize("nav", ["random", "estimator"])
def test_a_replay_that_disagrees_with_the_kernel_is_an_error(how: str, nav: str) -> None:
    replay = getattr(kernel_run, how)
    spec = _spec(duration_s=0.3, nav=nav, stand_s=0.6)
    _, hist = batch.fly_one(spec)
    with pytest.raises(kernel_run.KernelReplayError):
        replay(spec, hist[:-7])  # as if the kernel had stopped between updates
    with pytest.raises(kernel_run.KernelReplayError):
        replay(spec, hist[:-20])  # ... or at an update where the state is fine
    with pytest.raises(kernel_run.KernelReplayError):
        replay(spec, hist[:1])  # a one-sample history for a run that flies on
    stopped = replace(spec, Omega0=(math.nan, 0.0, 0.0))
    hist[0, 4] = math.nan  # a full history that the reference loop stops at once
    with pytest.raises(kernel_run.KernelReplayError):
        replay(stopped, hist)


def test_the_compiled_replay_is_for_the_navigation_model_and_the_estimator() -> None:
    assert kernel_run.compiled_replay_fits(_spec(nav="estimator", stand_s=0.0))
    assert not kernel_run.compiled_replay_fits(_spec(nav="estimator", imu=True))
    assert not kernel_run.compiled_replay_fits(_spec("flip"))
    with pytest.raises(RunError, match="compiled replay"):
        kernel_run.replay_compiled(_spec("stick"), np.zeros((1, 7)))


def test_sitl_run_reports_its_runner(capsys: pytest.CaptureFixture[str]) -> None:
    base = ["run", "stabilize", "--duration", "0.3", "--quiet", "--json"]
    assert cli.main(base) == 0
    kern = json.loads(capsys.readouterr().out)
    assert kern["runner"] == "kernel"
    assert cli.main([*base, "--runner", "reference"]) == 0
    ref = json.loads(capsys.readouterr().out)
    assert ref["runner"] == "reference: --runner reference"
    drop = ("wall_seconds", "runner")
    assert {k: v for k, v in kern.items() if k not in drop} == \
        {k: v for k, v in ref.items() if k not in drop}
    assert cli.main(["run", "stick", "--duration", "0.3", "--quiet", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["runner"] == "reference: 6 DOF / altitude hold"


@pytest.mark.parametrize("args", [["ts-sweep", "--ts-ms", "1,10,75"],
                                  ["random-gains", "--random-gains", "2", "--disturbance",
                                   "random"]])
def test_multi_run_scenarios_agree_on_both_runners(args: list[str],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    drop = ("wall_seconds", "runner")
    out = {}
    for r in ("auto", "reference"):
        assert cli.main(["run", *args, "--duration", "0.4", "--quiet", "--json",
                         "--runner", r]) == 0
        out[r] = json.loads(capsys.readouterr().out)
    assert {run["runner"] for run in out["auto"]["runs"]} == {"kernel"}
    for a, b in zip(out["auto"]["runs"], out["reference"]["runs"], strict=True):
        assert {k: v for k, v in a.items() if k not in drop} == \
            {k: v for k, v in b.items() if k not in drop}


def test_runner_kernel_out_of_scope_is_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["run", "stick", "--duration", "0.3", "--quiet", "--runner", "kernel"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("sitl: error: --runner kernel:")
    assert cli.main(["run", "stabilize", "--runner", "kernel", "--udp", "127.0.0.1:9"]) == 2
    assert "--runner kernel is for in-process runs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "stabilize", "--runner", "fast"])
    assert exc.value.code == 2


def test_npz_outputs_are_the_same_on_both_runners(tmp_path: Any) -> None:
    for r in ("kernel", "reference"):
        assert cli.main(["run", "stabilize", "--duration", "0.3", "--quiet", "--runner", r,
                         "--out", str(tmp_path / f"{r}.npz")]) == 0
    a, b = np.load(tmp_path / "kernel.npz"), np.load(tmp_path / "reference.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        if k != "summary_json":
            assert a[k].tobytes() == b[k].tobytes(), k


_SET_UP = """
import json, sys
import numba
import numpy as np
from sitl.kernels import start, ticks
ticks.ready()
from numba.np import arraymath
out = {"linalg": "scipy.linalg" in sys.modules, "f2py": "numpy.f2py" in sys.modules,
       "have_blas": arraymath._HAVE_BLAS, "installed": start.blas_installed()}

@numba.njit
def dot(a, b):
    return np.dot(a, b)

out["dot"] = float(dot(np.arange(4.0), np.arange(4.0)))
out["linalg_after_dot"] = start.BLAS_MODULE in sys.modules
print(json.dumps(out))
"""
_NUMBA_OWN = """
import numba
from numba.np import arraymath
print(int(arraymath._HAVE_BLAS))
"""


def _child(code: str) -> str:
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True, env=ENV, timeout=300,
                       check=False)
    assert r.returncode == 0, r.stderr
    return r.stdout.splitlines()[-1]


def test_numba_s_set_up_loads_no_scipy_linalg_and_keeps_its_blas() -> None:
    """sitl.kernels.ticks.ready (sitl.kernels.start.first_dispatch) in a fresh process:
    numba's target set up without importing scipy.linalg (nor numpy.f2py), its BLAS flag
    what numba's own probe sets, and BLAS still there when compiled code asks for it."""
    out = json.loads(_child(_SET_UP))
    assert not out["linalg"] and not out["f2py"]
    assert out["have_blas"] is out["installed"] is bool(int(_child(_NUMBA_OWN))) is True
    assert out["dot"] == 14.0 and out["linalg_after_dot"]
