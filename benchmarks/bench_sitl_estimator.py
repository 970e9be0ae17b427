"""``--nav estimator`` in the compiled kernels against the CPython reference runner, and the
per-sample cost of the CPython IMU and estimator, now and in an earlier revision.

    .venv/bin/python benchmarks/bench_sitl_estimator.py [--duration 20] [--lanes 64,256]
                                                        [--before main] [--quick] [--json]

- single vehicle: ``batch.fly_one`` on the spec of ``sitl run stabilize --duration D --ts-ms 4
  --plant-step-ms 1 --nav estimator`` (1 kHz IMU, Ts 4 ms, the 2 s stand): D / wall time
  (the stand is flown, and paid for, but not counted), best of 5; the reference runner
  (sitl.runner.run) on the same spec, best of 2;
- lanes: ``batch.run_batch`` of N stabilize cases (bench_kernels': random axes, 0-170 deg,
  0-200 deg/s), nav estimator, 5 s each after the campaign's 2 s stand, on 1 thread and on
  every core numba may use: vehicle-seconds (flight, stand not counted) per wall second, per
  thread, and (1 thread) per second of the thread's CPU time;
- per sample: ``Imu.sample`` at 1 kHz on a hovering vehicle (vibration on) and
  ``AttitudeEstimator.update`` on those samples (mag every tenth), in this tree and in the
  ``--before`` revision's sitl/imu.py and fcu/math/estimator.py (``git show``, loaded under
  other names), interleaved in this process, best of 7 in thread CPU time.

The machine may be shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import types
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_kernels import _best  # noqa: E402
from fcu.math.so3 import rodrigues  # noqa: E402
from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl import estimation  # noqa: E402
from sitl.campaign import batch as cb  # noqa: E402
from sitl.plant import Plant, PlantConfig  # noqa: E402
from sitl.runner import run  # noqa: E402
from sitl.scenarios import Options, get  # noqa: E402

VEH = thesis_vehicle()


def single(duration_s: float) -> dict[str, Any]:
    """The single-vehicle kernel and the reference runner on ``sitl run stabilize``'s spec."""
    opts = Options(vehicle=VEH, nav="estimator", duration_s=duration_s, ts_ms=(4.0,),
                   plant_step_ms=1.0)
    spec = get("stabilize").plan(opts).specs[0]
    cb.fly_one(spec)  # compile / load the cache
    t = _best(lambda: cb.fly_one(spec), 5)
    t_cpu = _best(lambda: cb.fly_one(spec), 5, time.thread_time)
    t_ref = _best(lambda: run(spec), 2)
    return {"duration_s": duration_s, "stand_s": spec.stand_us / 1e6,
            "kernel_x_real_time": duration_s / t, "kernel_x_real_time_cpu": duration_s / t_cpu,
            "kernel_s": t, "reference_x_real_time": duration_s / t_ref, "reference_s": t_ref}


def _specs(n: int, duration_s: float) -> list[Any]:
    """bench_kernels' stabilize cases, flown on the estimator after the campaign's stand."""
    from benchmarks import bench_kernels

    return [replace(sp, nav="estimator", stand_us=round(estimation.STAND_S * 1e6))
            for sp in bench_kernels._specs(n, duration_s)]


def lanes(sizes: list[int], duration_s: float) -> list[dict[str, Any]]:
    """Estimator lanes per thread and on every core."""
    import numba

    kc = cb.kernels()
    ncores = numba.config.NUMBA_NUM_THREADS
    cb.run_batch(_specs(2, 0.01))
    rows = []
    for n in sizes:
        specs = _specs(n, duration_s)
        for th in sorted({1, ncores}):
            t = _best(lambda specs=specs, th=th: cb.run_batch(specs, threads=th), 3)
            row = {"lanes": n, "threads": th, "veh_s_per_s": n * duration_s / t,
                   "veh_s_per_s_per_thread": n * duration_s / t / th,
                   "ns_per_vehicle_step": t * th / (n * duration_s * 1000) * 1e9}
            if th == 1:  # this thread's CPU time: what other load cannot inflate
                tc = _best(lambda specs=specs: cb.run_batch(specs, threads=1), 3,
                           time.thread_time)
                row["veh_s_per_cpu_s"] = n * duration_s / tc
            rows.append(row)
    kc.set_threads(ncores)
    return rows


def _module_at(rev: str, path: str, name: str) -> types.ModuleType:
    """A module's source at git revision rev, loaded as ``name``."""
    src = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    mod = types.ModuleType(name)
    mod.__file__ = f"<{rev}:{path}>"
    sys.modules[name] = mod
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)  # noqa: S102 - the repo's own code
    return mod


def per_sample(before: str, n: int = 20_000) -> dict[str, float]:
    """Imu.sample and AttitudeEstimator.update per sample (us), now and at ``before``."""
    from fcu.math import estimator as est_now
    from sitl import imu as imu_now

    imu_old = _module_at(before, "sitl/imu.py", "bench_old_imu")
    est_old = _module_at(before, "fcu/math/estimator.py", "bench_old_estimator")
    cfg = PlantConfig.from_vehicle(VEH, attitude_only=True)
    plant = Plant(cfg, 1000)
    flying = plant.initial_state(rodrigues((0.1, -0.2, 0.3)), (0.0, 0.0, 0.0), (0, 0, -10),
                                 F=(cfg.hover_force,) * 4)
    rest = flying._replace(F=(0.0, 0.0, 0.0, 0.0))
    zero = (0.0, 0.0, 0.0)
    icfg = estimation.make_imu(cfg, 1).config
    imu_cfg = {imu_now: icfg}
    # the old module's own config classes (same figures)
    old_vib = imu_old.Vibration(hover_force_n=cfg.hover_force)
    imu_cfg[imu_old] = imu_old.ImuConfig(field=imu_old.EarthField(), vibration=old_vib,
                                         home_alt_m=estimation.HOME_ALT_M, g=cfg.g)
    samples = []

    def imu_run(mod: Any) -> None:
        imu = mod.Imu(imu_cfg[mod], seed=3)
        smp = imu.sample
        for k in range(n):
            smp(k * 1000, flying if k > 1000 else rest, zero)

    imu = imu_now.Imu(icfg, seed=3)
    for k in range(n):
        s = imu.sample(k * 1000, flying if k > 1000 else rest, zero)
        samples.append((k * 1000, (s.xgyro, s.ygyro, s.zgyro), (s.xacc, s.yacc, s.zacc),
                        (s.xmag, s.ymag, s.zmag) if k % 10 == 0 else None))
    f = estimation.FIELD

    def est_run(mod: Any) -> None:
        e = mod.AttitudeEstimator(mod.EstimatorConfig(mag_declination=f.declination,
                                                      mag_inclination=f.inclination))
        up = e.update
        for t, g, a, m in samples:
            up(t, g, a, m)
        assert e.aligned

    out: dict[str, float] = {}
    for _ in range(7):  # interleaved: now, before, now, before, ...
        for label, fn, mod in (("imu_sample_us_now", imu_run, imu_now),
                               ("imu_sample_us_before", imu_run, imu_old),
                               ("estimator_update_us_now", est_run, est_now),
                               ("estimator_update_us_before", est_run, est_old)):
            t = _best(lambda fn=fn, mod=mod: fn(mod), 1, time.thread_time) / n * 1e6
            out[label] = min(out.get(label, float("inf")), t)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--lanes", default="64,256")
    ap.add_argument("--lane-duration", type=float, default=5.0)
    ap.add_argument("--before", default="main")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.quick:
        a.duration, a.lanes, a.lane_duration = 5.0, "32", 2.0
    res = {"load_start": os.getloadavg()[0],
           "single": single(a.duration),
           "lanes": lanes([int(x) for x in a.lanes.split(",")], a.lane_duration),
           "per_sample": per_sample(a.before, 5000 if a.quick else 20_000),
           "load_end": os.getloadavg()[0]}
    if a.json:
        print(json.dumps(res, indent=2))
        return 0
    s = res["single"]
    print(f"load average {res['load_start']:.2f} -> {res['load_end']:.2f}")
    print(f"single vehicle, {s['duration_s']:g} s after a {s['stand_s']:g} s stand: kernel "
          f"{s['kernel_x_real_time']:.0f}x real time (thread CPU "
          f"{s['kernel_x_real_time_cpu']:.0f}x), reference runner "
          f"{s['reference_x_real_time']:.1f}x")
    for r in res["lanes"]:
        print(f"{r['lanes']:5d} estimator lanes, {r['threads']} thread(s): "
              f"{r['veh_s_per_s']:8.0f} vehicle-s/s ({r['veh_s_per_s_per_thread']:.0f} per "
              f"thread, {r['ns_per_vehicle_step']:.0f} ns per vehicle-step)"
              + (f"; per thread CPU s: {r['veh_s_per_cpu_s']:.0f}" if "veh_s_per_cpu_s" in r
                 else ""))
    for k, v in res["per_sample"].items():
        print(f"{k:28s} {v:6.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
