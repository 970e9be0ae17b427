"""Whole processes: ``sitl run stabilize --duration 60`` and the fcu's start-up, wall time.

    .venv/bin/python benchmarks/bench_whole.py [--rounds 5] [--duration 60] [--json]
                                               [--skip-cold] [--baseline DIR]

Each figure is a fresh process, timed from spawn to exit (``sitl run ... --quiet``) or to the
first datagram the fcu sends to its ground station (``fcu --udp ... --no-param-store --gcs``:
its first HEARTBEAT). Variants are interleaved round by round (the machine is shared: best
and median of ``--rounds``):

- ``sitl run`` on the compiled kernel (``--runner kernel``) and on the reference loop
  (``--runner reference``), with a warm design cache (sitl.design_cache, ``XDG_CACHE_HOME``)
  and a cold one (an empty cache folder per run: the gain search runs, scipy.optimize
  imported); numba's cache warm (``NUMBA_CACHE_DIR`` as the user's);
- once, the kernel run with an empty numba cache as well (``--skip-cold`` leaves it out: it
  compiles the kernels, 10+ s);
- ``--baseline DIR``: the same command from another checkout's virtualenv (DIR/.venv/bin/sitl,
  say the main branch before this change), interleaved with the others;
- phases of one warm kernel run in one process (imports, numba's import and first dispatch,
  the kernel, the compiled replay, finish_run), to show where the time goes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SITL = str(Path(PY).with_name("sitl"))
NUMBA_DEFAULT = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
    os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
    "so3_attitude", "numba")
ENV = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=NUMBA_DEFAULT)

_PHASES = r"""
import json, sys, time
t0 = time.perf_counter()
from fcu.vehicle import thesis_vehicle
from sitl import cli, kernel_run, scenarios
t1 = time.perf_counter()
spec = scenarios.get("stabilize").plan(scenarios.Options(vehicle=thesis_vehicle(),
                                                         duration_s=DURATION)).specs[0]
t2 = time.perf_counter()
from sitl.campaign import batch
batch.kernels()
from sitl.kernels import ticks
t3 = time.perf_counter()
ticks.ready()
t3b = time.perf_counter()
_, hist = batch.fly_one(spec)
t4 = time.perf_counter()
_, hist = batch.fly_one(spec)
t5 = time.perf_counter()
flight = kernel_run.replay_compiled(spec, hist)
t6 = time.perf_counter()
from sitl.runner import finish_run
res = finish_run(spec, *flight)
t7 = time.perf_counter()
import contextlib, io
from sitl.scenarios import ScenarioResult
with contextlib.redirect_stdout(io.StringIO()):
    cli._print_table(ScenarioResult("stabilize", [res], ["stabilize"]))
t8 = time.perf_counter()
print(json.dumps({"import sitl.cli and the scenarios": t1 - t0, "plan (design cache)": t2 - t1,
                  "import numba + the kernels": t3 - t2,
                  "numba's first dispatch (ticks.ready: its target)": t3b - t3,
                  "first fly_one (loading the kernel + the flight)": t4 - t3b,
                  "fly_one again (the flight alone)": t5 - t4,
                  "compiled replay (first call)": t6 - t5, "finish_run": t7 - t6,
                  "the table (rich)": t8 - t7,
                  "scipy.linalg imported (1: yes)": float("scipy.linalg" in sys.modules)}))
"""


CPU: dict[str, list[float]] = {}  # per variant: the child's user + system CPU time, s


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _sitl(exe: str, runner: str | None, duration: float, env: dict[str, str],
          name: str = "") -> float:
    cmd = [exe, "run", "stabilize", "--duration", f"{duration:g}", "--quiet"]
    if runner is not None:
        cmd += ["--runner", runner]
    c0 = _children_cpu()
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True, check=False, timeout=600)
    dt = time.perf_counter() - t0
    CPU.setdefault(name, []).append(_children_cpu() - c0)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()}")
    return dt


def _fcu_start(env: dict[str, str]) -> float:
    """Spawn to the first datagram at the ground-station address, s."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        gcs.bind(("127.0.0.1", 0))
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        probe.close()
        gcs.settimeout(30.0)
        t0 = time.perf_counter()
        proc = subprocess.Popen([PY, "-m", "fcu", "--udp", f"127.0.0.1:{port}",
                                 "--no-param-store", "--gcs",
                                 f"127.0.0.1:{gcs.getsockname()[1]}"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                stdin=subprocess.DEVNULL)
        try:
            gcs.recvfrom(2048)
            return time.perf_counter() - t0
        finally:
            proc.terminate()
            proc.wait(timeout=15)


def _row(name: str, xs: list[float]) -> dict[str, Any]:
    cpu = CPU.get(name)
    return {"what": name, "n": len(xs), "best_s": min(xs), "median_s": statistics.median(xs),
            "cpu_best_s": min(cpu) if cpu else None}


KW, RW = "sitl run, kernel, design cache warm", "sitl run, reference, design cache warm"
KC, RC = "sitl run, kernel, design cache cold", "sitl run, reference, design cache cold"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-cold", action="store_true")
    ap.add_argument("--baseline", metavar="DIR", help="another checkout with its .venv")
    args = ap.parse_args(argv)
    warm_cache = tempfile.mkdtemp(prefix="bench-whole-cache-")
    warm = ENV | {"XDG_CACHE_HOME": warm_cache}
    _sitl(SITL, "kernel", 0.1, warm)  # fills the design cache (and numba's, if cold)
    variants: dict[str, Any] = {
        KW: lambda: _sitl(SITL, "kernel", args.duration, warm, KW),
        RW: lambda: _sitl(SITL, "reference", args.duration, warm, RW),
        KC: lambda: _sitl(SITL, "kernel", args.duration, ENV | {
            "XDG_CACHE_HOME": tempfile.mkdtemp(prefix="bench-whole-cold-")}, KC),
        RC: lambda: _sitl(SITL, "reference", args.duration, ENV | {
            "XDG_CACHE_HOME": tempfile.mkdtemp(prefix="bench-whole-cold-")}, RC),
        "fcu start-up (spawn to first HEARTBEAT)": lambda: _fcu_start(warm),
    }
    if args.baseline:
        base = Path(args.baseline).resolve()
        benv = dict(os.environ, PYTHONPATH=str(base))
        bname = f"sitl run, baseline {base.name}"
        variants[bname] = lambda: _sitl(str(base / ".venv" / "bin" / "sitl"), None,
                                        args.duration, benv, bname)
    times: dict[str, list[float]] = {k: [] for k in variants}
    load0 = os.getloadavg()
    for _ in range(args.rounds):
        for name, fn in variants.items():
            times[name].append(fn())
    rows = [_row(k, v) for k, v in times.items()]
    if not args.skip_cold:
        cold = ENV | {"XDG_CACHE_HOME": warm_cache,
                      "NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="bench-whole-numba-")}
        name = "sitl run, kernel, numba cache cold (compiles)"
        rows.append(_row(name, [_sitl(SITL, "kernel", args.duration, cold, name)]))
    ph = subprocess.run([PY, "-c", _PHASES.replace("DURATION", repr(args.duration))],
                        env=warm, capture_output=True, text=True, check=True, timeout=600)
    phases = json.loads(ph.stdout.splitlines()[-1])
    out = {"rows": rows, "phases_s": phases, "duration_s": args.duration,
           "load_average_before_after": [load0, os.getloadavg()], "cpus": os.cpu_count()}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"load average before {load0[0]:.2f}, after {os.getloadavg()[0]:.2f}; "
          f"{os.cpu_count()} CPUs; sitl run stabilize --duration {args.duration:g} --quiet")
    print(f"{'what':<50} {'n':>3} {'best s':>7} {'median s':>8} {'CPU best s':>10}")
    for r in rows:
        cpu = "" if r["cpu_best_s"] is None else f"{r['cpu_best_s']:.3f}"
        print(f"{r['what']:<50} {r['n']:>3} {r['best_s']:>7.3f} {r['median_s']:>8.3f} "
              f"{cpu:>10}")
    print("phases of one warm kernel run (one process):")
    for k, v in phases.items():
        print(f"  {k:<56} {v:>8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
