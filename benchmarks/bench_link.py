"""The MAVLink link: lockstep round trips per second and simulated seconds per wall second
over UDP at a 1 kHz sensor rate (an fcu process and the SITL plant in this process, both on
this machine), the CPU time of one round trip split between the fcu and the plant (both in
this process over an in-memory transport), and the period jitter of ``fcu --realtime`` at
250 Hz fed by a plant that runs in real time.

    .venv/bin/python benchmarks/bench_link.py [--sim-s 20] [--repeat 3] [--realtime-s 10]
                                              [--code DIR] [--json]
    .venv/bin/python benchmarks/bench_link.py --ab DIR [--rounds 5] [--sim-s 10]

Each lockstep case flies the stabilize scenario (the robust law, navigation noise on) for
``--sim-s`` simulated seconds; the figure is the median of ``--repeat`` runs (and the best).
The estimator case is ``sitl run stabilize --nav estimator --spawn-fcu``'s: the fcu on its own
attitude estimate from HIL_SENSOR alone (a 2 s stand phase first, in the wall time; "x real
time" is given for the flight alone and with the stand). ``--code DIR`` measures the project
checked out in DIR (its fcu, its plant) with this script. ``--ab DIR`` alternates this
checkout and DIR, ``--rounds`` times: the estimator case and the in-memory CPU split of each,
with the load average at each run. Prints a table, or one JSON object with --json.

The in-memory CPU split (``inproc_split``): the fcu's ``FlightLoop`` and the plant's
``LinkSession`` in one process, each datagram handed to the other side at once (no sockets,
no waiting); thread CPU time per round trip of the whole run (stand and flight), the fcu's
share timed around its receive-tick-reply and service passes, the rest the plant's, of which
the IMU synthesis (sitl.imu, timed around each sample) is reported on its own.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _code_dir(argv: list[str]) -> Path:
    """The checkout whose fcu and plant are measured (``--code DIR``, else this one)."""
    if "--code" in argv[:-1]:
        return Path(argv[argv.index("--code") + 1]).resolve()
    return ROOT


CODE = _code_dir(sys.argv)
sys.path.insert(0, str(CODE))

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from fcu.loop import FlightLoop, LoopOptions  # noqa: E402
from fcu.mavlink import parameters  # noqa: E402
from fcu.mavlink.link import Link, UdpTransport  # noqa: E402
from fcu.report import Reporter  # noqa: E402
from fcu.vehicle import thesis_vehicle  # noqa: E402
from sitl import bridge, estimation, scenarios  # noqa: E402
from tools.fuzz_fcu import MemoryTransport  # noqa: E402

ENV = dict(os.environ, PYTHONPATH=str(CODE))

#: (label, Ts ms, plant step ms, HIL_STATE_QUATERNION with every HIL_SENSOR, navigation)
CASES = (
    ("Ts 4 ms, plant step 1 ms, state on navigation updates", 4.0, 1.0, False, "random"),
    ("Ts 4 ms, plant step 1 ms, state with every sensor sample", 4.0, 1.0, True, "random"),
    ("Ts 10 ms, plant step 0.5 ms (thesis), state on updates", 10.0, 0.5, False, "random"),
    ("Ts 4 ms, plant step 1 ms, the fcu on its estimator (HIL_SENSOR only, 2 s stand)", 4.0,
     1.0, False, "estimator"),
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_fcu(*extra: str, source: str = "state") -> tuple[subprocess.Popen[str], int]:
    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "fcu", "--udp", f"127.0.0.1:{port}",
                          "--gcs", f"127.0.0.1:{free_port()}", "--no-param-store",
                          "--attitude-source", source, *extra],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         env=ENV, cwd=CODE)
    return p, port


def stop_fcu(p: subprocess.Popen[str]) -> dict[str, Any]:
    p.send_signal(signal.SIGINT)
    try:
        out, _ = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def run_spec(sim_s: float, ts_ms: float, step_ms: float, nav: str) -> Any:
    """The stabilize scenario's run (seed 1) for these options."""
    opts = scenarios.Options(vehicle=thesis_vehicle(), ts_ms=(ts_ms,), duration_s=sim_s,
                             plant_step_ms=step_ms, seed=1, nav=nav)
    return scenarios.get("stabilize").plan(opts).specs[0]


def lockstep_case(ts_ms: float, step_ms: float, every_state: bool, sim_s: float,
                  nav: str = "random") -> dict[str, Any]:
    spec = run_spec(sim_s, ts_ms, step_ms, nav)
    p, port = start_fcu(source="estimator" if estimation.uses_estimator(nav) else "state")
    try:
        sess = bridge.open_session(udp=f"127.0.0.1:{port}", options=bridge.BridgeOptions(
            state_every_sample=every_state, log=lambda t: None))
        try:
            res = sess.run(spec)
        finally:
            sess.close()
    finally:
        fcu = stop_fcu(p)
    link = res.summary["link"]
    wall = link["wall_link_s"]
    sim = res.summary["sim_seconds"]
    stand = (res.summary.get("stand") or {}).get("stand_s", 0.0)
    return {"round_trips_per_s": link["sensor_messages"] / wall,
            "sim_s_per_wall_s": sim / wall, "with_stand_per_wall_s": (sim + stand) / wall,
            "wall_s": wall, "sensor_messages": link["sensor_messages"],
            "outcome": res.summary["outcome"], "resends": link["resends"],
            "fcu_tick": fcu.get("tick", {}), "load": os.getloadavg()[0]}


class _NoSocket:
    """The ``sock`` of an in-memory transport: open, with nothing to wait on."""

    def fileno(self) -> int:
        return -1


class _Handover(MemoryTransport):
    """The plant's in-memory transport: each datagram sent goes to the fcu's inbox and the
    fcu handles it at once (``serve``)."""

    def __init__(self, fcu_in: MemoryTransport, serve: Any) -> None:
        super().__init__()
        self.sock = _NoSocket()
        self.fcu_in = fcu_in
        self.serve = serve

    def transmit(self, data: bytes, stats: Any) -> None:
        stats.bytes_out += len(data)
        self.fcu_in.inbox.append(data)
        self.serve()


class _FcuSide(MemoryTransport):
    """The fcu's sim transport: what it sends goes to the plant's inbox."""

    def __init__(self) -> None:
        super().__init__()
        self.plant_in: MemoryTransport | None = None

    def transmit(self, data: bytes, stats: Any) -> None:
        stats.bytes_out += len(data)
        assert self.plant_in is not None
        self.plant_in.inbox.append(data)


def inproc_split(sim_s: float, nav: str = "estimator") -> dict[str, Any]:
    """CPU time per round trip of one run with the fcu and the plant in this process
    (module docstring): total, fcu, plant and the plant's IMU synthesis, in us."""
    clock = time.thread_time_ns
    fcu_tr, gcs_tr = _FcuSide(), MemoryTransport()
    sim, gcs = Link(fcu_tr, 1, 1, name="sim"), Link(gcs_tr, 1, 1, name="gcs")
    source = "estimator" if estimation.uses_estimator(nav) else "state"
    loop = FlightLoop(sim, gcs, parameters.defaults(), LoopOptions(attitude_source=source),
                      Reporter(log=False))
    service_ns = int(loop.opt.service_period_s * 1e9)
    acc = {"fcu": 0, "imu": 0, "next_service": 0}

    def serve() -> None:  # the fcu's lockstep loop, one datagram: its CPU time is the fcu's
        t0 = clock()
        for m in sim.recv():
            loop.feed(sim, m)
        now = time.monotonic_ns()
        if now >= acc["next_service"]:
            loop.service()
            acc["next_service"] = now + service_ns
        gcs_tr.sent.clear()
        acc["fcu"] += clock() - t0

    plant_tr = _Handover(fcu_tr, serve)
    fcu_tr.plant_in = plant_tr
    make_imu = bridge._realistic_imu  # the plant's IMU over the link (compiled when it can)

    def timed_imu(*args: Any, **kw: Any) -> Any:  # the IMU of the run, its samples timed
        imu = make_imu(*args, **kw)
        sample = imu.sample

        def timed(*a: Any) -> Any:
            t0 = clock()
            out = sample(*a)
            acc["imu"] += clock() - t0
            return out

        imu.sample = timed
        return imu

    bridge._realistic_imu = timed_imu
    try:
        loop._send_sim_heartbeat()
        sess = bridge.LinkSession(Link(plant_tr, 1, 51, name="plant"),
                                  bridge.BridgeOptions(log=lambda t: None))
        spec = run_spec(sim_s, 4.0, 1.0, nav)
        sess.check(spec)
        sess.configure(spec)  # parameter upload, mode: not counted
        acc["fcu"] = acc["imu"] = 0
        n0 = sess.stats.sensor_messages
        t0 = clock()
        res = sess._fly(spec, None)
        total = clock() - t0
    finally:
        bridge._realistic_imu = make_imu
    n = sess.stats.sensor_messages - n0
    return {"round_trips": n, "total_us": total / n / 1e3, "fcu_us": acc["fcu"] / n / 1e3,
            "plant_us": (total - acc["fcu"]) / n / 1e3, "imu_us": acc["imu"] / n / 1e3,
            "outcome": res.summary["outcome"]}


def best_split(runs: int, sim_s: float, nav: str = "estimator") -> dict[str, Any]:
    """The run of least total CPU time per round trip among ``runs`` (``inproc_split``)."""
    return min((inproc_split(sim_s, nav) for _ in range(runs)), key=lambda r: r["total_us"])


class RealtimePlant:
    """Feeds an fcu in real time: HIL_STATE_QUATERNION + HIL_SENSOR every 1 ms of wall time
    (a level, still vehicle), answers to nothing."""

    def __init__(self, port: int) -> None:
        self.link = Link(UdpTransport(bind=("127.0.0.1", 0), remote=("127.0.0.1", port),
                                      learn=0), 1, 51)

    def run(self, seconds: float) -> int:
        hb = mavlink.MAVLink_heartbeat_message(0, 8, 0, 0, 0, 3)
        self.link.send(hb)
        t0 = time.perf_counter()
        n = 0
        while (now := time.perf_counter()) - t0 < seconds:
            t_us = int((now - t0) * 1e6)
            self.link.send_batch([
                mavlink.MAVLink_hil_state_quaternion_message(
                    t_us, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                    -1000),
                mavlink.MAVLink_hil_sensor_message(t_us, 0, 0, -9.81, 0, 0, 0, 0.2, 0, 0.4,
                                                   1013, 0, 0, 15, 0x1FFF, 0)])
            n += 1
            self.link.recv()
            time.sleep(max(0.0, 0.001 - (time.perf_counter() - now)))
        self.link.close()
        return n


def realtime_case(seconds: float, spin_us: int) -> dict[str, Any]:
    p, port = start_fcu("--realtime", "--spin-us", str(spin_us))
    try:
        time.sleep(1.0)  # imports done, loop running
        n = RealtimePlant(port).run(seconds)
    finally:
        fcu = stop_fcu(p)
    per = fcu.get("period", {})
    return {"spin_us": spin_us, "plant_samples": n,
            "period_error": per.get("period_error"), "lateness": per.get("lateness"),
            "missed_periods": per.get("missed_periods"), "tick": fcu.get("tick")}


def host_stalls(seconds: float) -> dict[str, Any]:
    """A lone busy loop reading the clock: how often and how long this process is kept off
    its core (by the host, on a VM). No loop can beat this floor."""
    gaps = []
    clock = time.perf_counter
    last = clock()
    end = last + seconds
    while last < end:
        now = clock()
        if now - last > 0.0002:
            gaps.append(now - last)
        last = now
    gaps.sort()
    return {"seconds": seconds, "stalls_over_200us": len(gaps),
            "longest_ms": [round(g * 1e3, 2) for g in gaps[-5:]]}


def lockstep_cases(cases: Any, sim_s: float, repeat: int) -> list[dict[str, Any]]:
    """Each case ``repeat`` times: median and best."""
    out = []
    for label, ts, step, every, nav in cases:
        runs = [lockstep_case(ts, step, every, sim_s, nav) for _ in range(repeat)]
        rt = [r["round_trips_per_s"] for r in runs]
        sx = [r["sim_s_per_wall_s"] for r in runs]
        wx = [r["with_stand_per_wall_s"] for r in runs]
        out.append({
            "case": label, "ts_ms": ts, "plant_step_ms": step, "state_every_sample": every,
            "nav": nav, "round_trips_per_s_median": statistics.median(rt),
            "round_trips_per_s_best": max(rt), "sim_s_per_wall_s_median": statistics.median(sx),
            "sim_s_per_wall_s_best": max(sx), "with_stand_per_wall_s_median":
            statistics.median(wx), "with_stand_per_wall_s_best": max(wx),
            "outcomes": sorted({r["outcome"] for r in runs}),
            "resends": sum(r["resends"] for r in runs), "load": [r["load"] for r in runs],
            "fcu_tick_p99_us": [r["fcu_tick"].get("exec", {}).get("p99_us") for r in runs],
            "fcu_tick_worst_us": [r["fcu_tick"].get("worst_us") for r in runs]})
    return out


def ab_rounds(other: Path, rounds: int, sim_s: float, split_runs: int) -> list[dict[str, Any]]:
    """``rounds`` times: the estimator case and the in-memory split with other's code, then
    with this checkout's (each a run of this script with --code, one after the other)."""
    rows = []
    for k in range(rounds):
        for code in (other.resolve(), ROOT):
            cmd = [sys.executable, __file__, "--code", str(code), "--estimator-only",
                   "--sim-s", f"{sim_s:g}", "--repeat", "1", "--realtime-s", "0",
                   "--split-runs", str(split_runs), "--json"]
            res = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True,
                                            cwd=ROOT).stdout)
            c, sp = res["lockstep"][0], res["split"]
            rows.append({"round": k + 1, "code": str(code), "load": c["load"][0],
                         "round_trips_per_s": c["round_trips_per_s_best"],
                         "sim_s_per_wall_s": c["sim_s_per_wall_s_best"],
                         "with_stand_per_wall_s": c["with_stand_per_wall_s_best"],
                         "outcomes": c["outcomes"], **{f"split_{x}": sp[x] for x in
                                                       ("total_us", "fcu_us", "plant_us",
                                                        "imu_us")}})
    return rows


def print_ab(rows: list[dict[str, Any]], sim_s: float) -> None:
    print(f"A/B, estimator case over UDP ({sim_s:g} simulated s + the 2 s stand) and the "
          "in-memory CPU split (us per round trip: total = fcu + plant, of which IMU), "
          "alternated:")
    for r in rows:
        print(f"  round {r['round']} {r['code']} (load {r['load']:.2f}): "
              f"{r['round_trips_per_s']:.0f} round trips/s, {r['sim_s_per_wall_s']:.2f}x "
              f"flight, {r['with_stand_per_wall_s']:.2f}x with the stand; CPU "
              f"{r['split_total_us']:.1f} = {r['split_fcu_us']:.1f} + {r['split_plant_us']:.1f}"
              f" (IMU {r['split_imu_us']:.1f})")
    for code in dict.fromkeys(r["code"] for r in rows):
        mine = [r for r in rows if r["code"] == code]
        rt = [r["round_trips_per_s"] for r in mine]
        cpu = [r["split_total_us"] for r in mine]
        print(f"  {code}: median (best) {statistics.median(rt):.0f} ({max(rt):.0f}) round "
              f"trips/s, {statistics.median(r['sim_s_per_wall_s'] for r in mine):.2f}x "
              f"({max(r['sim_s_per_wall_s'] for r in mine):.2f}x) flight; CPU median (best) "
              f"{statistics.median(cpu):.1f} ({min(cpu):.1f}) us per round trip")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--realtime-s", type=float, default=10.0)
    ap.add_argument("--code", type=Path, default=ROOT,
                    help="measure the checkout in DIR (its fcu and plant)")
    ap.add_argument("--estimator-only", action="store_true",
                    help="only the estimator case (and the in-memory split)")
    ap.add_argument("--split-runs", type=int, default=5,
                    help="in-memory runs of 1 simulated s (the least CPU time is reported)")
    ap.add_argument("--ab", type=Path, metavar="DIR",
                    help="alternate DIR's code and this checkout's (estimator case, split)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.ab is not None:
        rows = ab_rounds(args.ab, args.rounds, args.sim_s, args.split_runs)
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            print_ab(rows, args.sim_s)
        return 0
    out: dict[str, Any] = {"cpus": os.cpu_count(), "code": str(CODE), "realtime": []}
    cases = CASES[-1:] if args.estimator_only else CASES
    out["lockstep"] = lockstep_cases(cases, args.sim_s, args.repeat)
    out["split"] = best_split(args.split_runs, 1.0) if args.split_runs > 0 else {}
    if args.realtime_s > 0:
        out["host_stalls"] = host_stalls(min(5.0, args.realtime_s))
        for spin in (1000, 0):
            out["realtime"].append(realtime_case(args.realtime_s, spin))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"MAVLink lockstep over UDP, 1 kHz sensor rate, {args.sim_s:g} simulated s, "
          f"median (best) of {args.repeat}, {out['cpus']} CPUs, code of {CODE}")
    for c in out["lockstep"]:
        stand = (f", {c['with_stand_per_wall_s_median']:.2f}x "
                 f"({c['with_stand_per_wall_s_best']:.2f}x) with the stand"
                 if c["nav"] == "estimator" else "")
        print(f"  {c['case']}: {c['round_trips_per_s_median']:.0f} "
              f"({c['round_trips_per_s_best']:.0f}) round trips/s, "
              f"{c['sim_s_per_wall_s_median']:.2f}x ({c['sim_s_per_wall_s_best']:.2f}x) real "
              f"time{stand}; fcu tick p99 {c['fcu_tick_p99_us']} us; load {c['load']}")
    sp = out["split"]
    if sp:
        print(f"  in-memory CPU per round trip (estimator case, least of {args.split_runs}): "
              f"{sp['total_us']:.1f} us = fcu {sp['fcu_us']:.1f} + plant {sp['plant_us']:.1f} "
              f"(of which IMU synthesis {sp['imu_us']:.1f})")
    if args.realtime_s > 0:
        hs = out["host_stalls"]
        print(f"  host stalls of a lone busy loop in {hs['seconds']:g} s: "
              f"{hs['stalls_over_200us']} over 200 us, longest {hs['longest_ms']} ms")
    for r in out["realtime"]:
        pe = r["period_error"] or {}
        kind = "sleep then spin 1 ms" if r["spin_us"] else "plain sleep (select)"
        print(f"  --realtime 250 Hz, {kind}: period error p50 {pe.get('p50_us')} us, "
              f"p99 {pe.get('p99_us')} us, max {pe.get('max_us')} us, missed "
              f"{r['missed_periods']} of {pe.get('count')} periods")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
