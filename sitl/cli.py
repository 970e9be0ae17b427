"""The ``sitl`` command line: ``sitl list`` and ``sitl run SCENARIO [options]``.

All of the SITL's argparse code lives here. ``sitl run`` flies in-process (sitl.runner) or,
with ``--udp``/``--tcp-listen``/``--spawn-fcu``, over MAVLink with an fcu process (the
library sitl.bridge, imported only then).

Bad input (an unknown scenario or flag value, a vehicle or gains file that is missing, a
folder, unreadable, binary or not UTF-8, or has a missing, negative or NaN field, Ts <= 0 or
below the plant step, gains outside (3.49), rotors that cannot lift the vehicle, an output
path (--out and the JSON beside it, --plot, --tlog) that is a folder, empty, under a regular
file, in a missing or unwritable folder): one line on stderr naming the problem, exit code 2,
nothing written. Every check runs before the first simulation step (outputs are probed by
creating and removing them), so a run's results are never lost to an unwritable output; an
output that fails anyway after the run is one line, exit 1, after the results were printed.

Exit codes: 0 flown to the end (any outcome but FAILSAFE), 1 the link failed in flight or an
output could not be written after the run, 2 bad input, 3 the fcu failed safe or disarmed
during a run over the link (outcome FAILSAFE; the JSON's ``failsafe`` says when and why),
130 stopped by a signal.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from fcu.math.laws import Gains
from fcu.mavlink.signing_keys import add_key_arguments, key_from_args
from fcu.vehicle import Vehicle, VehicleError, load, thesis_vehicle
from sitl.disturbance import KINDS as DIST_KINDS
from sitl.estimation import STAND_S
from sitl.faults import Faults, parse_fault, with_faults
from sitl.kernel_run import RUNNERS, fly, runner_for
from sitl.lossy_link import Impairment
from sitl.navigation import KINDS as NAV_KINDS
from sitl.plant import PlantConfig, PlantError
from sitl.runner import RunError, RunResult, RunSpec, save_many
from sitl.scenarios import SCENARIOS, Options, Scenario, ScenarioError, ScenarioResult
from sitl.scenarios import get as get_scenario

if TYPE_CHECKING:
    from sitl.bridge import BridgeOptions

PLOT_SUFFIXES = (".png", ".pdf", ".svg")
EXIT_FAILSAFE = 3  # a run over the link ended FAILSAFE (the fcu disarmed after arming)


def _reply_timeout(text: str) -> float | None:
    """--reply-timeout: 'auto' (None) or a positive number of seconds."""
    if text.strip().lower() == "auto":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 'auto' or seconds") from None
    if not (math.isfinite(v) and 0.0 < v <= 60.0):
        raise argparse.ArgumentTypeError(f"{text!r}: expected 'auto' or 0 < S <= 60 seconds")
    return v


class CliError(ValueError):
    """Bad command-line input; the message is one line."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sitl", description="SITL plant for the robust SO(3) attitude controller: "
                "in-process runs of the thesis's experiments (7.5-7.6).")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the scenarios")
    r = sub.add_parser("run", help="run a scenario")
    r.add_argument("scenario", help="scenario name (see: sitl list)")
    r.add_argument("--ts-ms", metavar="T", help="controller sample time Ts, ms (ts-sweep: a "
                   "comma-separated list)")
    r.add_argument("--gains", metavar="FILE.params", help="gains from a parameter file "
                   "(ATT_KR, ATT_KW, ATT_C; ATT_TS_MS and ATT_MODE used when not given)")
    r.add_argument("--kR", type=float, help="attitude gain kR, N m")
    r.add_argument("--kW", type=float, help="rate gain kW, N m s")
    r.add_argument("--c", type=float, help="cross gain c, N m s (must satisfy (3.49))")
    r.add_argument("--mode", choices=("stable", "acrobatic", "super-acrobatic"),
                   help="flight mode of the design (default: the scenario's)")
    r.add_argument("--reading", choices=("thesis", "corrected"), default="thesis",
                   help="reading of Table 5.1 for TsMAX (docs/mathematics.md; default thesis)")
    r.add_argument("--seed", type=int, default=1, help="seed of the noise (default 1)")
    r.add_argument("--duration", type=float, metavar="S", help="simulated seconds")
    r.add_argument("--plant-step-ms", type=float, default=0.5, metavar="H",
                   help="plant RK4 step, ms (default 0.5, the thesis's reference)")
    r.add_argument("--vehicle", metavar="FILE.yaml", help="vehicle file (default: thesis)")
    r.add_argument("--nav", choices=NAV_KINDS, default="random",
                   help="navigation errors: random (thesis), bias (constant), none; or "
                   "estimator: fly on the fcu's attitude estimator fed by the realistic IMU "
                   "(sitl/imu.py), over the link the fcu's own (--attitude-source estimator)")
    r.add_argument("--stand-s", type=float, default=STAND_S, metavar="S",
                   help=f"--nav estimator: hold the vehicle on a stand at its initial attitude "
                   f"this long (and until the estimator aligns / the fcu arms) before the "
                   f"release (default {STAND_S:g})")
    r.add_argument("--disturbance", choices=DIST_KINDS, default="none",
                   help="unmodelled torque bounded by deltaR (default none)")
    r.add_argument("--law", choices=("robust", "geometric"), default="robust",
                   help="control law: robust (4.13, default) or geometric (3.21)")
    r.add_argument("--position", action="store_true",
                   help="integrate position (6 DOF) with the altitude-hold PID")
    r.add_argument("--imu", action="store_true", help="record synthesised HIL_SENSOR samples")
    r.add_argument("--random-gains", type=int, default=8, metavar="N",
                   help="random-gains: how many random admissible gain sets (default 8)")
    r.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    r.add_argument("--plot", metavar="FILE.png", help="write the scenario's figure")
    r.add_argument("--out", metavar="FILE.npz", help="write time histories (npz) and a JSON "
                   "summary beside it")
    r.add_argument("--record-every", type=int, default=1, metavar="N",
                   help="--out keeps every N-th plant sample (default 1: all)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--runner", choices=RUNNERS, default="auto",
                   help="in-process runner: auto (default: the compiled single-vehicle kernel "
                   "when numba is installed and the run is in its scope (attitude only, a "
                   "constant attitude command, nav none/random/bias, no faults, no IMU), else "
                   "the reference loop), kernel (refused, exit 2, when out of scope) or "
                   "reference; the same results either way, the JSON's 'runner' says which "
                   "and why (sitl/kernel_run.py)")
    link = r.add_argument_group(
        "over MAVLink (lockstep with an fcu process, PX4 simulator API; see docs/architecture.md)")
    where = link.add_mutually_exclusive_group()
    where.add_argument("--udp", metavar="HOST:PORT",
                       help="send to an fcu bound there (fcu --udp HOST:PORT)")
    where.add_argument("--tcp-listen", metavar="[HOST:]PORT",
                       help="listen for an fcu to connect (fcu --tcp HOST:PORT), PX4 style")
    where.add_argument("--spawn-fcu", action="store_true",
                       help="start an fcu on a free UDP port of 127.0.0.1, fly with it, stop "
                       "it (its statistics under 'fcu' in the JSON)")
    link.add_argument("--sensor-rate-hz", type=float, default=1000.0, metavar="HZ",
                      help="HIL_SENSOR rate (default 1000)")
    link.add_argument("--reply-timeout", type=_reply_timeout, default=None, metavar="S|auto",
                      help="re-send a sample not answered within S seconds. Default auto: "
                      "follows the fcu's failsafe timeout FCU_FS_MS (read from the fcu, else "
                      "its default 1000 ms): at most FCU_FS_MS/10, at least 10 ms, else "
                      "srtt + 4 rttvar of the measured round trips; every re-send carries the "
                      "last HIL_STATE_QUATERNION (a keep-alive for the fcu's failsafe); after "
                      "FCU_FS_MS without a reply the re-sends back off to 0.5 s. A fixed S "
                      "above FCU_FS_MS/10 draws a warning. The fcu disarming during a run "
                      "ends it FAILSAFE, exit 3")
    link.add_argument("--tlog", metavar="FILE", help="record every MAVLink message (.tlog)")
    link.add_argument("--spin-us", type=int, default=1000, metavar="US",
                      help="busy-poll for the reply this long before sleeping (default 1000)")
    link.add_argument("--state-every-sample", action="store_true",
                      help="send HIL_STATE_QUATERNION with every HIL_SENSOR")
    link.add_argument("--no-configure", action="store_true",
                      help="fly the fcu's own parameters and reference (no upload, no mode)")
    link.add_argument("--no-arm", action="store_true", help="do not arm the fcu")
    add_key_arguments(link, "the plant")
    imp = r.add_argument_group("fault injection (docs/reliability.md)")
    imp.add_argument("--loss", type=float, default=0.0, metavar="PCT",
                     help="over MAVLink: lose PCT %% of the datagrams each way (0-100)")
    imp.add_argument("--dup", type=float, default=0.0, metavar="PCT",
                     help="over MAVLink: duplicate PCT %% of them")
    imp.add_argument("--reorder", type=float, default=0.0, metavar="PCT",
                     help="over MAVLink: hold back PCT %% of the plant's datagrams so that "
                     "later ones overtake them")
    imp.add_argument("--delay-ms", type=float, default=0.0, metavar="MS",
                     help="over MAVLink: delay the plant's datagrams by MS")
    imp.add_argument("--jitter-ms", type=float, default=0.0, metavar="MS",
                     help="over MAVLink: add a uniform random delay in [0, MS]")
    imp.add_argument("--outage", metavar="T,S",
                     help="over MAVLink: drop every datagram both ways for S seconds of wall "
                     "time from T seconds after the lockstep stream starts (longer than the "
                     "fcu's FCU_FS_MS, 1000 ms by default, it trips the fcu's failsafe: "
                     "outcome FAILSAFE, exit 3)")
    imp.add_argument("--fault", action="append", default=[], metavar="KIND[:K=V,...]",
                     help="plant-side fault (repeatable): dropout:t=,s= | gyro-stuck:t= | "
                     "gyro-bias:dps=,t= | nav-error:deg=,t= | rotor:i=,cap=,t= | torque:x= "
                     "(sitl/faults.py)")
    return p


# --------------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------------

def _ts_list(text: str | None, multi: bool) -> tuple[float, ...] | None:
    if text is None:
        return None
    parts = [x.strip() for x in text.split(",")] if multi else [text.strip()]
    out = []
    for x in parts:
        try:
            v = float(x)
        except ValueError:
            raise CliError(f"--ts-ms {x!r} is not a number of milliseconds") from None
        if not (math.isfinite(v) and v > 0.0):
            raise CliError(f"--ts-ms {x}: Ts must be a positive number of milliseconds")
        out.append(v)
    return tuple(out)


def _outage(text: str | None) -> tuple[float, float]:
    """--outage T,S: (start, length) in seconds; (0, 0) without the flag."""
    if text is None:
        return 0.0, 0.0
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        at_s, out_s = float(parts[0]), float(parts[1])
    except ValueError:
        raise CliError(f"--outage {text!r}: expected T,S (start and length, seconds)") from None
    if not (0.0 <= at_s <= 3600.0 and 0.0 < out_s <= 60.0):
        raise CliError(f"--outage {text}: expected 0 <= T <= 3600 and 0 < S <= 60 seconds")
    return at_s, out_s


def _gains(args: argparse.Namespace) -> tuple[Gains | None, str, dict[str, float]]:
    """Gains from --kR/--kW/--c or --gains FILE (and the file's other values)."""
    explicit = [args.kR, args.kW, args.c]
    if args.gains is not None:
        if any(v is not None for v in explicit):
            raise CliError("give either --gains FILE or --kR/--kW/--c, not both")
        from fcu.mavlink import paramfile

        try:
            values = paramfile.read(args.gains)
        except paramfile.ParamFileError as exc:
            raise CliError(str(exc)) from None
        missing = [n for n in ("ATT_KR", "ATT_KW", "ATT_C") if n not in values]
        if missing:
            raise CliError(f"{args.gains}: missing {missing[0]} (needs ATT_KR, ATT_KW, ATT_C)")
        return (Gains(values["ATT_KR"], values["ATT_KW"], values["ATT_C"]),
                f"file {args.gains}", values)
    if all(v is None for v in explicit):
        return None, "", {}
    if any(v is None for v in explicit):
        raise CliError("--kR, --kW and --c go together: give all three")
    for name, v in zip(("--kR", "--kW", "--c"), explicit, strict=True):
        if not (math.isfinite(v) and v > 0.0):
            raise CliError(f"{name} {v!r}: gains must be finite and positive")
    return Gains(args.kR, args.kW, args.c), "command line", {}


def _vehicle(path: str | None) -> Vehicle:
    if path is not None and not path.strip():
        raise CliError("--vehicle '': expected a vehicle file")
    try:
        veh = load(path) if path is not None else thesis_vehicle()
        PlantConfig.from_vehicle(veh).check_can_lift()
    except (VehicleError, PlantError) as exc:
        raise CliError(str(exc)) from None
    return veh


def _check_output(path: str | None, flag: str, suffixes: Sequence[str] | None,
                  beside: Sequence[str] = ()) -> None:
    """CliError unless ``path`` (and the files ``beside`` it: the same path with those
    suffixes) can be written: the right suffix, not a folder, in an existing folder, and
    creatable (probed: opened for appending, or created and removed)."""
    if path is None:
        return
    if not path.strip():
        raise CliError(f"{flag} '': expected a file name")
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise CliError(f"{flag} {path}: expected a file ending in {' or '.join(suffixes)}")
    for q in (p, *(p.with_suffix(x) for x in beside)):
        what = flag if q == p else f"{flag} {path}: the summary beside it,"
        _probe_writable(q, what)


def _probe_writable(p: Path, what: str) -> None:
    """CliError (one line naming ``what`` and p) unless p can be written now."""
    parent = p.parent if str(p.parent) else Path(".")
    for up in (parent, *parent.parents):
        if up.exists() and not up.is_dir():
            raise CliError(f"{what} {p}: {up} is a file, not a folder")
        if up.exists():
            break
    if not parent.is_dir():
        raise CliError(f"{what} {p}: folder {parent} does not exist")
    if p.is_dir():
        raise CliError(f"{what} {p}: is a folder")
    if p.is_fifo() or p.is_socket():  # opening one to probe it would block or fail oddly
        raise CliError(f"{what} {p}: not a regular file")
    existed = p.exists()
    try:
        with open(p, "ab"):
            pass
    except OSError as exc:
        raise CliError(f"{what} {p}: cannot be written ({exc.strerror})") from None
    if not existed:
        with contextlib.suppress(OSError):
            p.unlink()


def prepare(args: argparse.Namespace) -> tuple[Scenario, Options]:
    """Validate everything; return the scenario and its options (CliError otherwise)."""
    sc = get_scenario(args.scenario)
    gains, source, file_values = _gains(args)
    ts = _ts_list(args.ts_ms, multi=sc.name == "ts-sweep")
    mode = args.mode
    if file_values:
        from fcu.mavlink.parameters import MODE_CODES

        if ts is None and "ATT_TS_MS" in file_values:
            ts = (file_values["ATT_TS_MS"],)
        if mode is None and "ATT_MODE" in file_values:
            names = {v: k for k, v in MODE_CODES.items()}
            mode = names.get(int(file_values["ATT_MODE"]))
    if not (math.isfinite(args.stand_s) and 0.0 <= args.stand_s <= 3600.0):
        raise CliError(f"--stand-s {args.stand_s!r}: expected 0 ... 3600 seconds")
    if args.stand_s != STAND_S and args.nav != "estimator":
        raise CliError("--stand-s is for --nav estimator (the stand lets the estimator align)")
    if not 1 <= args.record_every <= 1_000_000:
        raise CliError(f"--record-every {args.record_every}: expected 1 ... 1000000")
    if args.seed < 0:
        raise CliError(f"--seed {args.seed}: expected a whole number >= 0")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise CliError(f"--duration {args.duration!r}: expected a positive number of seconds")
    if not (math.isfinite(args.plant_step_ms) and args.plant_step_ms > 0.0):
        raise CliError(f"--plant-step-ms {args.plant_step_ms!r}: expected a positive number")
    if ts is not None:
        for t in ts:
            if t < args.plant_step_ms:
                raise CliError(f"--ts-ms {t:g}: Ts is smaller than the plant step "
                               f"{args.plant_step_ms:g} ms")
    at_s, out_s = _outage(args.outage)
    args.impairment = Impairment(args.loss, args.dup, args.reorder, args.delay_ms,
                                 args.jitter_ms, args.seed, at_s, out_s)
    try:
        args.impairment.check()
        args.faults = Faults(tuple(parse_fault(f) for f in args.fault))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.runner != "auto" and over_link(args):
        raise CliError(f"--runner {args.runner} is for in-process runs: over the link the fcu "
                       "flies the controller")
    if args.impairment.any and not over_link(args):
        raise CliError("--loss/--dup/--reorder/--delay-ms/--jitter-ms/--outage act on the MAVLink "
                       "link: add --udp, --tcp-listen or --spawn-fcu")
    _check_output(args.out, "--out", (".npz",), beside=(".json",))
    _check_output(args.plot, "--plot", PLOT_SUFFIXES)
    if args.tlog is not None:
        if not over_link(args):
            raise CliError("--tlog records the MAVLink link: add --udp, --tcp-listen or "
                           "--spawn-fcu")
        _check_output(args.tlog, "--tlog", None)
    outs = [Path(x).resolve() for x in (args.out, args.plot, args.tlog) if x]
    if args.out:
        outs.append(Path(args.out).resolve().with_suffix(".json"))
    if len(set(outs)) < len(outs):
        raise CliError("--out (and its .json), --plot and --tlog must be different files")
    opts = Options(vehicle=_vehicle(args.vehicle), ts_ms=ts, gains=gains, gains_source=source,
                   mode=mode, reading=args.reading, seed=args.seed, duration_s=args.duration,
                   plant_step_ms=args.plant_step_ms, nav=args.nav,
                   disturbance=args.disturbance, law=args.law, position=args.position,
                   imu=args.imu, n_random=args.random_gains, stand_s=args.stand_s)
    return sc, opts


# --------------------------------------------------------------------------------------------
# Running and reporting
# --------------------------------------------------------------------------------------------

RunFn = Callable[[RunSpec, Callable[[int, int], None] | None], RunResult]


def _progress_runner(show_progress: bool) -> Callable[[str, list[RunSpec], list[str], RunFn],
                                                      list[RunResult]]:
    """Something that runs specs one by one with ``run_fn``, with a rich progress bar on a
    terminal when show_progress is set."""

    def plain(name: str, specs: list[RunSpec], labels: list[str], run_fn: RunFn
              ) -> list[RunResult]:
        return [run_fn(spec, None) for spec in specs]

    def with_bar(name: str, specs: list[RunSpec], labels: list[str], run_fn: RunFn
                 ) -> list[RunResult]:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        runs: list[RunResult] = []
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn(
                "{task.percentage:>5.1f}%"), TimeElapsedColumn(),
                console=Console(stderr=True), transient=True) as prog:
            for spec, label in zip(specs, labels, strict=True):
                task = prog.add_task(f"{name} {label}", total=1.0)

                def cb(done: int, total: int, task: Any = task) -> None:
                    prog.update(task, completed=done / max(total, 1))

                runs.append(run_fn(spec, cb))
        return runs

    return with_bar if show_progress else plain


def _run_all(sc: Scenario, opts: Options, show_progress: bool, faults: Faults | None = None,
             runner: str = "auto") -> ScenarioResult:
    """``sitl run`` in-process: every spec checked and given its runner (``--runner``,
    sitl.kernel_run.runner_for), then flown one by one."""
    plan = sc.plan(opts)
    specs = with_faults(plan.specs, faults)
    for spec in specs:  # every check before the first step
        spec.validate()
    runners = {id(spec): runner_for(spec, runner) for spec in specs}

    def run_one(spec: RunSpec, progress: Callable[[int, int], None] | None) -> RunResult:
        return fly(spec, progress, runners[id(spec)])

    return plan.result(sc.name, _progress_runner(show_progress)(sc.name, specs,
                                                                list(plan.labels), run_one))


def over_link(args: argparse.Namespace) -> bool:
    """Whether ``sitl run`` flies over MAVLink (--udp, --tcp-listen or --spawn-fcu)."""
    return bool(args.udp or args.tcp_listen or args.spawn_fcu)


def signing_flags(args: argparse.Namespace) -> list[str]:
    """The --signing-key-* flags of args, for a child fcu (the key stays in its file or
    variable)."""
    if getattr(args, "signing_key_file", None):
        return ["--signing-key-file", args.signing_key_file]
    if getattr(args, "signing_key_env", None):
        return ["--signing-key-env", args.signing_key_env]
    return []


def bridge_options(args: argparse.Namespace) -> BridgeOptions:
    """The link flags of ``sitl run`` as sitl.bridge options (times in seconds)."""
    from sitl.bridge import BridgeOptions

    return BridgeOptions(sensor_rate_hz=args.sensor_rate_hz,
                         reply_timeout_s=getattr(args, "reply_timeout", None),
                         configure=not args.no_configure, arm=not args.no_arm,
                         spin_s=max(0, args.spin_us) * 1e-6,
                         state_every_sample=args.state_every_sample)


def fly_scenario(args: argparse.Namespace, sc: Scenario, opts: Options, show_progress: bool
                 ) -> ScenarioResult:
    """``sitl run ... --udp/--tcp-listen/--spawn-fcu``: fly a scenario over MAVLink.

    ``args`` are the parsed ``sitl run`` flags, ``sc``/``opts`` what ``prepare`` made of
    them. Returns the ScenarioResult; the fcu's statistics (with --spawn-fcu) go under 'fcu'
    in its JSON. Raises RunError (a scenario the link cannot fly), BridgeError, Stopped,
    LinkError, ValueError (see ``exit_code``)."""
    from sitl import bridge

    plan = sc.plan(opts)
    specs = with_faults(plan.specs, getattr(args, "faults", None))
    for spec in specs:  # every check before the first flight: bad input, exit 2
        spec.validate()
        try:
            bridge.check_flyable(spec)
        except bridge.BridgeError as exc:
            raise RunError(f"cannot fly {sc.name} over the link: {exc}") from None
    opt = bridge_options(args)
    key = key_from_args(args)  # SigningKeyError is a ValueError: exit 2
    stop = bridge.StopFlag()
    stop.install()
    fcu_proc = None
    udp = args.udp
    if args.spawn_fcu:
        port = bridge.free_udp_port()
        udp = f"127.0.0.1:{port}"
        fcu_proc = bridge.spawn_fcu(port, *signing_flags(args),
                                    *bridge.attitude_source_flags([sp.nav for sp in specs]))
    try:
        sess = bridge.open_session(udp=udp, tcp_listen=args.tcp_listen, options=opt,
                                   tlog=args.tlog, stop=stop, key=key.key if key else None,
                                   impair=getattr(args, "impairment", None))
        try:
            for spec in specs:
                sess.check(spec)
            runs = _progress_runner(show_progress)(sc.name, specs, list(plan.labels),
                                                   sess.run)
        finally:
            sess.close()
    finally:
        fcu_stats = bridge.stop_fcu(fcu_proc) if fcu_proc is not None else {}
    res = plan.result(sc.name, runs)
    if fcu_stats:
        res.extra["fcu"] = fcu_stats
        n_fs = (fcu_stats.get("counters") or {}).get("failsafes")
        for r in runs:  # the spawned fcu's own count makes a failsafe's cause certain
            fs = r.summary.get("failsafe")
            if fs is not None and n_fs is not None:
                fs["fcu_failsafes"] = n_fs
    return res


def failed_safe(res: ScenarioResult) -> bool:
    """Whether a run of res ended FAILSAFE (the fcu disarmed during it)."""
    return any(r.summary.get("outcome") == "FAILSAFE" for r in res.runs)


def execute(args: argparse.Namespace, sc: Scenario, opts: Options, show_progress: bool
            ) -> ScenarioResult:
    """Fly what ``prepare`` made of ``sitl run``'s flags: over the link or in-process."""
    if over_link(args):
        return fly_scenario(args, sc, opts, show_progress)
    return _run_all(sc, opts, show_progress, args.faults, getattr(args, "runner", "auto"))


def exit_code(exc: BaseException) -> int | None:
    """The ``sitl`` exit code of a link failure: 2 bad endpoint or a scenario the link cannot
    fly (found before the first flight), 1 the link failed in flight, 130 stopped by a signal;
    None for anything else."""
    from fcu.mavlink.link import LinkError
    from sitl.bridge import BridgeError, Stopped

    if isinstance(exc, Stopped):
        return 130
    if isinstance(exc, BridgeError):
        return 1
    if isinstance(exc, LinkError | ValueError):
        return 2
    return None


def _print_table(res: ScenarioResult) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console() if sys.stdout.isatty() else Console(width=160)
    t = Table(title=f"sitl {res.scenario}")
    for col in ("run", "Ts ms", "kR", "kW", "c", "outcome", "final eR deg", "final eW deg/s",
                "max eR deg", "max eW deg/s", "in ellipse", "ellipse eR/eW"):
        t.add_column(col, justify="right")
    for r, lb in zip(res.runs, res.labels, strict=True):
        s = r.summary
        e = s["ellipse"]
        ell = f"{e['eR_deg']:.2f}/{e['eW_dps']:.2f}" if e["exists"] else "-"
        t.add_row(lb, f"{s['ts_ms']:g}", f"{s['gains']['kR']:.4g}", f"{s['gains']['kW']:.4g}",
                  f"{s['gains']['c']:.4g}", s["outcome"], f"{s['final_eR_deg']:.3f}",
                  f"{s['final_eW_dps']:.3f}", f"{s['max_eR_deg']:.2f}",
                  f"{s['max_eW_dps']:.2f}", f"{s['inside_ellipse_fraction']:.3f}", ell)
    con.print(t)
    notes = list(dict.fromkeys(res.notes + [n for r in res.runs for n in r.summary["notes"]]))
    for n in notes:
        con.print(f"note: {n}", highlight=False)
    sim = sum(r.summary["sim_seconds"] for r in res.runs)
    wall = sum(r.summary["wall_seconds"] for r in res.runs)
    con.print(f"{sim:g} simulated s in {wall:.2f} wall s ({sim / max(wall, 1e-9):.0f}x real "
              "time)", highlight=False)


def cmd_list() -> int:
    width = max(len(n) for n in SCENARIOS)
    for name, sc in SCENARIOS.items():
        ts = "sweep" if name == "ts-sweep" else f"Ts {sc.ts_ms:g} ms"
        print(f"{name:<{width}}  {sc.description} [{sc.mode}, {ts}, {sc.duration_s:g} s]")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.cmd == "list":
        return cmd_list()
    try:
        sc, opts = prepare(args)
        res = execute(args, sc, opts, not args.quiet and sys.stderr.isatty())
    except (CliError, ScenarioError, RunError, VehicleError, PlantError) as exc:
        sys.stderr.write(f"sitl: error: {exc}\n")
        return 2
    except Exception as exc:  # the link's own failures: named, one line, exit 1 or 130
        code = exit_code(exc)
        if code is None:
            raise
        sys.stderr.write(f"sitl: {'stopped' if code == 130 else f'error: {exc}'}\n")
        return code
    # The results first (stdout), then the files: an output that fails after all the checks
    # (a full disk, a folder removed meanwhile) costs that file only.
    if args.json:
        sys.stdout.write(json.dumps(res.to_json(), allow_nan=False) + "\n")
        sys.stdout.flush()
    else:
        _print_table(res)
    code = EXIT_FAILSAFE if failed_safe(res) else 0
    try:
        if args.out:
            if len(res.runs) == 1 and not res.extra.get("multi"):
                res.runs[0].save(args.out, every=args.record_every, summary=res.to_json())
            else:
                save_many(res.runs, res.labels, args.out, res.to_json(), args.record_every)
        if args.plot:
            from sitl.plots import plot

            plot(res, args.plot)
    except OSError as exc:
        sys.stderr.write(f"sitl: error: cannot write {exc.filename or 'an output'}: "
                         f"{exc.strerror or exc}\n")
        return 1
    if code == EXIT_FAILSAFE:
        sys.stderr.write("sitl: the fcu failed safe or disarmed during a run (outcome "
                         f"FAILSAFE): exit {EXIT_FAILSAFE}\n")
    return code


def console() -> NoReturn:
    """The ``sitl`` program (console script and ``python -m sitl``): ``main``, then exit.
    Before exiting, the collector's objects are frozen (``gc.freeze``): the interpreter's
    final collections would otherwise dispose of numba's compiled-code objects one by one,
    0.2-0.35 s of a 1 s ``sitl run`` (benchmarks/README.md, "Whole processes"); the OS frees
    the memory either way. ``main`` itself leaves the collector alone (tests call it)."""
    code = main()
    gc.freeze()
    raise SystemExit(code)


if __name__ == "__main__":  # pragma: no cover
    console()
