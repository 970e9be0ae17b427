"""The ground-station half of the MAVLink parameter protocol: list, ordered set, verify.

Used by ``param-upload``, ``design-gains --upload`` and the sitl bridge. What ``upload`` does:
wait for the fcu's HEARTBEAT; read the fcu's whole parameter list (PARAM_REQUEST_LIST, missing
indices re-read by index); order the writes so that each intermediate set stays valid where
possible (the fcu checks every set as a whole: c must stay inside (3.49) for the current kR, kW
and inertia); PARAM_SET each parameter, re-sending when the PARAM_VALUE answer is lost; check
every echo against the value sent (float32); collect the STATUSTEXT reasons of refusals; retry
refused ones once after the rest.

Applied whole: values that carry ATT_DESIGN_ID (design-gains files:
``parameters.with_design_id``) are uploaded as a design session (fcu.param_server):
PARAM_SET ATT_DESIGN_ID = -id first, then the values (staged by the fcu, each echoed with its
staged value), then ATT_DESIGN_ID = +id last, which makes the fcu validate, persist and fly the
whole set at once (or refuse it whole, with the reason). Interrupted anywhere before the
commit, the fcu keeps its last complete design. Values without ATT_DESIGN_ID (a hand-written
file) go as plain sets, each committed at once, as a ground station sends them.

Endpoints are written as mavutil does (fcu.mavlink.link): ``udpin:HOST:PORT`` (alias ``udp:``)
listens where the fcu sends its GCS traffic; ``udpout:HOST:PORT`` sends to the fcu's GCS port;
``tcp:HOST:PORT`` connects. A bare ``HOST:PORT`` means udpin.
"""


from __future__ import annotations

import struct
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcu.mavlink import parameters
from fcu.mavlink.link import Link, open_link, parse_endpoint

GCS_SYSTEM, GCS_COMPONENT = 255, 190  # a ground station's ids (QGroundControl's)
Log = Callable[[str], None]


def f32(x: float) -> float:
    """x rounded to float32, as PARAM_SET/PARAM_VALUE carry it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


@dataclass
class ParamResult:
    """What happened to one parameter."""

    name: str
    sent: float
    echoed: float | None = None
    accepted: bool = False
    reason: str | None = None
    attempts: int = 0


@dataclass
class UploadReport:
    """The outcome of an upload."""

    results: list[ParamResult] = field(default_factory=list)
    error: str | None = None  # the upload could not run at all (no fcu, ...)

    @property
    def refused(self) -> list[ParamResult]:
        return [r for r in self.results if not r.accepted]

    @property
    def ok(self) -> bool:
        return self.error is None and not self.refused

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "error": self.error, "sent": len(self.results),
                "accepted": sum(r.accepted for r in self.results),
                "refused": [{"name": r.name, "sent": r.sent, "echoed": r.echoed,
                             "reason": r.reason, "attempts": r.attempts}
                            for r in self.refused]}


class _Session:
    """A GCS's view of one fcu over a link: messages, heartbeats, STATUSTEXT reassembly."""

    def __init__(self, link: Link, target: tuple[int, int], log: Log) -> None:
        self.link = link
        self.target = target
        self.log = log
        self.texts: list[str] = []
        self._chunks: dict[int, list[str]] = {}
        self._next_hb = 0.0

    def heartbeat(self) -> None:
        """Our HEARTBEAT (a GCS), at most every 0.5 s: lets a udpout fcu learn our address."""
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + 0.5
            self.link.send(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def _from_target(self, m: Any) -> bool:
        return (m.get_srcSystem(), m.get_srcComponent()) == self.target

    def _text(self, m: Any) -> None:
        text = str(m.text).rstrip("\x00")
        if m.id == 0:
            self.texts.append(text)
            return
        parts = self._chunks.setdefault(m.id, [])
        parts.append(text)
        if len(text) < 50:
            self.texts.append("".join(self._chunks.pop(m.id)))

    def recv(self, timeout_s: float) -> list[Any]:
        """Messages from the target within timeout_s (STATUSTEXT collected on the side)."""
        self.heartbeat()
        out = []
        for m in self.link.poll(timeout_s, spin_s=0.0):
            if not self._from_target(m):
                continue
            if m.get_type() == "STATUSTEXT":
                self._text(m)
            out.append(m)
        return out

    def wait_heartbeat(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for m in self.recv(0.1):
                if m.get_type() == "HEARTBEAT":
                    return True
        return False

    def reasons_for(self, name: str) -> str | None:
        hits = [t for t in self.texts if name in t]
        return hits[-1] if hits else None


def fetch_list(s: _Session, timeout_s: float = 1.0, retries: int = 3
               ) -> dict[str, tuple[float, int, int]]:
    """The fcu's parameters: name -> (value, type, index); {} when it does not answer."""
    got: dict[int, tuple[str, float, int]] = {}
    count: int | None = None
    ts, tc = s.target
    s.link.send(mavlink.MAVLink_param_request_list_message(ts, tc))
    for attempt in range(retries + 1):
        idle_end = time.monotonic() + timeout_s
        while time.monotonic() < idle_end and (count is None or len(got) < count):
            for m in s.recv(0.05):
                if m.get_type() == "PARAM_VALUE":
                    count = m.param_count
                    got[m.param_index] = (str(m.param_id), float(m.param_value), m.param_type)
                    idle_end = time.monotonic() + timeout_s
        if count is not None and len(got) >= count:
            break
        if count is None:
            if attempt < retries:
                s.link.send(mavlink.MAVLink_param_request_list_message(ts, tc))
            continue
        for i in range(count):
            if i not in got:
                s.link.send(mavlink.MAVLink_param_request_read_message(ts, tc, b"", i))
    return {n: (v, t, i) for i, (n, v, t) in got.items()}


def plan_order(current: Mapping[str, float], wanted: Mapping[str, float]) -> list[str]:
    """An order of the wanted names in which every intermediate set passes
    parameters.check_set, found greedily; names it cannot place keep the file's order at the
    end (the fcu will say why it refuses them)."""
    if not all(s.name in current for s in parameters.SPECS):
        return list(wanted)
    cur = {k: current[k] for k in parameters.BY_NAME}
    # Ts last: the fcu warns when Ts exceeds TsMAX of the gains it has, and the new gains
    # are the ones Ts was designed for.
    pending = sorted((n for n in wanted if n in parameters.BY_NAME),
                     key=lambda n: n == "ATT_TS_MS")
    order: list[str] = []
    while pending:
        for n in pending:
            trial = cur | {n: wanted[n]}
            if parameters.check_set(trial) is None:
                cur = trial
                order.append(n)
                pending.remove(n)
                break
        else:
            break
    return order + pending + [n for n in wanted if n not in parameters.BY_NAME]


def _set_one(s: _Session, name: str, value: float, ptype: int, timeout_s: float,
             retries: int) -> ParamResult:
    res = ParamResult(name, f32(value))
    ts, tc = s.target
    msg = mavlink.MAVLink_param_set_message(ts, tc, name.encode(), float(value), ptype)
    for _ in range(retries + 1):
        res.attempts += 1
        s.link.send(msg)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for m in s.recv(min(0.05, max(0.0, end - time.monotonic()))):
                if m.get_type() == "PARAM_VALUE" and str(m.param_id) == name:
                    res.echoed = float(m.param_value)
                    res.accepted = res.echoed == res.sent
                    if not res.accepted:
                        res.reason = _linger_reason(s, name)
                    return res
            why = s.reasons_for(name)
            if why and "no such parameter" in why:
                res.reason = why
                return res
    res.reason = f"no PARAM_VALUE answer after {res.attempts} tries"
    if any("refused by signing" in t for t in s.texts):
        res.reason += " (the fcu refuses our frames: it requires MAVLink signing with its key)"
    return res


def _linger_reason(s: _Session, name: str, wait_s: float = 0.3) -> str:
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        why = s.reasons_for(name)
        if why:
            return why
        s.recv(0.05)
    return s.reasons_for(name) or "refused (the fcu kept its value; no reason received)"


def upload(link: Link, values: Mapping[str, float], target: tuple[int, int] = (1, 1),
           timeout_s: float = 0.5, retries: int = 5, heartbeat_timeout_s: float = 5.0,
           log: Log | None = None) -> UploadReport:
    """Upload values to the fcu at target over an open link; never raises on refusals."""
    say = log or (lambda text: None)
    s = _Session(link, target, say)
    rep = UploadReport()
    if not s.wait_heartbeat(heartbeat_timeout_s):
        rep.error = (f"no HEARTBEAT from {target[0]}/{target[1]} within "
                     f"{heartbeat_timeout_s:g} s")
        return rep
    have = fetch_list(s)
    if not have:
        say("the fcu did not send its parameter list: writing in file order")
    current = {n: v for n, (v, _, _) in have.items()}
    if parameters.DESIGN_ID in values and (not have or parameters.DESIGN_ID in have):
        return _upload_design(s, rep, have, current, values, timeout_s, retries)
    _set_each(s, rep, have, values, plan_order(current, values), timeout_s, retries)
    for i, r in enumerate(rep.results):  # a refusal may be an order effect: try once more
        changed_after = any(x.accepted for x in rep.results[i + 1:])
        if not r.accepted and r.echoed is not None and changed_after:
            again = _set_one(s, r.name, values[r.name], have.get(r.name, (0, 9, 0))[1],
                             timeout_s, retries)
            again.attempts += r.attempts
            rep.results[i] = again if again.accepted else r
    return rep


def _set_each(s: _Session, rep: UploadReport, have: Mapping[str, tuple[float, int, int]],
              values: Mapping[str, float], names: Sequence[str], timeout_s: float,
              retries: int) -> None:
    """PARAM_SET each of names in turn (the fcu's own type when it listed the name, else the
    table's); a name the fcu did not list is refused without asking. Results into rep."""
    for name in names:
        if have and name not in have:
            rep.results.append(ParamResult(name, f32(values[name]),
                                           reason="not a parameter of this fcu"))
            continue
        spec = parameters.BY_NAME.get(name)
        ptype = have[name][1] if name in have else int(spec.ptype if spec else 9)
        rep.results.append(_set_one(s, name, values[name], ptype, timeout_s, retries))


def _upload_design(s: _Session, rep: UploadReport, have: Mapping[str, tuple[float, int, int]],
                   current: Mapping[str, float], values: Mapping[str, float],
                   timeout_s: float, retries: int) -> UploadReport:
    """An upload applied whole (fcu.param_server): ATT_DESIGN_ID = -id opens it, every value
    is staged, ATT_DESIGN_ID = +id (written last) commits it; a value refused on the way
    cancels it (ATT_DESIGN_ID = 0 from us), so the fcu keeps flying its last complete design.
    The id is the file's ATT_DESIGN_ID (``parameters.design_id`` of the values when 0)."""
    int32 = int(parameters.ParamType.INT32)
    given = int(values.get(parameters.DESIGN_ID, 0))
    did = given if given > 0 else parameters.design_id(values)
    begin = _set_one(s, parameters.DESIGN_ID, -did, int32, timeout_s, retries)
    if not begin.accepted:
        begin.reason = f"the fcu did not open design upload {did}: {begin.reason}"
        rep.results.append(begin)
        return rep
    rest = {k: v for k, v in values.items() if k != parameters.DESIGN_ID}
    _set_each(s, rep, have, values, plan_order(current, rest), timeout_s, retries)
    if rep.refused:
        _set_one(s, parameters.DESIGN_ID, 0, int32, timeout_s, retries)  # cancel
        rep.results.append(ParamResult(parameters.DESIGN_ID, float(did), reason=(
            f"design {did} not committed: {len(rep.refused)} value(s) refused; the fcu "
            "keeps its last complete design")))
        return rep
    commit = _set_one(s, parameters.DESIGN_ID, did, int32, timeout_s, retries)
    if not commit.accepted and commit.reason is None:
        commit.reason = f"design {did} not committed"
    rep.results.append(commit)
    return rep


def describe(rep: UploadReport) -> list[str]:
    """Human-readable lines of a report."""
    if rep.error:
        return [f"upload failed: {rep.error}"]
    lines = [f"{len(rep.results)} parameters sent, "
             f"{len(rep.results) - len(rep.refused)} accepted, {len(rep.refused)} refused"]
    for r in rep.refused:
        echo = "no answer" if r.echoed is None else f"fcu kept {r.echoed:.7g}"
        lines.append(f"refused {r.name} = {r.sent:.7g} ({echo}): {r.reason}")
    return lines


def upload_to(endpoint: str, values: Mapping[str, float], target: tuple[int, int] = (1, 1),
              timeout_s: float = 0.5, retries: int = 5, heartbeat_timeout_s: float = 5.0,
              log: Log | None = None, key: bytes | None = None) -> UploadReport:
    """Open ``endpoint`` (ValueError/LinkError when it cannot be), upload, close. With a
    signing key every frame sent is signed, and received frames with a bad or replayed
    signature are dropped (fcu.mavlink.signing)."""
    ep = parse_endpoint(endpoint, "udpin")
    link = open_link(ep, GCS_SYSTEM, GCS_COMPONENT, name="gcs", learn=1,
                     connect_timeout_s=heartbeat_timeout_s,
                     accept_timeout_s=heartbeat_timeout_s, key=key)
    try:
        return upload(link, values, target, timeout_s, retries, heartbeat_timeout_s, log)
    finally:
        link.close()
