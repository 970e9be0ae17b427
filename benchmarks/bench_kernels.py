"""The compiled kernels (sitl.kernels.compiled) against the interpreted runner, in one run.

    .venv/bin/python benchmarks/bench_kernels.py [--duration 5] [--quick] [--json]
                                                 [--skip-dask] [--skip-cold] [--before REV]

Closed loop as benchmarks/bench_sitl.py: the thesis vehicle, 1 kHz plant (RK4, 1 ms step),
Ts = 4 ms, robust law (4.13), zero-mean random navigation errors, estimator off; stabilize
cases (random axes, 0-170 deg, 0-200 deg/s) of ``--duration`` s. Tables:

- compile: the kernels' first compile (a fresh numba cache, in a subprocess) and a warm start
  (import + cache load, in a subprocess);
- lanes: vehicle-seconds per wall second of the batched kernel at 16 ... 1024 lanes on one
  thread and on every core, beside the reference runner (sitl.runner.run) on the same cases,
  and estimator lanes (``--nav estimator``: sitl.imu's IMU, the stand and the estimator;
  benchmarks/bench_sitl_estimator.py has more);
- single vehicle: the single-vehicle kernel's real-time factor;
- campaign: ``execute`` with the kernels on the serial backend (every core), a process pool,
  a dask LocalCluster, and the reference runner, the same cases (tables checked equal);
- processes: whole-process wall times (``sitl run stabilize --duration 60``, a small
  ``tools/campaign run``, warm cache);
- fcu tick: ``AttitudeController.tick`` now, beside the code before the kernels (HEAD's
  fcu/math/laws.py, mixer.py, controller.py loaded from git under other names);
- before/after (``--before REV``): the kernels of this tree and of git revision REV (its
  files exported to a temporary directory) on the same 128 cases, one thread, thread CPU time
  per vehicle-step, best of 5 in each of 3 processes per tree, the trees' processes taking
  turns (other sessions' load hits both alike), navigation lanes and estimator lanes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
import timeit
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl.campaign import batch as cb  # noqa: E402
from sitl.campaign import cases as cc  # noqa: E402
from sitl.campaign.schema import DesignChoice  # noqa: E402
from sitl.runner import run  # noqa: E402

VEH = thesis_vehicle()
PY = sys.executable
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def _specs(n: int, duration_s: float, seed: int = 0) -> list[Any]:
    info = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371,
                                         "bench"), VEH)
    rng = random.Random(f"bench-kernels:{seed}")
    out = []
    for j in range(n):
        rv, om = cc._axes_ic(rng.uniform(0.0, 170.0), rng.uniform(0.0, 200.0), rng)
        out.append(cc.Case(info, 4000, "random-axes", rv, om, "random", j, "none", "robust",
                           round(duration_s * 1e6), 1000, 0.2, cc.vehicle_id(VEH)).spec(VEH))
    return out


def _best(f: Any, repeat: int, clock: Any = time.perf_counter) -> float:
    """The least time (s, by clock) of repeat calls of f."""
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        f()
        best = min(best, clock() - t0)
    return best


def compile_times() -> dict[str, float]:
    code = ("import time; t0 = time.perf_counter(); from sitl.campaign import batch as cb; "
            "kc = cb.kernels(); t1 = time.perf_counter(); "
            "import benchmarks.bench_kernels as b; s = b._specs(2, 0.05); "
            "t2 = time.perf_counter(); cb.fly_one(s[0]); t3 = time.perf_counter(); "
            "cb.run_batch(s); t4 = time.perf_counter(); "
            "r = cb.row_of_result(b.run(s[0])); t5 = time.perf_counter(); "
            "from dataclasses import replace; "
            "cb.run_batch([replace(x, nav='estimator') for x in s]); t6 = time.perf_counter(); "
            "print(t1 - t0, t3 - t2, t4 - t3, t5 - t4, t6 - t5)")
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        for label, env in (("cold", ENV | {"NUMBA_CACHE_DIR": d}),
                           ("warm", ENV | {"NUMBA_CACHE_DIR": d})):
            t0 = time.perf_counter()
            r = subprocess.run([PY, "-c", code], env=env, capture_output=True, text=True,
                               check=True, cwd=ROOT)
            wall = time.perf_counter() - t0
            imp, one, lanes, hist, est = (float(x) for x in r.stdout.split())
            out.update({f"{label}_import_s": imp, f"{label}_single_s": one,
                        f"{label}_lanes_s": lanes, f"{label}_history_s": hist,
                        f"{label}_estimator_lanes_s": est, f"{label}_process_s": wall})
    return out


def lanes(duration_s: float, sizes: list[int], ref_n: int) -> list[dict[str, Any]]:
    kc = cb.kernels()
    rows = []
    cb.run_batch(_specs(2, 0.01))  # load the cache
    specs_ref = _specs(ref_n, duration_s)
    t_ref = _best(lambda: [run(sp) for sp in specs_ref], 1)
    rows.append({"what": f"reference runner (sitl.runner.run), {ref_n} cases",
                 "veh_s_per_s": ref_n * duration_s / t_ref})
    import numba
    ncores = numba.config.NUMBA_NUM_THREADS
    for n in sizes:
        specs = _specs(n, duration_s)
        inp_t = _best(lambda specs=specs: cb._inputs(specs), 1)
        for th in (1, ncores):
            t = _best(lambda specs=specs, th=th: cb.run_batch(specs, threads=th), 5)
            rows.append({"what": f"kernels, {n} lanes, {th} thread(s)", "lanes": n,
                         "threads": th, "veh_s_per_s": n * duration_s / t,
                         "setup_share": inp_t / t,
                         "ns_per_vehicle_step": t / (n * duration_s * 1000) * 1e9 * th})
    # estimator lanes (--nav estimator, sitl.kernels.estimator_blocks; the stand included:
    # these specs' stand_us is 0, the estimator's own alignment time), the largest batch
    n = sizes[-1]
    specs = [replace(sp, nav="estimator") for sp in _specs(n, duration_s)]
    # both paths loaded before timing (the parallel one has its own compiled function and
    # starts the threading layer)
    cb.run_batch(specs[:4], threads=1)
    cb.run_batch(specs[:4], threads=ncores)
    for th in (1, ncores):
        t = _best(lambda specs=specs, th=th: cb.run_batch(specs, threads=th), 3)
        rows.append({"what": f"kernels, estimator lanes (1 kHz IMU), {n} lanes, {th} thread(s)",
                     "lanes": n, "threads": th, "veh_s_per_s": n * duration_s / t,
                     "ns_per_vehicle_step": t / (n * duration_s * 1000) * 1e9 * th})
    kc.set_threads(ncores)
    rows.append({"what": "load average at the end (1 min)", "load": os.getloadavg()[0]})
    return rows


def single(duration_s: float) -> dict[str, float]:
    sp = _specs(1, duration_s)[0]
    cb.fly_one(sp)
    t = _best(lambda: cb.fly_one(sp), 3)
    t_ref = _best(lambda: run(sp), 1)
    return {"kernel_x_real_time": duration_s / t, "reference_x_real_time": duration_s / t_ref,
            "kernel_s": t}


def campaign(duration_s: float, n: int, dask: bool) -> list[dict[str, Any]]:
    from sitl.campaign import execute as cx

    info = cc.DesignInfo.of(DesignChoice("stable", "stable", 0.06243, 0.03433, 0.006371,
                                         "bench"), VEH)
    rng = random.Random("bench-campaign")
    cases = []
    for j in range(n):
        rv, om = cc._axes_ic(rng.uniform(0.0, 170.0), rng.uniform(0.0, 200.0), rng)
        cases.append(cc.Case(info, 4000, "random-axes", rv, om, "random", j, "none", "robust",
                             round(duration_s * 1e6), 1000, 0.2, cc.vehicle_id(VEH)))
    out = []
    tables = {}

    def timed(label: str, ex: Any, runner: str) -> None:
        rows: dict[str, Any] = {}
        work = cx.chunks(cases, runner, ex.n_workers())
        t0 = time.perf_counter()
        for chunk in ex.map(VEH, work, runner):
            rows.update(dict(chunk))
        t = time.perf_counter() - t0
        tables[label] = rows
        out.append({"what": label, "veh_s_per_s": n * duration_s / t, "wall_s": t})

    timed("kernels, serial backend (every core)", cx.Executor("serial"), "auto")
    timed("kernels, 2 local processes", cx.Executor("processes", 2), "auto")
    if dask:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            dask = False
    if dask:
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        try:
            addr = cluster.scheduler_address
            with Client(addr) as c:  # warm the workers' kernels
                c.run(lambda: __import__("sitl.kernels.compiled"))
            timed("kernels, dask LocalCluster (2 workers)", cx.Executor("dask", 2, addr), "auto")
        finally:
            cluster.close()
    few = cases[: max(2, n // 16)]
    t0 = time.perf_counter()
    ref_rows = dict(cx.run_chunk(VEH, few, "reference"))
    t = time.perf_counter() - t0
    out.append({"what": f"reference runner, serial ({len(few)} cases)",
                "veh_s_per_s": len(few) * duration_s / t, "wall_s": t})
    first = next(iter(tables.values()))
    same = all(tab == first for tab in tables.values())
    same_ref = all(first[k] == v for k, v in ref_rows.items())
    out.append({"what": "tables equal (backends; reference rows)", "equal": same and same_ref})
    return out


def processes() -> dict[str, float]:
    out = {}
    cmd = [PY, "-m", "sitl", "run", "stabilize", "--duration", "60", "--quiet"]
    subprocess.run(cmd, env=ENV, capture_output=True, check=False, cwd=ROOT)
    t = _best(lambda: subprocess.run(cmd, env=ENV, capture_output=True, check=True, cwd=ROOT),
              2)
    out["sitl_run_stabilize_60s_s"] = t
    with tempfile.TemporaryDirectory() as d:
        y = Path(d) / "c.yaml"
        y.write_text("name: bench\nduration_s: 5\nplant_step_ms: 1.0\ndesigns:\n"
                     "  - {mode: stable, gains: {kR: 0.06243, kW: 0.03433, c: 0.006371}}\n"
                     "ts_ms: [4]\ninitial: [thesis]\nnoise: [random]\n"
                     "seeds: {min: 1, max: 64}\n")
        cmd = [PY, str(ROOT / "tools" / "campaign"), "run", str(y), "--out", str(Path(d) / "o"),
               "--backend", "serial", "--quiet"]
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=ENV, capture_output=True, text=True, check=False, cwd=ROOT)
        out["campaign_run_64x5s_serial_s"] = time.perf_counter() - t0
        if r.returncode != 0:
            out["campaign_error"] = r.stderr.strip().splitlines()[-1:]  # type: ignore[assignment]
    return out


def fcu_tick() -> dict[str, float]:
    from fcu.math.controller import AttitudeController
    from fcu.math.laws import Command, Gains, RobustBounds, RobustLaw
    from fcu.math.mixer import QuadXMixer
    from fcu.math.so3 import rodrigues

    J = (0.0123, 0.0, 0.0, 0.0, 0.0123, 0.0, 0.0, 0.0, 0.0224)
    g, b = Gains(0.06243, 0.03433, 0.006371), RobustBounds(0.001, 0.002, 0.5)
    R, W, cmd = rodrigues((0.3, 0.1, -0.2)), (0.1, -0.05, 0.2), Command()
    out = {}
    ctl = AttitudeController(RobustLaw(g, J, b), QuadXMixer(0.17, 0.016, 8.0))
    n = 20000
    out["tick_us_now"] = min(timeit.repeat(lambda: ctl.tick(R, W, cmd, 12.0), number=n,
                                           repeat=5)) / n * 1e6
    with tempfile.TemporaryDirectory() as d:
        for name in ("laws", "mixer", "controller"):
            src = subprocess.run(["git", "show", f"HEAD:fcu/math/{name}.py"], cwd=ROOT,
                                 capture_output=True, text=True, check=True).stdout
            src = src.replace("from fcu.math.laws", "from old_laws").replace(
                "from fcu.math.mixer", "from old_mixer")
            (Path(d) / f"old_{name}.py").write_text(src)
        sys.path.insert(0, d)
        import old_controller
        import old_laws
        import old_mixer
        sys.path.remove(d)
        octl = old_controller.AttitudeController(
            old_laws.RobustLaw(old_laws.Gains(*vars(g).values()), J,
                               old_laws.RobustBounds(0.001, 0.002, 0.5)),
            old_mixer.QuadXMixer(0.17, 0.016, 8.0))
        ocmd = old_laws.Command()
        assert octl.tick(R, W, ocmd, 12.0).controls == ctl.tick(R, W, cmd, 12.0).controls
        out["tick_us_before"] = min(timeit.repeat(lambda: octl.tick(R, W, ocmd, 12.0),
                                                  number=n, repeat=5)) / n * 1e6
    return out


_AB = """
import importlib.util, inspect, sys, time
from dataclasses import replace
import numpy as np
import benchmarks.bench_kernels as b
from sitl.campaign import batch as cb
n, est = 128, sys.argv[1] == "est"
specs = b._specs(n, 5.0)
kc = cb.kernels()
params = inspect.signature(kc.fly_serial.py_func).parameters
new = "est_out" in params  # --nav estimator lanes
pre = (np.arange(n, dtype=np.int64),) if "lanes" in params else ()  # lane indices first
kb = None  # the navigation lanes' blocks (sitl.kernels.blocks), where the tree has them
if not est and importlib.util.find_spec("sitl.kernels.blocks") is not None:
    from sitl.kernels import blocks as kb
keb = None  # the estimator lanes' blocks (sitl.kernels.estimator_blocks), likewise
if est and importlib.util.find_spec("sitl.kernels.estimator_blocks") is not None:
    from sitl.kernels import estimator_blocks as keb
imu = None
if est and new:
    specs = [replace(sp, nav="estimator") for sp in specs]
elif est:  # a revision with the simple-IMU lanes (batch.LaneImu)
    imu = cb.LaneImu(gyro_noise=0.003, accel_noise=0.05, gyro_bias=(0.01, -0.005, 0.002),
                     accel_bias=(0.05, 0.0, -0.02))
kw = {} if imu is None else {"imu": imu}
cb.run_batch(specs[:2], threads=1, **kw)
inp = cb._inputs(specs, **kw)


def extra(fn):  # the estimation outputs fn takes: statistics (est_stats) or rows (est_out)
    ps = inspect.signature(fn.py_func).parameters
    if "est_stats" in ps:
        return (np.full((n, kc.NEST), np.nan),)
    if "est_out" in ps:
        return (inp["est_out"] if "est_out" in inp else cb.est_rows(inp),)
    return ()


best = 1e9
for _ in range(5):
    out_f = np.zeros((n, kc.NO))
    out_i = np.zeros((n, 3 if new else 2), dtype=np.int64)
    t0 = time.thread_time()
    if kb is not None:
        kb.fly_blocks_serial(pre[0], kb.block_size(n, 1), inp["args"][:kb.N_ARGS], out_f, out_i)
    elif keb is not None:
        keb.fly_est_blocks_serial(pre[0], keb.block_size(n, 1), inp["args"], out_f, out_i,
                                  *extra(keb.fly_est_blocks_serial))
    else:
        kc.fly_serial(*pre, *inp["args"], out_f, out_i, np.zeros((1, 7)), False,
                      *extra(kc.fly_serial))
    best = min(best, time.thread_time() - t0)
print(best / (n * 5000) * 1e9)
"""


def before_after(rev: str, rounds: int = 3) -> list[dict[str, Any]]:
    """ns per vehicle-step (one thread, thread CPU time) of this tree's kernels and REV's."""
    out = []
    with tempfile.TemporaryDirectory() as d:
        tar = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", d], input=tar.stdout, check=True)
        trees = {"this tree": ROOT, rev: Path(d)}
        for mode in ("nav", "est"):
            best = dict.fromkeys(trees, float("inf"))
            for _ in range(rounds):
                for label, root in trees.items():
                    r = subprocess.run([PY, "-c", _AB, mode], env=ENV | {"PYTHONPATH": str(root)},
                                       cwd=root, capture_output=True, text=True, check=True)
                    best[label] = min(best[label], float(r.stdout.split()[-1]))
            for label, ns in best.items():
                out.append({"what": f"{label}, {'estimator' if mode == 'est' else 'navigation'}"
                            " lanes, 128 x 5 s, 1 thread", "ns_per_vehicle_step": ns,
                            "veh_s_per_s_cpu": 1e6 / ns})
    out.append({"what": "load average at the end (1 min)", "load": os.getloadavg()[0]})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--before", metavar="REV", help="also time REV's kernels, interleaved")
    a = ap.parse_args()
    sizes = [16, 64] if a.quick else [16, 64, 256, 1024]
    res: dict[str, Any] = {"machine": platform.platform(), "cpus": os.cpu_count(),
                           "load_before": os.getloadavg()[0]}
    if not a.skip_cold:
        res["compile"] = compile_times()
    res["fcu_tick"] = fcu_tick()
    res["single"] = single(a.duration if not a.quick else 2.0)
    res["lanes"] = lanes(a.duration, sizes, 4 if a.quick else 8)
    res["campaign"] = campaign(a.duration, 64 if a.quick else 256, not a.skip_dask)
    res["processes"] = processes()
    if a.before:
        res["before_after"] = before_after(a.before)
    res["load_after"] = os.getloadavg()[0]
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    for k, v in res.items():
        if isinstance(v, list):
            print(f"\n## {k}")
            for row in v:
                print("  " + ", ".join(f"{kk}={vv:.4g}" if isinstance(vv, float) else
                                       f"{kk}={vv}" for kk, vv in row.items()))
        elif isinstance(v, dict):
            print(f"\n## {k}")
            for kk, vv in v.items():
                print(f"  {kk}: {vv:.4g}" if isinstance(vv, float) else f"  {kk}: {vv}")
        else:
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
