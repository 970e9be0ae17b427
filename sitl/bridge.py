"""The plant behind the lockstep contract (docs/architecture.md): our SITL flown over MAVLink.

One run (``LinkSession.run(spec)``, the same signature as ``sitl.runner.run``) steps the same
plant, navigation, disturbance and IMU models as the in-process runner, with the controller
replaced by the link. At every sensor time t (the sensor period, default 1 ms, a whole number
of plant steps):

1. if t reaches the next multiple of the run's Ts (fcu.math.sampling.ZeroOrderHold, the rule the
   fcu samples with), the navigation draws a new measurement (R_bar, Omega_bar) of the true
   state; it is held in between. So the fcu samples exactly the draws the in-process
   controller does, and a run over the link reproduces the in-process run of the same seed
   (to float32 rounding of the MAVLink fields);
2. the plant sends HIL_STATE_QUATERNION (the navigation output) then HIL_SENSOR (id 0,
   the synthesised IMU, fields_updated 0x1FFF), in one datagram, as system 1 component 51.
   HIL_STATE_QUATERNION goes out when the navigation output changes (and at least every
   20 ms of sensor time; ``state_every_sample`` sends it with every HIL_SENSOR): a held
   output sent again tells the fcu nothing and costs a decode on each side;
3. it waits for the HIL_ACTUATOR_CONTROLS with that time_usec, re-sending the same frames
   (signed: packed again, with a fresh signature timestamp) after the reply timeout (and
   saying so on stderr), giving up after ``give_up_s``. The reply timeout follows from the
   fcu's failsafe timeout FCU_FS_MS (``ReplyTimer``: read from the fcu before arming, else the
   default of fcu.mavlink.parameters): at most FCU_FS_MS / RESENDS_PER_FAILSAFE, at least
   MIN_REPLY_TIMEOUT_S, else srtt + 4 rttvar of the measured round trips (first-try replies
   only); each re-send carries the last HIL_STATE_QUATERNION too (the keep-alive: a valid
   state refreshes the fcu's failsafe clock, a repeated HIL_SENSOR does not); after FCU_FS_MS
   without a reply the re-sends back off (doubling, to BACKOFF_MAX_S);
4. controls[0..3] (u in [0, 1], F = Fmax u^2) are held over the plant steps to the next
   sensor time (the disturbance torque is drawn per plant step, as in-process).

Before streaming, the session waits for the fcu's HEARTBEAT (sending its own, type GENERIC,
autopilot INVALID, every 0.5 s), uploads the run's parameter set (gains, Ts, law, design
problem, vehicle, flip timing; fcu.mavlink.param_client over the same link), selects the fcu
reference that matches the run's (HOLD or FLIP, MAV_CMD_DO_SET_MODE) and arms it
(MAV_CMD_COMPONENT_ARM_DISARM); after the run it disarms. Successive runs of one session
continue the sensor clock (each starts on a multiple of its Ts), since an fcu refuses time
that goes backwards. A disarmed reply after the plant armed the fcu (its failsafe, or a
ground-station disarm) ends the run: outcome FAILSAFE (sitl.metrics), the summary's
``failsafe`` says when and, as far as the plant can tell, why. The result is a
``sitl.runner.RunResult`` with the runner's summary:
the true errors are the plant's; the per-update records use what the plant knows (the
measurement, the controls the fcu answered, the wrench they produce; "saturated" means a
control at 0 or 1).

Not over the link: the altitude-hold PID (it needs the true height; the fcu commands hover
thrust) and references the fcu has no mode for (Euler steps, stick scripts).

The lockstep stream is the MAVLink controller side (``LinkSide``) of the one simulation loop,
sitl.loop, which the in-process runner flies too. This module is a library: the command line
(``python -m sitl run SCENARIO (--udp HOST:PORT | --tcp-listen [HOST:]PORT | --spawn-fcu)
...``) is sitl.cli. Entry points: ``open_session(...)``, ``run_udp(...)``,
``run_tcp_listen(...)``, ``run_scenario(...)``, ``spawn_fcu``/``stop_fcu``/``free_udp_port``.

Parameter names read here (strings of fcu.mavlink.parameters): ATT_ROBUST in ``params_for``;
FLP_T1_S, FLP_T2_S, ATT_DWDMAX_DPS2, ATT_WDMAX_DPS in ``fcu_mode_for``/``params_for``.
"""

from __future__ import annotations

import functools
import json
import math
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcu.math.laws import Command, attitude_errors
from fcu.math.quat import mat_to_quat
from fcu.math.units import G0
from fcu.math.vec import Mat3, Vec3
from fcu.mavlink import param_client, parameters
from fcu.mavlink.link import Link, LinkError, open_link, parse_endpoint
from fcu.mavlink.tlog import TlogWriter
from fcu.setpoints import RefMode
from sitl import estimation
from sitl.imu import FIELDS_RESET
from sitl.loop import Halt, PlantSide, UpdateRecord, new_record, simulate
from sitl.lossy_link import ImpairedTransport, Impairment
from sitl.metrics import Outcome
from sitl.navigation import Imu, ImuSample, Measurement
from sitl.plant import Forces, PlantConfig, PlantState
from sitl.references import AttitudeHold, PitchFlips
from sitl.runner import RunError, RunResult, RunSpec, finish_run
from sitl.scenarios import Options, Scenario, ScenarioResult

SYSTEM, COMPONENT = 1, 51
ID_ACT = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
ID_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
ID_STATUSTEXT = mavlink.MAVLINK_MSG_ID_STATUSTEXT
#: Stand phase over the link: sensor time between two arming requests, us.
ARM_RETRY_US = 250_000
HOME = (-34.6176, -58.3683, 25.0)  # lat, lon (deg), alt (m): FIUBA, Buenos Aires
EARTH_R = 6_378_137.0  # m
STATE_KEEPALIVE_US = 20_000  # HIL_STATE_QUATERNION at least this often (sensor time)
#: The automatic reply timeout is at most FCU_FS_MS / RESENDS_PER_FAILSAFE: that many re-sends
#: fit in the fcu's failsafe timeout before it would trip.
RESENDS_PER_FAILSAFE = 10
MIN_REPLY_TIMEOUT_S = 0.010  # the automatic reply timeout's floor (scheduling on a busy host)
BACKOFF_MAX_S = 0.5  # re-send period once FCU_FS_MS has passed without a reply
BASE_ROUND_TRIP_S = 0.002  # expected round trip before one is measured, without impairments
FS_MS_NAME = "FCU_FS_MS"
_SENSOR_FIELDS = tuple(mavlink.MAVLink_hil_sensor_message.fieldnames)  # == ImuSample._fields
Log = Callable[[str], None]


class BridgeError(RuntimeError):
    """The link run cannot go on (no fcu, refused set-up, no answers); one line."""


class Stopped(Exception):  # noqa: N818 - a request, not an error
    """SIGINT or SIGTERM asked the session to stop."""


@dataclass
class BridgeOptions:
    """How the plant talks to the fcu (times in seconds)."""

    sensor_rate_hz: float = 1000.0
    reply_timeout_s: float | None = None  # None: automatic (ReplyTimer), else fixed
    failsafe_ms: float | None = None  # None: read FCU_FS_MS from the fcu (else the default)
    give_up_s: float = 30.0
    handshake_timeout_s: float = 30.0
    configure: bool = True  # upload the run's parameters and select the reference
    arm: bool = True
    spin_s: float = 0.001
    state_every_sample: bool = False  # else HIL_STATE_QUATERNION when the navigation updates
    log: Log = field(default=lambda text: print(f"sitl: {text}", file=sys.stderr, flush=True))


@dataclass
class BridgeStats:
    """Link-level counters of a session."""

    sensor_messages: int = 0
    resends: int = 0
    stale_replies: int = 0  # replies for an earlier time_usec (after a re-send)
    bad_replies: int = 0  # non-finite controls (the last good ones were kept)
    disarmed_replies: int = 0
    keepalives: int = 0  # re-sends that carried the last HIL_STATE_QUATERNION along
    max_resends_one_sample: int = 0
    longest_reply_wait_ms: float = 0.0  # the longest wait for one sample's reply
    longest_reply_gap_ms: float = 0.0  # the longest wall time between two replies, armed
    reply_timeout_ms: float = 0.0  # the reply timeout at the end (automatic: it adapts)
    fcu_fs_ms: float = 0.0  # the fcu's failsafe timeout the timeout follows from
    fcu_fs_source: str = ""  # "fcu" (PARAM_VALUE), "default" or "option"
    wall_link_s: float = 0.0


def default_failsafe_ms() -> float:
    """FCU_FS_MS's default (fcu.mavlink.parameters), ms."""
    return float(parameters.BY_NAME[FS_MS_NAME].default)


def expected_round_trip_s(impair: Impairment | None) -> float:
    """One lockstep round trip as expected before any is measured, s: BASE_ROUND_TRIP_S plus
    the delay the impairments add (delay + jitter; a reordered datagram is held 2 d + 1 ms
    more)."""
    if impair is None:
        return BASE_ROUND_TRIP_S
    d = (impair.delay_ms + impair.jitter_ms) * 1e-3
    if impair.reorder_pct > 0.0:
        d = 3.0 * d + 1e-3
    return BASE_ROUND_TRIP_S + d


class ReplyTimer:
    """The lockstep reply timeout, from the fcu's failsafe timeout and the round trip.

    Automatic (``fixed_s`` None): ``min(cap, max(MIN_REPLY_TIMEOUT_S, srtt + 4 rttvar))`` with
    cap = FCU_FS_MS / RESENDS_PER_FAILSAFE, srtt/rttvar the smoothed round trip and its mean
    deviation (RFC 6298 gains 1/8, 1/4), started from the expected round trip and updated with
    replies answered without a re-send (Karn). Fixed: ``fixed_s`` (a warning when above the
    cap). Either way, once FCU_FS_MS has passed without a reply, ``backoff`` doubles the
    re-send period to BACKOFF_MAX_S (the fcu has failed safe by then if armed)."""

    def __init__(self, fs_ms: float, expected_rtt_s: float, fixed_s: float | None = None
                 ) -> None:
        self.fs_s = fs_ms * 1e-3
        self.cap_s = self.fs_s / RESENDS_PER_FAILSAFE
        self.fixed_s = fixed_s
        self.srtt = expected_rtt_s
        self.rttvar = expected_rtt_s / 2.0
        self.timeout_s = self._compute()

    def _compute(self) -> float:
        if self.fixed_s is not None:
            return self.fixed_s
        return min(self.cap_s, max(MIN_REPLY_TIMEOUT_S, self.srtt + 4.0 * self.rttvar))

    def observe(self, rtt_s: float) -> None:
        """A reply that came without a re-send, rtt_s after the send (once per reply: the
        automatic timeout is updated in place, ``_compute``'s formula written out)."""
        srtt = self.srtt
        err = rtt_s - srtt
        self.srtt = srtt = srtt + 0.125 * err
        self.rttvar = var = self.rttvar + 0.25 * (abs(err) - self.rttvar)
        if self.fixed_s is None:  # min(cap, max(MIN_REPLY_TIMEOUT_S, srtt + 4 rttvar))
            t = srtt + 4.0 * var
            lo = t if t > MIN_REPLY_TIMEOUT_S else MIN_REPLY_TIMEOUT_S
            self.timeout_s = lo if lo < self.cap_s else self.cap_s

    def backoff(self, waited_s: float, period_s: float) -> float:
        """The next re-send period after waiting waited_s with period period_s."""
        if waited_s < self.fs_s:
            return self.timeout_s
        return min(BACKOFF_MAX_S, max(period_s * 2.0, self.timeout_s))

    def warnings(self) -> list[str]:
        """One-line warnings about a timeout the failsafe leaves no room for."""
        fs_ms = self.fs_s * 1e3
        out = []
        if self.fixed_s is not None and self.fixed_s > self.cap_s:
            out.append(f"--reply-timeout {self.fixed_s:g} s is more than FCU_FS_MS / "
                       f"{RESENDS_PER_FAILSAFE} = {self.cap_s:g} s: a few lost datagrams in a "
                       f"row can outlast the fcu's failsafe ({fs_ms:g} ms); use "
                       "--reply-timeout auto")
        if self.srtt * RESENDS_PER_FAILSAFE > self.fs_s:
            out.append(f"FCU_FS_MS {fs_ms:g} ms is less than {RESENDS_PER_FAILSAFE} expected "
                       f"round trips ({self.srtt * 1e3:.1f} ms each): the fcu may fail safe "
                       "on this link")
        return out


class StopFlag:
    """Set by SIGINT/SIGTERM (``install``) or by a caller; checked by the session."""

    def __init__(self) -> None:
        self.set = False

    def install(self) -> None:
        def handler(signum: int, frame: Any) -> None:
            self.set = True

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)


# --------------------------------------------------------------------------------------------
# What the fcu must fly for a run
# --------------------------------------------------------------------------------------------

def fcu_mode_for(spec: RunSpec) -> tuple[RefMode, dict[str, float]]:
    """The fcu reference mode that flies spec.reference, and the parameters it needs
    (BridgeError for references the fcu cannot fly)."""
    ref = spec.reference
    if isinstance(ref, AttitudeHold) and all(
            abs(a - b) < 1e-12 for a, b in zip(ref.Rd, (1, 0, 0, 0, 1, 0, 0, 0, 1),
                                               strict=True)):
        return RefMode.HOLD, {}
    if isinstance(ref, PitchFlips):
        ms = sorted(ref.manoeuvres, key=lambda m: m.start_s)
        ok = (1 <= len(ms) <= 2 and abs(ms[0].angle - 2 * math.pi) < 1e-9
              and (len(ms) == 1 or abs(ms[1].angle + 2 * math.pi) < 1e-9)
              and len({(m.dOmegad_max, m.Omegad_max) for m in ms}) == 1)
        if ok:
            m0 = ms[0]
            wd = math.degrees(m0.Omegad_max) if math.isfinite(m0.Omegad_max) else 1e5
            return RefMode.FLIP, {"FLP_T1_S": m0.start_s,
                                  "FLP_T2_S": ms[1].start_s if len(ms) == 2 else -1.0,
                                  "ATT_DWDMAX_DPS2": math.degrees(m0.dOmegad_max),
                                  "ATT_WDMAX_DPS": wd}
    raise BridgeError(f"reference {ref.describe().get('kind')!r}: the fcu has no mode that "
                      "flies it (over the link: attitude hold at Rd = I, or a flip and "
                      "back-flip of 360 deg)")


def check_flyable(spec: RunSpec) -> None:
    """BridgeError unless the fcu can fly spec as the in-process runner does."""
    if spec.altitude_hold:
        raise BridgeError("the altitude-hold PID runs in-process only (it needs the true "
                          "height); over the link the fcu commands hover thrust")
    fcu_mode_for(spec)


def params_for(spec: RunSpec) -> dict[str, float]:
    """The fcu parameters that make it fly spec as the in-process runner does (gains, Ts,
    law, design problem, vehicle, flip timing); the fcu's own settings (failsafe timeout,
    stick scales) are left as they are."""
    v = parameters.design_values(spec.gains, spec.ts_us / 1e3, spec.problem, spec.vehicle)
    v["ATT_ROBUST"] = 1.0 if spec.law == "robust" else 0.0
    _, extra = fcu_mode_for(spec)
    for k, x in extra.items():
        if k in ("ATT_DWDMAX_DPS2", "ATT_WDMAX_DPS") and abs(x - v[k]) > 1e-9 * max(1.0, x):
            raise BridgeError(f"the flip's limits differ from the design problem's ({k} "
                              f"{x:g} vs {v[k]:g}): the fcu flies the flip at the mode's")
        v[k] = x
    return {k: float(x) for k, x in v.items()}


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------

def _i16(x: float) -> int:
    return int(max(-32767, min(32767, round(x))))


def state_message(t_us: int, R_bar: Any, Omega_bar: Vec3, p: Vec3, v: Vec3,
                  f_body: Vec3) -> Any:
    """HIL_STATE_QUATERNION: measured attitude and rate, position from home (flat earth),
    velocity (cm/s), specific force (mG)."""
    q = mat_to_quat(R_bar)
    lat = HOME[0] + math.degrees(p[0] / EARTH_R)
    lon = HOME[1] + math.degrees(p[1] / (EARTH_R * math.cos(math.radians(HOME[0]))))
    alt_mm = int(round((HOME[2] - p[2]) * 1000.0))
    k = 1000.0 / G0
    spd = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) * 100.0
    return mavlink.MAVLink_hil_state_quaternion_message(
        t_us, q, Omega_bar[0], Omega_bar[1], Omega_bar[2], int(round(lat * 1e7)),
        int(round(lon * 1e7)), alt_mm, _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100),
        int(min(65535, spd)), int(min(65535, spd)), _i16(f_body[0] * k), _i16(f_body[1] * k),
        _i16(f_body[2] * k))


def heartbeat() -> Any:
    """The plant's HEARTBEAT: type GENERIC, autopilot INVALID (docs/architecture.md)."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GENERIC,
                                             mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _next_multiple(t: int, step: int) -> int:
    return -(-t // step) * step


# --------------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------------

class LinkSession:
    """One link to one fcu: handshake, set-up, runs, disarm."""

    def __init__(self, link: Link, options: BridgeOptions | None = None,
                 stop: StopFlag | None = None, tlog: TlogWriter | None = None) -> None:
        self.link = link
        self.tlog = tlog
        self._last_ts_us = 1
        self.opt = options or BridgeOptions()
        self.stop = stop or StopFlag()
        self.stats = BridgeStats()
        self.fcu: tuple[int, int] | None = None
        self.t_next_us = 0  # the sensor clock continues across runs
        self.armed = False  # the plant armed the fcu (a disarmed reply is then a FAILSAFE)
        self.texts: list[str] = []  # STATUSTEXTs seen on the link since the last arming
        tr = link.transport
        self._expected_rtt_s = expected_round_trip_s(
            tr.imp if isinstance(tr, ImpairedTransport) else None)
        self.timer = ReplyTimer(self.opt.failsafe_ms or default_failsafe_ms(),
                                self._expected_rtt_s, self.opt.reply_timeout_s)
        self._last_reply_t: float | None = None
        self._warned: set[str] = set()
        rate = self.opt.sensor_rate_hz
        if not (math.isfinite(rate) and 0.0 < rate <= 1e6):
            raise RunError(f"sensor rate {rate!r} Hz: expected 0 < rate <= 1e6")
        self.sensor_us = round(1e6 / rate)
        if abs(1e6 / rate - self.sensor_us) > 1e-6:
            raise RunError(f"sensor rate {rate:g} Hz is not a whole number of microseconds")

    # -- set-up ---------------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self.stop.set:
            raise Stopped()

    def handshake(self) -> tuple[int, int]:
        """Wait for the fcu's HEARTBEAT (sending ours every 0.5 s); its (system, component)."""
        if self.fcu is not None:
            return self.fcu
        end = time.monotonic() + self.opt.handshake_timeout_s
        self.opt.log(f"waiting for the fcu's HEARTBEAT on {self.link.name}")
        next_hb = 0.0
        while time.monotonic() < end:
            self._check_stop()
            if time.monotonic() >= next_hb:
                self.link.send(heartbeat())
                next_hb = time.monotonic() + 0.5
            for m in self.link.poll(0.1, 0.0):
                if m._header.msgId == ID_HEARTBEAT and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                    self.fcu = (m.get_srcSystem(), m.get_srcComponent())
                    self.opt.log(f"fcu {self.fcu[0]}/{self.fcu[1]} is there")
                    return self.fcu
        raise BridgeError(f"no fcu HEARTBEAT within {self.opt.handshake_timeout_s:g} s")

    def command(self, cmd: int, *params: float, tries: int = 10, stoppable: bool = True
                ) -> int:
        """COMMAND_LONG to the fcu; the COMMAND_ACK result (BridgeError without one)."""
        ts, tc = self.handshake()
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            if stoppable:
                self._check_stop()
            self.link.send(mavlink.MAVLink_command_long_message(ts, tc, cmd, confirmation, *p))
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                for m in self.link.poll(0.05, 0.0):
                    if m._header.msgId == ID_ACK and m.command == cmd:
                        return int(m.result)
        raise BridgeError(f"no COMMAND_ACK for command {cmd} after {tries} tries")

    def read_param(self, name: str, tries: int = 3, wait_s: float = 0.3) -> float | None:
        """One parameter of the fcu (PARAM_REQUEST_READ by name); None without an answer."""
        ts, tc = self.handshake()
        for _ in range(tries):
            self._check_stop()
            self.link.send(mavlink.MAVLink_param_request_read_message(ts, tc, name.encode(),
                                                                      -1))
            end = time.monotonic() + wait_s
            while time.monotonic() < end:
                for m in self.link.poll(0.05, 0.0):
                    if m._header.msgId == mavlink.MAVLINK_MSG_ID_PARAM_VALUE and \
                            str(m.param_id).rstrip("\x00") == name:
                        v = float(m.param_value)
                        return v if math.isfinite(v) else None
        return None

    def follow_failsafe(self) -> None:
        """Set the reply timer from the fcu's FCU_FS_MS (the option, the fcu's PARAM_VALUE,
        else the default), keeping the round trips measured so far; warn (once) when it
        leaves the link no room."""
        st = self.stats
        if self.opt.failsafe_ms is not None:
            fs, src = float(self.opt.failsafe_ms), "option"
        else:
            got = self.read_param(FS_MS_NAME)
            if got is not None and got > 0.0:
                fs, src = got, "fcu"
            else:
                fs, src = default_failsafe_ms(), "default"
                self._warn_once(f"the fcu did not answer for {FS_MS_NAME}: the reply timeout "
                                f"follows its default {fs:g} ms")
        old = self.timer
        self.timer = ReplyTimer(fs, self._expected_rtt_s, self.opt.reply_timeout_s)
        self.timer.srtt, self.timer.rttvar = old.srtt, old.rttvar
        self.timer.timeout_s = self.timer._compute()
        st.fcu_fs_ms, st.fcu_fs_source = fs, src
        st.reply_timeout_ms = self.timer.timeout_s * 1e3
        for w in self.timer.warnings():
            self._warn_once(w)

    def _warn_once(self, text: str) -> None:
        if text not in self._warned:
            self._warned.add(text)
            self.opt.log(text)

    def _armed_now(self) -> None:
        self.armed = True
        self.texts.clear()
        self._last_reply_t = None

    def configure(self, spec: RunSpec) -> None:
        """Upload spec's parameters, select its reference, follow the fcu's failsafe timeout
        and arm (as the options say)."""
        mode, _ = fcu_mode_for(spec)
        if self.opt.configure:
            values = params_for(spec)
            rep = param_client.upload(self.link, values, self.handshake(),
                                      heartbeat_timeout_s=self.opt.handshake_timeout_s)
            if not rep.ok:
                raise BridgeError("the fcu refused the run's parameters: "
                                  + "; ".join(param_client.describe(rep)))
            r = self.command(mavlink.MAV_CMD_DO_SET_MODE,
                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))
            if r != mavlink.MAV_RESULT_ACCEPTED:
                raise BridgeError(f"the fcu refused reference {mode.name} (result {r})")
        self.follow_failsafe()
        if self.opt.arm and not estimation.uses_estimator(spec.nav):
            r = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if r != mavlink.MAV_RESULT_ACCEPTED:
                raise BridgeError(f"the fcu refused to arm (result {r})")
            self._armed_now()

    def try_arm(self) -> tuple[int, list[str]]:
        """One arming request (COMMAND_LONG ARM, one try of 0.5 s): the COMMAND_ACK result and
        the STATUSTEXTs that came with it (BridgeError without an ACK)."""
        texts: list[str] = []
        ts, tc = self.handshake()
        self._check_stop()
        self.link.send(mavlink.MAVLink_command_long_message(
            ts, tc, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0))
        end = time.monotonic() + 0.5
        result: int | None = None
        while time.monotonic() < end:
            for m in self.link.poll(0.05, 0.0):
                mid = m._header.msgId
                if mid == ID_STATUSTEXT:
                    texts.append(str(m.text).rstrip("\x00"))
                elif mid == ID_ACK and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    result = int(m.result)
            if result is not None:
                if result == mavlink.MAV_RESULT_ACCEPTED:  # nothing to explain: no grace
                    return result, texts
                # the STATUSTEXT that explains a refusal may follow the ACK: a short grace
                for m in self.link.poll(0.02, 0.0):
                    if m._header.msgId == ID_STATUSTEXT:
                        texts.append(str(m.text).rstrip("\x00"))
                return result, texts
        raise BridgeError("no COMMAND_ACK for the arming request")

    def disarm(self) -> None:
        """Disarm the fcu (best effort)."""
        self.armed = False
        if self.fcu is None or not self.opt.arm:
            return
        try:
            self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, tries=3, stoppable=False)
        except BridgeError:
            self.opt.log("the fcu did not acknowledge the disarm")

    # -- the lockstep exchange ------------------------------------------------------------

    def _exchange(self, msgs: list[Any], t: int, keepalive: Any = None) -> Any:
        """Send a sample's messages (one datagram) and wait for its HIL_ACTUATOR_CONTROLS,
        re-sending after the reply timeout (``self.timer``): the same frames, or, on a signed
        link, the messages packed again (a signed frame sent twice is a replay, which the fcu
        refuses); ``keepalive`` (the last HIL_STATE_QUATERNION, when msgs has none) goes in
        front of every re-send. STATUSTEXTs that come meanwhile are kept (``texts``)."""
        link, st, timer = self.link, self.stats, self.timer
        frames = link.send_batch(msgs)
        clock = time.perf_counter
        start = clock()
        period = timer.timeout_s
        deadline = start + period
        spin = self.opt.spin_s
        resends = 0
        ka_frames: list[bytes] | None = None
        while True:
            for m in link.poll(max(0.0, deadline - clock()), spin):
                mid = m._header.msgId
                if mid == ID_ACT:
                    if m.time_usec == t:
                        self._replied(clock(), start, resends)
                        if self.stop.set:  # in lockstep every sample is answered: look here
                            raise Stopped()
                        return m
                    st.stale_replies += 1
                elif mid == ID_STATUSTEXT:
                    self.texts = [*self.texts[-19:], str(m.text).rstrip("\x00")]
            if self.stop.set:
                raise Stopped()
            now = clock()
            if now >= deadline:
                if now - start > self.opt.give_up_s:
                    raise BridgeError(f"no HIL_ACTUATOR_CONTROLS for time_usec {t} in "
                                      f"{self.opt.give_up_s:g} s ({resends} re-sends): "
                                      "giving up")
                st.resends += 1
                resends += 1
                n = st.resends
                if n <= 5 or n % 100 == 0:  # a lossy link re-sends often: a sample of them
                    self.opt.log(f"no HIL_ACTUATOR_CONTROLS for time_usec {t} after "
                                 f"{period * 1e3:.3g} ms: re-sending (re-send {n})")
                if keepalive is not None:
                    st.keepalives += 1
                if link.signed:
                    link.send_batch(msgs if keepalive is None else [keepalive, *msgs])
                elif keepalive is None:
                    link.resend(frames)
                else:
                    if ka_frames is None:
                        ka_frames = [link.pack(keepalive), *frames]
                    link.resend(ka_frames)
                period = timer.backoff(now - start, period)
                deadline = now + period

    def _replied(self, now: float, start: float, resends: int) -> None:
        """Book-keeping of a reply at ``now`` to a sample sent at ``start``."""
        st = self.stats
        wait = now - start
        if resends == 0:
            self.timer.observe(wait)
        elif resends > st.max_resends_one_sample:
            st.max_resends_one_sample = resends
        wait_ms = wait * 1e3
        if wait_ms > st.longest_reply_wait_ms:
            st.longest_reply_wait_ms = wait_ms
        last = self._last_reply_t
        if last is not None and self.armed:
            gap = (now - last) * 1e3
            if gap > st.longest_reply_gap_ms:
                st.longest_reply_gap_ms = gap
        self._last_reply_t = now

    def check(self, spec: RunSpec) -> None:
        """Raise (RunError, BridgeError) unless this session can fly spec."""
        spec.validate()
        check_flyable(spec)
        h_us = spec.plant_step_us
        if self.sensor_us % h_us:
            raise RunError(f"sensor period {self.sensor_us} us is not a whole number of plant "
                           f"steps ({h_us} us)")
        if estimation.uses_estimator(spec.nav) and self.sensor_us < 1000:
            raise RunError(f"--nav estimator: the sensor period {self.sensor_us} us is shorter "
                           "than the IMU's 1 ms gyro period (every HIL_SENSOR must carry a "
                           "gyro sample): use --sensor-rate-hz 1000 or less")

    def run(self, spec: RunSpec, progress: Callable[[int, int], None] | None = None
            ) -> RunResult:
        """Fly one run over the link (set-up included); a RunResult like runner.run's."""
        self.check(spec)
        self.configure(spec)
        tr = self.link.transport
        impaired = isinstance(tr, ImpairedTransport)
        try:
            if impaired:
                tr.active = True  # the lockstep stream only, not the set-up
            res = self._fly(spec, progress)
        finally:
            if impaired:
                tr.active = False
            self.disarm()
        self.stats.reply_timeout_ms = self.timer.timeout_s * 1e3
        if impaired:
            res.summary["link"]["impairment"] = tr.imp.describe()
            res.summary["link"]["impaired"] = dict(vars(tr.stats))
        return res

    def _advance_clock(self, spec: RunSpec) -> int:
        """The sensor time (us) at which spec's stream starts; the clock moves past its end.

        A multiple of this run's Ts and of the last one's, so that the fcu's zero-order hold
        (which keeps its grid until Ts changes) updates at the first sample."""
        s_us, h_us = self.sensor_us, spec.plant_step_us
        base = _next_multiple(self.t_next_us, math.lcm(spec.ts_us, s_us, self._last_ts_us))
        self._last_ts_us = spec.ts_us
        n_samples = -(-(spec.duration_us // h_us) // (s_us // h_us))
        self.t_next_us = base + (n_samples + 1) * s_us
        return base

    def _fly(self, spec: RunSpec, progress: Callable[[int, int], None] | None) -> RunResult:
        """The run through sitl.loop with this session's LinkSide; the summary gains 'link'."""
        wall0 = time.perf_counter()
        base = self._advance_clock(spec)

        sides: list[LinkSide] = []

        def side_for(spec: RunSpec, world: PlantSide) -> LinkSide:
            sides.append(LinkSide(self, spec, world, base))
            return sides[-1]

        try:
            # acyclic: a lockstep round trip allocates no reference cycles (a run leaves
            # nothing for gc.collect), so the collector can sleep over the loop
            flight = simulate(spec, side_for, progress, acyclic=True)
        except BaseException:
            self.stats.wall_link_s += time.perf_counter() - wall0
            raise
        self.stats.wall_link_s += flight.wall_s
        res = finish_run(spec, *flight)
        self.stats.reply_timeout_ms = self.timer.timeout_s * 1e3
        res.summary["link"] = {"sensor_rate_hz": 1e6 / self.sensor_us,
                               "time_offset_us": flight.info.get("time_offset_us", base),
                               "reply_timeout": "auto" if self.opt.reply_timeout_s is None
                               else "fixed", **vars(self.stats)}
        res.summary["failsafe"] = sides[-1].failsafe if sides else None
        notes = list(res.summary.get("notes", []))
        if estimation.uses_estimator(spec.nav):
            notes.append("flown over MAVLink by an fcu process (lockstep) on its own attitude "
                         "estimate from HIL_SENSOR (no HIL_STATE_QUATERNION)")
        else:
            notes.append("flown over MAVLink by an fcu process (lockstep); the navigation "
                         "draws at the controller's sample times, as in-process")
        res.summary["notes"] = notes
        return res

    def close(self) -> None:
        """Close the link and the tlog."""
        self.link.close()
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None


def _realistic_imu(cfg: PlantConfig, seed: int) -> Any:
    """The realistic IMU of a run over the link (sitl.estimation.make_imu): compiled
    (sitl.kernels.imu_compiled.CompiledImu: the same samples, bit for bit, about 2 us a
    sample instead of 9-10 in the lockstep's plant side) when numba is installed."""
    imu = estimation.make_imu(cfg, seed)
    try:
        from sitl.kernels.imu_compiled import CompiledImu
    except ImportError:  # pragma: no cover - numba is a dependency of sitl
        return imu
    return CompiledImu(imu.config, seed)


class LinkSide:
    """The MAVLink controller side of the loop (sitl.loop.ControllerSide). At every sensor
    sample (``period_us``: the session's sensor period) HIL_STATE_QUATERNION (when the
    navigation output is fresh, at least every STATE_KEEPALIVE_US of sensor time, or always
    with ``state_every_sample``) and HIL_SENSOR go out in one datagram stamped ``base + t``;
    the HIL_ACTUATOR_CONTROLS answered in lockstep (``LinkSession._exchange``: re-sends,
    time-outs) give the rotor forces held to the next sample (F = Fmax u^2). A non-finite
    answer keeps the last good controls; SIGINT/SIGTERM ends the run (Halt), keeping what was
    flown."""

    def __init__(self, sess: LinkSession, spec: RunSpec, world: PlantSide, base_us: int
                 ) -> None:
        self.period_us: int | None = sess.sensor_us
        self.records: list[UpdateRecord] = []
        self.imu_records: list[ImuSample] = []
        self._sess = sess
        self._plant = world.plant
        self._estimator = estimation.uses_estimator(spec.nav)
        self._imu: Any = (_realistic_imu(world.cfg, spec.seed) if self._estimator
                          else Imu(seed=spec.seed, g=world.cfg.g))
        self._reset_bit = FIELDS_RESET if self._estimator else 0  # the first sample of a run
        self._base = base_us
        self._u: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        # (u, the rotor forces F = Fmax u^2 of u (N)): recomputed only when u changes
        self._F_of = (self._u, self._plant.forces_from_controls(self._u))
        self._t_state = -STATE_KEEPALIVE_US
        self._every_state = sess.opt.state_every_sample
        self._ts_us = spec.ts_us
        self._stand: dict[str, Any] = {}
        self._last_state: Any = None  # the last HIL_STATE_QUATERNION sent (the keep-alive)
        # one HIL_SENSOR message object, refilled per sample (``_sensor``): a frame is packed
        # from it at once, and re-sends within the same exchange pack the same sample
        self._sensor_msg = mavlink.MAVLink_hil_sensor_message(*ImuSample(0, *(0.0,) * 13, 0))
        self.failsafe: dict[str, Any] | None = None  # when and why the fcu disarmed

    def _sensor(self, t_link: int, s: PlantState, accel: Vec3) -> tuple[Any, ImuSample]:
        """HIL_SENSOR at link time t_link (us) for the state s (realistic IMU with nav
        'estimator': its fields_updated, bit 31 on a run's first sample)."""
        sample = self._imu.sample(t_link, s, accel)
        if sample is None:  # cannot happen: sensor period >= the gyro's (LinkSession.check)
            raise BridgeError(f"no IMU sample due at {t_link} us")
        if self._reset_bit:
            sample = sample._replace(fields_updated=sample.fields_updated | self._reset_bit)
            self._reset_bit = 0
        msg = self._sensor_msg
        # the fields in the constructor's order (ImuSample's), set as its __init__ sets them
        msg.__dict__.update(zip(_SENSOR_FIELDS, sample, strict=True))
        return msg, sample

    def _exchange(self, msgs: list[Any], t_link: int, t_us: int, keepalive: Any = None
                  ) -> Any:
        try:
            return self._sess._exchange(msgs, t_link, keepalive)
        except Stopped:
            reason = f"stopped by a signal at t = {t_us / 1e6:g} s"
            self._sess.opt.log(reason)
            raise Halt(None, reason) from None

    def stand(self, s: PlantState, min_us: int) -> None:
        """The stand phase over the link (sitl.estimation): HIL_SENSOR of the held plant s in
        lockstep for at least min_us (us); then, on the grid lcm(Ts, sensor period), arming
        requests every ARM_RETRY_US of sensor time until the fcu accepts (its estimator
        aligned; BridgeError after STAND_EXTRA_MAX_S more); the run's clock starts at the
        accepting sample. Without arming (--no-arm) the release is at min_us on the grid."""
        sess = self._sess
        wall0 = time.perf_counter()
        period = sess.sensor_us
        grid = estimation.stand_grid_us(self._ts_us, period)
        limit = min_us + round(estimation.STAND_EXTRA_MAX_S * 1e6)
        zero = (0.0, 0.0, 0.0)
        t = 0
        attempts: list[dict[str, Any]] = []
        next_try = min_us
        while True:
            if t >= next_try and t % grid == 0:
                if not sess.opt.arm:
                    break
                r, texts = sess.try_arm()
                attempts.append({"t_s": t / 1e6, "result": r, "statustext": texts})
                if r == mavlink.MAV_RESULT_ACCEPTED:
                    sess._armed_now()
                    break
                if len(attempts) <= 3:
                    sess.opt.log(f"the fcu refused to arm on the stand at {t / 1e6:g} s "
                                 f"(result {r}{': ' + '; '.join(texts) if texts else ''}); "
                                 "streaming on")
                next_try = t + ARM_RETRY_US
            if t > limit:
                last = attempts[-1] if attempts else {}
                raise BridgeError(f"the fcu did not arm on the stand within {limit / 1e6:g} s "
                                  f"(last result {last.get('result')}: "
                                  f"{'; '.join(last.get('statustext', [])) or 'no text'})")
            msg, _ = self._sensor(self._base + t, s, zero)
            sess.stats.sensor_messages += 1
            self._exchange([msg], self._base + t, t - min_us)
            t += period
        self._base += t
        sess.t_next_us += t  # the run's stream starts after the stand
        accepted = attempts[-1]["t_s"] if attempts else None
        self._stand = {"stand_s": t / 1e6, "planned_stand_s": min_us / 1e6,
                       "arm_accepted_s": accepted, "arm_attempts": len(attempts),
                       "arm_denied": [a for a in attempts if a["result"]
                                      != mavlink.MAV_RESULT_ACCEPTED][:5],
                       "release_sensor_time_s": self._base / 1e6,
                       "wall_seconds": time.perf_counter() - wall0}

    def _failed_safe(self, t_us: int, t_link: int) -> str:
        """Record (``failsafe``) and log a disarmed reply after the plant armed the fcu; the
        run's stop reason."""
        sess = self._sess
        st, fs = sess.stats, sess.timer.fs_s * 1e3
        texts = [x for x in sess.texts if "failsafe" in x.lower() or "disarm" in x.lower()]
        if texts:
            why, cause = texts[-1], "statustext"
        elif st.longest_reply_gap_ms >= fs:
            why, cause = (f"sensor-loss failsafe: {st.longest_reply_gap_ms:.0f} ms between two "
                          f"replies, FCU_FS_MS {fs:g} ms"), "sensor-loss failsafe"
        else:
            why, cause = ("the fcu disarmed (a ground-station disarm, or its failsafe: the "
                          f"longest gap between replies was {st.longest_reply_gap_ms:.0f} ms, "
                          f"FCU_FS_MS {fs:g} ms)"), "unknown"
        self.failsafe = {"t_s": t_us / 1e6, "sensor_time_us": t_link, "why": why,
                         "cause": cause, "statustext": texts[-5:], "fcu_fs_ms": fs,
                         "longest_reply_gap_ms": st.longest_reply_gap_ms,
                         "longest_reply_wait_ms": st.longest_reply_wait_ms}
        sess.armed = False
        reason = f"FAILSAFE: the fcu answered disarmed at t = {t_us / 1e6:g} s ({why})"
        sess.opt.log(reason)
        return reason

    def info(self) -> dict[str, Any]:
        """Summary keys: the link's time offset and, for nav 'estimator', the stand."""
        out: dict[str, Any] = {"time_offset_us": self._base}
        if self._estimator:
            out["stand"] = self._stand
            out["estimator"] = {"where": "in the fcu (--attitude-source estimator)"}
            out["estimation_reason"] = (
                "the fcu's estimate is not sent on the sim link (it streams "
                "ATTITUDE_QUATERNION on its GCS link only)")
        return out

    def update(self, t_us: int, s: PlantState, R: Mat3, sensed: Measurement, cmd: Command,
               fresh: bool) -> Forces:
        """One lockstep exchange at run time t_us (us): the rotor forces (N) of the fcu's
        answer."""
        sess, plant, st = self._sess, self._plant, self._sess.stats
        t_link = self._base + t_us
        sensor, sample = self._sensor(t_link, s, plant.acceleration(s))
        if self._estimator:  # the fcu estimates its attitude from HIL_SENSOR alone
            msgs = [sensor]
        elif fresh or self._every_state or t_us - self._t_state >= STATE_KEEPALIVE_US:
            self._t_state = t_us
            self._last_state = state_message(t_link, sensed.R_bar, sensed.Omega_bar, s.p, s.v,
                                             (sample.xacc, sample.yacc, sample.zacc))
            msgs = [self._last_state, sensor]
        else:
            msgs = [sensor]
        st.sensor_messages += 1
        reply = self._exchange(msgs, t_link, t_us,
                               self._last_state if len(msgs) == 1 else None)
        c = reply.controls
        new = (c[0], c[1], c[2], c[3])
        if math.isfinite(new[0] + new[1] + new[2] + new[3]):
            self._u = new
            if new != self._F_of[0]:  # held between the fcu's updates: F once per new u
                self._F_of = (new, plant.forces_from_controls(new))
        else:
            st.bad_replies += 1
        if not reply.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            st.disarmed_replies += 1
            if sess.armed:
                raise Halt(Outcome.FAILSAFE, self._failed_safe(t_us, t_link))
            if st.disarmed_replies == 1:
                sess.opt.log(f"the fcu answers disarmed (t = {t_us / 1e6:g} s)")
        u = self._u
        F_cmd = self._F_of[1]
        if fresh:
            e = attitude_errors(sensed.R_bar, sensed.Omega_bar, cmd)
            T, M = plant.wrench(F_cmd)
            sat = any(x <= 0.0 or x >= 1.0 for x in u)
            self.records.append(new_record(UpdateRecord, (
                t_us, R, s.Omega, sensed, e.eR, e.eW, e.Psi, M, F_cmd, u, T, cmd.Rd, sat,
                F_cmd)))
            self.imu_records.append(sample)
        return F_cmd


# --------------------------------------------------------------------------------------------
# Entry points
# --------------------------------------------------------------------------------------------

def open_session(udp: str | None = None, tcp_listen: str | None = None,
                 options: BridgeOptions | None = None, tlog: str | None = None,
                 stop: StopFlag | None = None, accept_timeout_s: float = 60.0,
                 key: bytes | None = None, impair: Impairment | None = None) -> LinkSession:
    """A session over ``udp`` ([HOST:]PORT of an fcu bound there; we send to it) or
    ``tcp_listen`` ([HOST:]PORT to listen on for the fcu to connect, PX4 style). With a
    signing ``key`` the plant signs every frame and drops frames with a bad or replayed
    signature (fcu.mavlink.signing). With ``impair`` (sitl.lossy_link) the plant's side of the
    link is impaired during the lockstep stream."""
    opt = options or BridgeOptions()
    writer = TlogWriter(tlog) if tlog else None
    try:
        if udp is not None:
            ep = parse_endpoint(udp, "udpout")
            ep = ep if ep.kind == "udpout" else parse_endpoint(f"udpout:{ep.host}:{ep.port}")
        elif tcp_listen is not None:
            ep = parse_endpoint(tcp_listen, "tcpin")
            opt.log(f"listening for the fcu on TCP {ep.host}:{ep.port}")
        else:
            raise ValueError("give udp=[HOST:]PORT or tcp_listen=[HOST:]PORT")
        link = open_link(ep, SYSTEM, COMPONENT, tlog=writer, name=str(ep),
                         accept_timeout_s=accept_timeout_s, key=key)
        if impair is not None and impair.any:
            link.transport = ImpairedTransport(link.transport, impair)
    except (ValueError, LinkError):
        if writer is not None:
            writer.close()
        raise
    return LinkSession(link, opt, stop, writer)


def run_specs(sess: LinkSession, specs: Sequence[RunSpec],
              progress: Callable[[int, int], None] | None = None) -> list[RunResult]:
    """Fly specs one after the other over one session."""
    return [sess.run(spec, progress) for spec in specs]


def run_udp(specs: Sequence[RunSpec], host: str = "127.0.0.1", port: int = 14560,
            options: BridgeOptions | None = None, tlog: str | None = None,
            stop: StopFlag | None = None) -> list[RunResult]:
    """Fly specs with an fcu bound at host:port (``fcu --udp HOST:PORT``)."""
    sess = open_session(udp=f"{host}:{port}", options=options, tlog=tlog, stop=stop)
    try:
        return run_specs(sess, specs)
    finally:
        sess.close()


def run_tcp_listen(specs: Sequence[RunSpec], port: int = 4560, host: str = "127.0.0.1",
                   options: BridgeOptions | None = None, tlog: str | None = None,
                   stop: StopFlag | None = None, accept_timeout_s: float = 60.0
                   ) -> list[RunResult]:
    """Listen on host:port for an fcu (``fcu --tcp HOST:PORT``) and fly specs with it."""
    sess = open_session(tcp_listen=f"{host}:{port}", options=options, tlog=tlog, stop=stop,
                        accept_timeout_s=accept_timeout_s)
    try:
        return run_specs(sess, specs)
    finally:
        sess.close()


def run_scenario(sc: Scenario, opts: Options, sess: LinkSession) -> ScenarioResult:
    """A sitl scenario with its options over a session: the same ScenarioResult (and JSON
    summary) as ``Scenario.run``."""
    plan = sc.plan(opts)
    for spec in plan.specs:  # every check before the first flight
        sess.check(spec)
    return plan.result(sc.name, run_specs(sess, plan.specs))


@functools.lru_cache(maxsize=1)
def fcu_attitude_sources() -> tuple[str, ...] | None:
    """The choices of this checkout's ``fcu --attitude-source`` (None: the fcu has no such
    flag yet, or its command line cannot be built)."""
    try:
        from fcu.cli import build_parser

        for action in build_parser()._actions:
            if "--attitude-source" in action.option_strings:
                return tuple(action.choices or ())
    except Exception:  # noqa: BLE001 - an fcu that cannot build its parser has no flag
        return None
    return None


def attitude_source_flags(navs: Sequence[str]) -> list[str]:
    """The ``--attitude-source`` flags a spawned fcu needs to fly runs of these navigation
    kinds: ``estimator`` for nav 'estimator' (the fcu estimates from HIL_SENSOR), ``state``
    for the others (HIL_STATE_QUATERNION, the navigation model's output, as before the
    estimator). [] when the fcu has no such flag and no run needs the estimator; RunError
    when a run needs it and the fcu cannot, or when one fcu would need both."""
    est = {estimation.uses_estimator(n) for n in navs}
    if len(est) > 1:
        raise RunError("one fcu cannot fly --nav estimator and the other kinds in one session")
    need = "estimator" if est == {True} else "state"
    choices = fcu_attitude_sources()
    if choices is None or need not in choices:
        if need == "estimator":
            raise RunError("--nav estimator over the link needs an fcu with "
                           "--attitude-source estimator, which this fcu does not have")
        return []
    return ["--attitude-source", need]


def spawn_fcu(port: int, *extra: str) -> subprocess.Popen[str]:
    """Start ``python -m fcu --udp 127.0.0.1:PORT --no-param-store ...`` (its statistics on
    its stdout, its log on our stderr); stop it with ``stop_fcu``."""
    return subprocess.Popen([sys.executable, "-m", "fcu", "--udp", f"127.0.0.1:{port}",
                             "--no-param-store", *extra], stdout=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)


def stop_fcu(proc: subprocess.Popen[str], timeout_s: float = 15.0) -> dict[str, Any]:
    """SIGINT the fcu, reap it, and return the statistics it printed ({} if none)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    lines = [ln for ln in (out or "").splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 that is free at the time of asking (for a spawned fcu)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
