"""``sitl run --nav estimator`` on the compiled kernel against ``--runner reference``.

    .venv/bin/python benchmarks/bench_kernel_run.py [--duration 20] [--repeats 5] [--json]

- whole command: ``sitl run stabilize --duration D --ts-ms 4 --plant-step-ms 1 --nav
  estimator --quiet --json`` as a fresh process, ``--runner kernel`` and ``--runner
  reference`` interleaved, ``repeats`` times each: the summary's ``wall_seconds`` (the run:
  the kernel's flight and the replay, both stands included; not the imports nor numba's
  one-time set-up), D / wall_seconds, the whole process's wall time and its CPU time
  (user + system); the two summaries compared (equal but for the wall times and
  ``runner``);
- in one process, warm (best of ``repeats``, thread CPU time): the kernel's flight
  (``batch.fly_one``), the compiled replay (``kernel_run.replay_compiled``) and the CPython
  one (``kernel_run.replay``), each on the same history.

The machine may be shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_kernels import _best  # noqa: E402
from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl import kernel_run  # noqa: E402
from sitl import scenarios as sc  # noqa: E402
from sitl.campaign import batch  # noqa: E402


def _command(duration: float, runner: str) -> list[str]:
    return [sys.executable, "-m", "sitl", "run", "stabilize", "--duration", f"{duration:g}",
            "--ts-ms", "4", "--plant-step-ms", "1", "--nav", "estimator", "--quiet", "--json",
            "--runner", runner]


def _process(duration: float, runner: str) -> dict[str, Any]:
    """One ``sitl run`` process: its summary, wall time and CPU time (s)."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run(_command(duration, runner), cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {"summary": json.loads(out), "process_wall_s": wall, "process_cpu_s": cpu}


def _timeless(s: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in s.items() if k not in ("wall_seconds", "runner")}
    out["stand"] = {k: v for k, v in out["stand"].items() if k != "wall_seconds"}
    return out


def _best_cpu(f: Callable[[], Any], repeats: int) -> float:
    """The least thread CPU time (s) of repeats calls of f (bench_kernels' timer)."""
    return _best(f, repeats, time.thread_time)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    load0 = os.getloadavg()
    _process(a.duration, "kernel")  # the kernels compiled and cached before timing
    runs: dict[str, list[dict[str, Any]]] = {"kernel": [], "reference": []}
    for _ in range(a.repeats):
        for r in runs:
            runs[r].append(_process(a.duration, r))
    same = all(_timeless(k["summary"]) == _timeless(r["summary"])
               for k, r in zip(runs["kernel"], runs["reference"], strict=True))
    res: dict[str, Any] = {"duration_s": a.duration, "repeats": a.repeats,
                           "summaries_equal": same}
    for r, rows in runs.items():
        walls = sorted(x["summary"]["wall_seconds"] for x in rows)
        res[r] = {"wall_seconds_best": walls[0], "wall_seconds_median": walls[len(walls) // 2],
                  "x_real_time_best": a.duration / walls[0],
                  "x_real_time_median": a.duration / walls[len(walls) // 2],
                  "process_wall_s_best": min(x["process_wall_s"] for x in rows),
                  "process_cpu_s_best": min(x["process_cpu_s"] for x in rows)}
    spec = sc.get("stabilize").plan(sc.Options(
        vehicle=thesis_vehicle(), duration_s=a.duration, ts_ms=(4.0,), plant_step_ms=1.0,
        nav="estimator")).specs[0]
    _, hist = batch.fly_one(spec)
    kernel_run.replay_compiled(spec, hist)
    res["in_process_cpu_s"] = {
        "fly_one": _best_cpu(lambda: batch.fly_one(spec), a.repeats),
        "replay_compiled": _best_cpu(lambda: kernel_run.replay_compiled(spec, hist),
                                     a.repeats),
        "replay_cpython": _best_cpu(lambda: kernel_run.replay(spec, hist), 2)}
    res["load_average"] = [load0, os.getloadavg()]
    if a.json:
        print(json.dumps(res, indent=2))
        return
    print(f"sitl run stabilize --duration {a.duration:g} --ts-ms 4 --plant-step-ms 1 "
          f"--nav estimator, {a.repeats} processes each, interleaved")
    for r in runs:
        x = res[r]
        print(f"  {r:9s}: wall_seconds best {x['wall_seconds_best']:.3f} s "
              f"({x['x_real_time_best']:.0f}x), median {x['wall_seconds_median']:.3f} s "
              f"({x['x_real_time_median']:.0f}x); whole process best "
              f"{x['process_wall_s_best']:.2f} s wall, {x['process_cpu_s_best']:.2f} s CPU")
    print(f"  summaries equal (wall times and runner aside): {same}")
    c = res["in_process_cpu_s"]
    print(f"  in one process, warm, thread CPU: fly_one {c['fly_one'] * 1e3:.1f} ms, "
          f"replay_compiled {c['replay_compiled'] * 1e3:.1f} ms, replay (CPython) "
          f"{c['replay_cpython'] * 1e3:.0f} ms")
    print(f"  load average before / after: {load0[0]:.2f} / {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
