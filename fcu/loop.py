"""The fcu's control loop: lockstep with a simulator, or fixed-rate off the wall clock.

Lockstep (docs/architecture.md, "The lockstep contract"): the loop's clock is the sensor time. Every
HIL_SENSOR is answered with exactly one HIL_ACTUATOR_CONTROLS carrying its time_usec (mode
1|128 armed, flags 1 = lockstep; all-zero controls disarmed). The law is recomputed only when
sensor time reaches the next multiple of Ts (fcu.math.sampling.ZeroOrderHold) and held in between.
Attitude source (``LoopOptions.attitude_source``, ``fcu --attitude-source``):

- ``estimator`` (default): every IMU sample (HIL_SENSOR from a simulator, HIGHRES_IMU from an
  autopilot; the same tick, the same reply) goes through fcu.gating.ImuInput into the attitude
  estimator (fcu.math.estimator), from the first sample, armed or not; the law at each Ts
  flies the latest estimate R_hat and the bias-corrected gyro. Arming is refused until the
  estimator has aligned (and while it is degraded or the accelerometer disagrees: force, param2
  21196, skips only those two). A HIL_STATE_QUATERNION is counted and ignored. While the
  estimate is not aligned (a reset in flight) the output is held and the failsafe clock runs.
- ``state``: attitude from the latest HIL_STATE_QUATERNION (the navigation output, for the
  thesis's navigation-noise experiments); rates from it or, with ``rates_from="gyro"``, from
  the HIL_SENSOR gyro.

Real time (``realtime=True``): the same update runs every Ts of wall time (sleep, then spin
for the last ``spin_s``) on the latest state, and HIL_ACTUATOR_CONTROLS goes out every period
(flags 0); the period error is measured.

Embedded style. The tick (one sensor sample: checks, maybe an update, the reply) does no
blocking I/O, no file writes and bounded work; its execution time is measured against a budget
(overruns counted, worst case kept). Everything else (ground station messages, parameters,
commands, HEARTBEAT, telemetry, STATUSTEXT, the failsafe check) runs in a service pass between
ticks, itself bounded; logs, .tlog frames and parameter writes leave through bounded queues
(fcu.mavlink.outbox) to worker threads.

This module schedules, ticks and dispatches; the jobs it schedules live beside it:
fcu.gating (which samples may be used: NaN/Inf/out of range, time repeated, backwards or
jumping, a new stream), fcu.health (the sensor-loss failsafe, link health and overrun
reports), fcu.param_server (parameters), fcu.commands (COMMAND_* and setpoints),
fcu.setpoints (references), fcu.telemetry (HEARTBEAT and the stream). A refused sample is
still answered, with the last good output. When no valid sample arrives for FCU_FS_MS of wall
time while armed, the failsafe sets zero thrust (all-zero controls) and disarms.

Without sockets: ``FlightLoop.feed(link, msg)`` hands one message to the loop as if it had
arrived on that link, and ``service()`` runs one service pass (the fuzz harness, tools/fuzz_fcu,
drives the loop so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcu import telemetry
from fcu.commands import CommandHandler
from fcu.flight_config import FlightConfig
from fcu.gating import STALE_STATE_US, ImuInput, InputGate
from fcu.health import EstimatorWatch, Health
from fcu.math.quat import Quat
from fcu.math.sampling import ZeroOrderHold
from fcu.math.vec import Mat3, Vec3
from fcu.mavlink.link import Link, wait_readable
from fcu.param_server import ParamServer, ParamStore
from fcu.realtime import Deadline, GcPacer, PeriodHistogram, RtOptions, RtReport, apply
from fcu.report import CRITICAL, INFO, WARNING, Reporter
from fcu.setpoints import References
from fcu.stats import Counters, TickStats

ID_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
ID_STATE = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
ID_HIGHRES = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
SIM_IDS = (ID_SENSOR, ID_STATE, ID_HIGHRES)  # taken only from the simulator link
ATTITUDE_SOURCES = ("estimator", "state")
ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
PARAM_IDS = {mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
             mavlink.MAVLINK_MSG_ID_PARAM_SET}
COMMAND_IDS = {mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT,
               mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL}
MODE_ARMED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MODE_DISARMED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAG_LOCKSTEP = 1
ZERO4 = (0.0, 0.0, 0.0, 0.0)
_PAD12 = (0.0,) * 12
HIL_ACT = mavlink.MAVLink_hil_actuator_controls_message
_perf_ns = time.perf_counter_ns  # the tick's clock, looked up once


@dataclass
class LoopOptions:
    """How the loop runs (times in seconds unless stated)."""

    realtime: bool = False
    # "estimator": attitude and rates from the IMU through the estimator; "state": from
    # HIL_STATE_QUATERNION (the navigation-noise experiments)
    attitude_source: str = "estimator"
    rates_from: str = "state"  # state source only: "state" (HIL_STATE_QUATERNION) or "gyro"
    telemetry_hz: float = 10.0  # at most 50
    tick_budget_us: int = 1000
    spin_s: float = 0.001  # busy-poll the socket this long before sleeping in select
    # real time: the law runs this long before the send instant, so the output leaves on a
    # fixed grid whatever the tick's duration (a tick longer than this sends late)
    tick_lead_s: float = 0.0005
    service_period_s: float = 0.005
    heartbeat_period_s: float = 1.0
    # arming needs a live sensor stream (a valid HIL_SENSOR within FCU_FS_MS); None: in real
    # time only (in lockstep the plant, sitl.bridge, arms before its first sample and the
    # failsafe guards the first FCU_FS_MS)
    arm_needs_stream: bool | None = None
    # real time: SCHED_FIFO priority, CPU pinning, mlockall (fcu.realtime); None: none asked
    rt: RtOptions | None = None


class FlightLoop:
    """The fcu: sim link, optional GCS link, parameters, commands, references, the loop."""

    def __init__(self, sim: Link, gcs: Link | None, values: dict[str, float],
                 options: LoopOptions, reporter: Reporter, store: ParamStore | None = None,
                 reconnect: Callable[[], Any] | None = None) -> None:
        self.sim = sim
        self.reconnect = reconnect  # a new transport for a closed sim link (TCP), or None
        self._next_reconnect = 0
        self.gcs = gcs
        self.opt = options
        self.reporter = reporter
        self.cfg = FlightConfig.of(values)
        self.pending: FlightConfig | None = None
        self.zoh = ZeroOrderHold(self.cfg.ts_us)
        self.refs = References(self.cfg.fmax)
        self.refs.configure(self.cfg.values)
        if options.attitude_source not in ATTITUDE_SOURCES:
            raise ValueError(f"attitude_source {options.attitude_source!r}: expected one of "
                             f"{ATTITUDE_SOURCES}")
        self._use_est = options.attitude_source == "estimator"
        # before the parameter server: replaying the store's journal calls _accept
        self.imu = ImuInput(self.cfg.estimator, reporter)  # runs in "estimator" mode only
        self.params = ParamServer(values, reporter, self._accept, store)
        self.schedule = telemetry.Schedule(options.telemetry_hz, options.heartbeat_period_s)
        self.commands = CommandHandler(self.arm, self._select, self.refs, reporter,
                                       schedule=self.schedule, produce=self._produce)
        self.count = Counters()
        self.ticks = TickStats(options.tick_budget_us * 1000)
        self.period = PeriodHistogram()  # real time: the output's period error, lateness
        self.wake_stats = PeriodHistogram()  # real time: the wake-ups (and the stall probe)
        self.gc_pacer = GcPacer()  # collections only in the service pass
        self._next_timing_ns = 0  # real time: when the next RT_* telemetry is due
        self.rt_report: RtReport | None = None
        self.est_watch = EstimatorWatch(self.imu, reporter)
        self.gate = InputGate(self.count, reporter, self.cfg.failsafe_us, self._on_restart,
                              gyro=options.rates_from == "gyro", time_only=self._use_est)
        self.health = Health(reporter, self.count, self.ticks, options.tick_budget_us)
        self.armed = False
        self.controls: tuple[float, float, float, float] = ZERO4
        self._padded = (ZERO4, ZERO4 + _PAD12)  # controls, and them as the 16 of the reply
        # the last update's (t_us, q, W, cmd, T, u): ``snapshot`` is built from it when the
        # service pass asks (at the telemetry rate), not at every update
        self._snap_fields: tuple[Any, ...] | None = None
        self._snap: telemetry.Snapshot | None = None
        self.last_rx_ns = 0
        self.last_sensor_ns: int | None = None  # wall time of the last valid HIL_SENSOR
        self.running = True
        self.t_now_us = 0  # the loop clock: sensor time (lockstep) or wall us (real time)
        self._lockstep = not options.realtime
        self._gyro_W: Vec3 | None = None
        self._act = HIL_ACT(0, ZERO4 + _PAD12, MODE_DISARMED, FLAG_LOCKSTEP)
        self.arm_block: str | None = None  # why arming is refused (a corrupt store), or None

    @property
    def snapshot(self) -> telemetry.Snapshot | None:
        """What the last control update used and produced (None before the first)."""
        if self._snap is None and self._snap_fields is not None:
            self._snap = telemetry.Snapshot(*self._snap_fields)
        return self._snap

    @property
    def last_t(self) -> int | None:
        """The last valid sensor time (us), None before the first (or after a restart)."""
        return self.gate.last_t

    # -- state changes --------------------------------------------------------------------

    def _accept(self, cfg: FlightConfig) -> None:
        """A new parameter set was accepted: fly it from the next control tick; the
        estimator's gains (EST_*) apply from the next sample, the estimate kept."""
        self.pending = cfg
        self.refs.configure(cfg.values)
        self.imu.configure(cfg.estimator)

    def _on_restart(self) -> None:
        """A new sensor stream (fcu.gating): the hold, and the estimator, start again."""
        self.zoh.reset()
        if self._use_est:
            self.imu.reset("new sensor stream")

    def estimator_block(self, force: bool = False) -> str | None:
        """Why the estimator does not allow arming now (estimator source), or None. Not
        aligned is never forced past; degraded and accel disagreement are with ``force``."""
        if not self._use_est:
            return None
        est = self.imu.est
        if not est.aligned:
            return "estimator not aligned (keep the vehicle still for 0.5 s)"
        if force:
            return None
        if est.accel_disagree:
            return "estimator: accelerometer disagrees with the estimate (re-aligning)"
        if est.degraded:
            return "estimator degraded (gyro clipping or frozen)"
        return None

    def _select(self, mode: int) -> str | None:
        return self.refs.select(mode, self.params.values)

    @property
    def arm_needs_stream(self) -> bool:
        """Whether arming (unforced) needs a live sensor stream (``LoopOptions``)."""
        need = self.opt.arm_needs_stream
        return self.opt.realtime if need is None else need

    def stream_live(self, now_ns: int) -> bool:
        """A valid HIL_SENSOR arrived within FCU_FS_MS (the failsafe window) of now_ns."""
        t = self.last_sensor_ns
        return t is not None and now_ns - t <= self.cfg.failsafe_us * 1000

    def arm(self, on: bool, force: bool = False) -> str | None:
        """Arm or disarm; the reason it is refused, or None. ``force`` skips the sensor
        stream check (never the parameter-store block)."""
        if on == self.armed:
            return None
        if on and self.arm_block:
            self.count.arm_refused += 1
            return self.arm_block
        if on and not force and self.arm_needs_stream and \
                not self.stream_live(time.monotonic_ns()):
            self.count.arm_refused += 1
            return (f"no live sensor stream (no valid HIL_SENSOR in the last "
                    f"{self.cfg.failsafe_us // 1000} ms)")
        why = self.estimator_block(force) if on else None
        if why:
            self.count.arm_refused += 1
            return why
        if on:
            self.armed = True
            self.health.restart_clock(time.monotonic_ns())
            self.count.arms += 1
            self.reporter.event(INFO, "armed")
        else:
            self.armed = False
            self.count.disarms += 1
            self.reporter.event(INFO, "disarmed")
        return None

    # -- the tick -------------------------------------------------------------------------

    def _on_state(self, m: Any) -> None:
        if self.gate.state(m):
            self.health.last_good_ns = self.gate.nav.wall_ns

    def _update(self, t_us: int, R: Mat3, q: Quat, W: Vec3) -> None:
        """One control update at loop time t_us on attitude R (= q, body FRD -> NED) and body
        rates W (rad/s) (swaps in a pending config first)."""
        if self.pending is not None:
            cfg = self.pending
            self.pending = None
            if cfg.ts_us != self.cfg.ts_us:
                self.zoh.reset(cfg.ts_us)
                self.zoh.due(t_us)
            self.cfg = cfg
            self.gate.restart_gap_us = cfg.failsafe_us
            self.count.config_swaps += 1
        cmd, thrust = self.refs.command(t_us)
        T = self.cfg.hover_thrust if thrust is None else thrust
        try:
            out = self.cfg.controller.tick(R, W, cmd, T)
            u = out.controls
            ok = math.isfinite(u[0] + u[1] + u[2] + u[3])
        except ValueError:
            ok = False
        if not ok:
            self.count.bad_output += 1
            self.reporter.throttled("bad_out", CRITICAL,
                                    "control output not finite: holding the last good one")
            return
        self.controls = u
        self.count.updates += 1
        self._snap_fields = (t_us, q, W, cmd, T, u)
        self._snap = None

    def _reply(self, link: Link, t_us: int, flags: int) -> None:
        """HIL_ACTUATOR_CONTROLS for t_us: the controls armed, zeros disarmed."""
        act = self._act  # one message object, refilled: no allocation per reply
        act.time_usec = t_us
        armed = self.armed
        u = self.controls if armed else ZERO4
        padded = self._padded
        if padded[0] is not u:  # padded once per new output, not per reply
            padded = self._padded = (u, u + _PAD12)
        act.controls = padded[1]
        act.mode = MODE_ARMED if armed else MODE_DISARMED
        act.flags = flags
        link.send(act)
        self.count.replies += 1

    def _on_sensor(self, m: Any, link: Link) -> None:
        t0 = _perf_ns()
        t = m.time_usec
        gate = self.gate
        if gate.sensor(m):
            self.t_now_us = t
            self.health.last_good_ns = self.last_sensor_ns = gate.last_stream_ns  # arrival
            if not gate.state_fresh_at(t):
                self.count.no_state += 1
                self.reporter.throttled("no_state", WARNING,
                                        "no recent HIL_STATE_QUATERNION: output held")
            elif self.zoh.due(t):
                W = gate.gyro_rates(m)
                nav = gate.nav
                self._update(t, nav.R, nav.q, nav.W if W is None else W)
        self._reply(link, t, FLAG_LOCKSTEP)
        self.ticks.record(_perf_ns() - t0)

    def _on_imu(self, m: Any, link: Link, highres: bool) -> None:
        """Estimator source, lockstep: one IMU sample is one tick (the estimator, maybe an
        update on the latest estimate, the reply)."""
        t0 = _perf_ns()
        t = m.time_usec
        imu = self.imu
        if self.gate.sensor(m):
            self.t_now_us = t
            if imu.sample(m, highres):
                now = self.last_sensor_ns = self.gate.last_stream_ns  # its arrival
                est = imu.est
                if est.aligned:
                    self.health.last_good_ns = now
                    if self.zoh.due(t):
                        self._update(t, est.R, est.q, est.rate)
                elif self.armed:
                    self.count.no_state += 1  # no usable estimate: output held
                    self.reporter.throttled("no_est", WARNING,
                                            "estimator not aligned: output held")
        self._reply(link, t, FLAG_LOCKSTEP)
        self.ticks.record(_perf_ns() - t0)

    # -- dispatch -------------------------------------------------------------------------

    def feed(self, link: Link, msg: Any) -> None:
        """Handle one message as if it had just arrived on ``link`` (the loop's sim or GCS
        link): the public seam for driving a loop without sockets (tests, tools/fuzz_fcu).

        Lockstep, a HIL_SENSOR on the sim link is one tick and is answered on that link at
        once; in real time it only updates the state. Replies to the GCS and PARAM_VALUEs go
        out through the links' ``send``. An exception from a handler is caught, counted
        (``count.handler_errors``) and reported, never raised: defence in depth (the
        handlers check their input, the fuzz tests keep it so). Call ``service()`` for the
        work between ticks (failsafe, parameter lists, telemetry, reports)."""
        try:
            self._handle(msg, link)
        except Exception as exc:  # the loop must survive any message
            self.count.handler_errors += 1
            self.reporter.throttled("handler", CRITICAL, f"{msg.get_type()} from {link.name} "
                                    f"could not be handled ({type(exc).__name__}): ignored")

    def _handle(self, m: Any, link: Link) -> None:
        mid = m._header.msgId  # not m.id: HIL_SENSOR and STATUSTEXT have an "id" field
        if mid in SIM_IDS and link is not self.sim:
            return  # simulator messages count only from the simulator link
        if self._use_est and mid in (ID_SENSOR, ID_HIGHRES):
            if self._lockstep:
                self._on_imu(m, link, mid == ID_HIGHRES)
            else:
                self._on_imu_realtime(m, mid == ID_HIGHRES)
        elif mid == ID_SENSOR:
            if self._lockstep:
                self._on_sensor(m, link)
            else:
                self._on_sensor_realtime(m)
        elif mid == ID_STATE:
            if self._use_est:
                self.imu.count.state_ignored += 1  # not used for anything in this mode
            else:
                self._on_state(m)
        elif mid == ID_HEARTBEAT:
            if link is self.sim and self.schedule.sim_heartbeat_due(time.monotonic_ns()):
                self._send_sim_heartbeat()
        elif mid in PARAM_IDS:
            for r in self.params.handle(m, origin=link):
                self._broadcast(r, link)
        elif mid in COMMAND_IDS:
            for r in self.commands.handle(m, self.t_now_us):
                link.send(r)  # the ACK (and what was asked for) to the sender's link
            while self.commands.broadcast:
                self._broadcast(self.commands.broadcast.pop(0), link)

    def _broadcast(self, msg: Any, origin: Link | None) -> None:
        if self.gcs is not None:
            self.gcs.send(msg)
        if origin is not None and origin is not self.gcs:
            origin.send(msg)

    def _heartbeat(self) -> Any:
        return telemetry.heartbeat(self.armed, self.refs.mode, self.health.failsafe)

    def attitude(self) -> telemetry.Attitude | None:
        """The attitude to report: the estimate once aligned (estimator source), or what the
        last control update used (state source); None before."""
        if self._use_est:
            est = self.imu.est
            t = est.t_us
            return telemetry.Attitude(t, est.q, est.rate) if est.aligned and t is not None \
                else None
        s = self.snapshot
        return None if s is None else telemetry.Attitude(s.t_us, s.q, s.Omega)

    def _produce(self, mid: int) -> Any | None:
        """A streamed message (fcu.telemetry.STREAMED) now; None when there is nothing to
        report yet (the attitude before alignment / the first update, the control messages
        before the first update, the estimator's in the state source)."""
        if mid == ID_HEARTBEAT:
            return self._heartbeat()
        if mid in telemetry.ATTITUDE_IDS:
            a = self.attitude()
            return None if a is None else telemetry.attitude_message(mid, a)
        if mid in telemetry.ESTIMATOR_IDS:
            est = self.imu.est
            t = est.t_us
            if not self._use_est or t is None:
                return None
            return telemetry.estimator_message(mid, t, est.aligned, est.degraded,
                                               est.accel_disagree, est.bias)
        if self.snapshot is None:
            return None
        return telemetry.stream_message(mid, self.snapshot, self.cfg.fmax, self.armed,
                                        self.t_now_us)

    def _send_sim_heartbeat(self) -> None:
        self.sim.send(self._heartbeat())
        self.schedule.sim_heartbeat_sent(time.monotonic_ns())

    # -- the service pass -----------------------------------------------------------------

    def service(self) -> None:
        """Everything but the tick; bounded work."""
        now = time.monotonic_ns()
        gcs = self.gcs
        if gcs is not None:
            for m in gcs.recv():
                self.feed(gcs, m)
        if self.health.failsafe_trips(now, self.armed, self.cfg.failsafe_us):
            self.armed = False
            self.controls = ZERO4
        if self._use_est:
            self.est_watch.check(self.armed)
        origin, values = self.params.next_list_values()
        for v in values:
            self._broadcast(v, origin)
        if gcs is not None:
            for st in self.reporter.pop_statustexts(4):
                gcs.send(st)
            for mid in telemetry.STREAM_IDS:  # each at its own interval (SET_MESSAGE_INTERVAL)
                if self.schedule.due(mid, now):
                    msg = self._produce(mid)
                    if msg is not None:
                        gcs.send(msg)
        else:
            self.reporter.statustexts.clear()
        self._reconnect_sim(now)
        if gcs is not None and self.schedule.due(ID_HEARTBEAT, now):
            gcs.send(self._heartbeat())
        if self.schedule.heartbeat_due(now) and self.sim.is_open:
            self.sim.send(self._heartbeat())
        self.health.report_links((self.sim, gcs))
        self.health.report_overruns()
        self.gc_pacer.collect_if_due()
        if self.opt.realtime:
            alert = self.period.alert()
            if alert is not None:
                self.reporter.throttled("timing", WARNING, alert)
            if gcs is not None and now >= self._next_timing_ns:
                self._next_timing_ns = now + 1_000_000_000
                for m in telemetry.timing_messages(self.period.window(), self.t_now_us // 1000):
                    gcs.send(m)

    def _reconnect_sim(self, now_ns: int) -> None:
        """A closed sim link (TCP) is connected again, one try a second."""
        if self.sim.is_open or self.reconnect is None or now_ns < self._next_reconnect:
            return
        self._next_reconnect = now_ns + 1_000_000_000
        tr = self.reconnect()
        if tr is not None:
            self.sim.transport = tr
            self.sim.parser._reset()
            self.reporter.event(INFO, "simulator link connected again")
            self._send_sim_heartbeat()

    # -- run ------------------------------------------------------------------------------

    def run(self) -> dict[str, Any]:
        """Run until ``running`` is cleared (a signal handler does it); the statistics."""
        if self.sim.is_open:
            self._send_sim_heartbeat()
        # Embedded style: what exists at start never moves again (frozen), and the cyclic
        # collector runs only in the service pass, never inside a tick.
        if self.opt.realtime and self.opt.rt is not None:
            self._apply_rt(self.opt.rt)
        self.gc_pacer.start()
        try:
            if self.opt.realtime:
                self._run_realtime()
            else:
                self._run_lockstep()
        finally:
            self.armed = False
            self.gc_pacer.stop()
        return self.summary()

    def _apply_rt(self, opts: RtOptions) -> None:
        """SCHED_FIFO, pinning and mlockall for the loop's thread (threads started earlier,
        the outbox writers, keep their normal priority); every refusal reported."""
        report = apply(opts)
        self.rt_report = report
        for line in report.refusals:
            self.reporter.event(WARNING, line)
        for line in report.notes:
            self.reporter.log(line)
        self.reporter.log(report.summary_line())

    def _run_lockstep(self) -> None:
        sim = self.sim
        others = [self.gcs] if self.gcs is not None else []
        service_ns = int(self.opt.service_period_s * 1e9)
        next_service = 0
        spin = self.opt.spin_s
        clock = time.monotonic_ns
        feed = self.feed
        while self.running:
            now = clock()
            busy = now - self.last_rx_ns < 5_000_000
            timeout = max(0.0, (next_service - now) * 1e-9)
            msgs = sim.poll(min(timeout, 0.05), spin if busy else 0.0, others)
            if msgs:
                self.last_rx_ns = clock()
                for m in msgs:
                    feed(sim, m)
            if clock() >= next_service:
                self.service()
                next_service = clock() + service_ns

    # -- real time ------------------------------------------------------------------------

    def _on_sensor_realtime(self, m: Any) -> None:
        if self.gate.sensor(m):
            self.health.last_good_ns = self.last_sensor_ns = time.monotonic_ns()
            W = self.gate.gyro_rates(m)
            if W is not None:
                self._gyro_W = W

    def _on_imu_realtime(self, m: Any, highres: bool) -> None:
        """Estimator source, real time: the sample into the estimator (the tick flies the
        latest estimate)."""
        if self.gate.sensor(m) and self.imu.sample(m, highres):
            now = self.last_sensor_ns = time.monotonic_ns()
            if self.imu.est.aligned:
                self.health.last_good_ns = now

    def _tick_realtime(self, t_us: int) -> None:
        t0 = time.perf_counter_ns()
        self.t_now_us = t_us
        now = time.monotonic_ns()
        if self._use_est:
            est = self.imu.est
            last = self.last_sensor_ns
            if est.aligned and last is not None and now - last <= STALE_STATE_US * 1000:
                self.zoh.due(t_us)
                self._update(t_us, est.R, est.q, est.rate)
            else:
                self.count.no_state += 1
        elif self.gate.state_fresh_now(now):
            self.zoh.due(t_us)
            W = self._gyro_W
            nav = self.gate.nav
            self._update(t_us, nav.R, nav.q, nav.W if W is None else W)
        else:
            self.count.no_state += 1
        self.ticks.record(time.perf_counter_ns() - t0)

    def _drain(self) -> None:
        for m in self.sim.recv():
            self.feed(self.sim, m)

    def _run_realtime(self) -> None:
        """Fixed period Ts of wall time on absolute deadlines (fcu.rt_clock: no drift).

        Each period: serve the links in select until ``spin_s`` before the wake-up, spin to it,
        run the law on the latest sample (the tick), spin to the send instant ``tick_lead_s``
        after the wake-up, and send HIL_ACTUATOR_CONTROLS there; then the service pass. The
        output therefore leaves on the grid t0 + k Ts + lead whatever the tick took (as long as
        it took less than the lead), and the output's own period error is what ``period``
        reports (``wake`` reports the wake-ups). Overrun deadlines are skipped and counted as
        missed periods."""
        others = [self.gcs] if self.gcs is not None else []
        links = [self.sim, *others]
        wake = Deadline(self.cfg.ts_us * 1000, int(self.opt.spin_s * 1e9),
                        stats=self.wake_stats)
        t_origin = wake.t0_ns
        lead_ns = int(self.opt.tick_lead_s * 1e9)
        clock = time.monotonic_ns
        out = self.period
        stall_ns = out.stall_ns

        def idle(seconds: float) -> None:
            if wait_readable(links, seconds):
                self._drain()
                if self.gcs is not None:
                    for m in self.gcs.recv():
                        self.feed(self.gcs, m)

        while self.running:
            period_ns = self.cfg.ts_us * 1000 if self.pending is None else \
                self.pending.ts_us * 1000
            if period_ns != wake.period_ns:
                wake.retime(period_ns)
                out.restart()
            missed = self.wake_stats.missed
            wake.wait(idle)
            if not self.running:
                return
            if self.wake_stats.missed != missed:
                out.add_missed(self.wake_stats.missed - missed)
            self._drain()
            t_us = (wake.wake_ns - t_origin) // 1000
            self._tick_realtime(t_us)
            send_at = wake.deadline_ns + lead_ns
            now = prev = clock()
            while now < send_at:  # spin to the send instant; a long gap is a host stall
                now = clock()
                if now - prev > stall_ns:
                    out.add_gap(now - prev)
                prev = now
            self._reply(self.sim, t_us, 0)
            out.record(clock(), send_at, period_ns)
            self.service()

    # -- report ---------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """Counters and timing, for the exit report (JSON-ready)."""
        out: dict[str, Any] = {
            "mode": "realtime" if self.opt.realtime else "lockstep",
            "attitude_source": self.opt.attitude_source,
            "ts_ms": self.cfg.ts_us / 1e3,
            "armed": self.armed,
            "reference": self.refs.mode.name,
            "counters": vars(self.count).copy(),
            "tick": self.ticks.summary(),
            "sim_link": self.sim.stats.as_dict(),
            "params": self.params.stats(),
            "commands_unsupported": self.commands.unsupported,
            "commands_denied": self.commands.denied,
            "arm_block": self.arm_block,
            "statustext_dropped": self.reporter.dropped,
            "last_sensor_time_us": self.last_t,
        }
        if self.gcs is not None:
            out["gcs_link"] = self.gcs.stats.as_dict()
        if self.opt.realtime:
            out["period"] = self.period.summary()
            out["wake"] = self.wake_stats.summary()
            out["rt"] = self.rt_report.as_json() if self.rt_report is not None else None
        out["gc"] = self.gc_pacer.as_json()
        if self._use_est:
            out["estimator"] = self.imu.summary()
        return out
