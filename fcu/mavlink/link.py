"""MAVLink 2 over raw UDP and TCP sockets, for the hot path.

Each UDP datagram is parsed on its own with ``MAVLink.parse_buffer`` (never byte by byte): the
parser's state is reset after every datagram, so a corrupt or truncated frame costs only its
own datagram, never the valid frames of the next one (docs/architecture.md, lockstep rule 6).
Without signing, the lockstep's hot messages are packed and decoded by fcu.mavlink.codec (fixed
struct layouts, the same bytes and fields as pymavlink's); from the first frame the codec does
not take, the rest of the datagram is pymavlink's.
TCP is a byte stream: a frame split across reads is kept until the rest arrives. Parsing is robust
(pymavlink's ``robust_parsing``): bad CRCs, unknown message ids and garbage come back as
BAD_DATA, which is counted by kind (``LinkStats``) and dropped; so are MAVLink 1 frames (the
project speaks MAVLink 2 only).

Sockets are non-blocking; a UDP socket is read only when a zero-timeout ``poll`` says it is
readable (a failing ``recvfrom`` raises, which costs about three such polls). ``Link.poll``
spins on the socket for up to ``spin_s`` (about 1 ms: a blocked process takes 35-50 us to wake
on this VM) and then waits in ``select``.
Between two empty polls it calls ``sched_yield``: when the peer process runs on the same
core, a pure spin would keep it off the core for a whole scheduler slice (measured here: a
few thousand round trips per second instead of tens of thousands).

Endpoints are written as mavutil does: ``udpin:HOST:PORT`` (alias ``udp:``; bind and answer
whoever sends), ``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT`` (connect),
``tcpin:HOST:PORT`` (listen for one connection); a bare ``HOST:PORT`` takes the caller's
default kind.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from fcu.mavlink import codec
from fcu.mavlink.signing import PROTECTED, SigningStats, Verifier, enable_outgoing, stamp
from fcu.mavlink.tlog import TlogWriter

MAV = mavlink
KINDS = ("udpin", "udpout", "tcp", "tcpin")
_HEADER_RESET = mavlink.HEADER_LEN_V1 + 2  # pymavlink's initial expected_length
_MAX_DATAGRAMS = 64  # per recv call: bounded work
_V2 = mavlink.PROTOCOL_MARKER_V2
_UNKNOWN = mavlink.MAVLink_unknown
_MAX_PENDING = 1 << 20  # bytes of unsent TCP output kept at most
_FAST_PACK = codec.BY_CLASS  # the messages fcu.mavlink.codec packs


class LinkError(OSError):
    """A link that cannot be opened; the message is one line."""


@dataclass
class LinkStats:
    """Counters of one link (frames are MAVLink frames, not datagrams)."""

    frames_in: int = 0
    frames_out: int = 0
    datagrams_in: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_crc: int = 0
    unknown_msg: int = 0
    bad_frame: int = 0  # garbage, bad prefix or flags, undecodable payload
    truncated: int = 0  # datagrams that ended inside a frame
    mavlink1: int = 0
    send_errors: int = 0
    no_peer: int = 0  # sends dropped because no peer is known yet
    signing: SigningStats | None = None  # set when the link checks signatures

    @property
    def rejected(self) -> int:
        return self.bad_crc + self.unknown_msg + self.bad_frame + self.truncated + self.mavlink1

    @property
    def refused_signing(self) -> int:
        """Frames dropped by the signature policy (fcu.mavlink.signing)."""
        return 0 if self.signing is None else self.signing.refused

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {k: v for k, v in vars(self).items() if k != "signing"}
        d["rejected"] = self.rejected
        if self.signing is not None:
            d["signing"] = dict(vars(self.signing)) | {"refused": self.signing.refused}
        return d


@dataclass(frozen=True)
class Endpoint:
    """Where a link goes: kind (one of KINDS), host and port."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str, default_kind: str = "udpout", default_host: str = "127.0.0.1"
                   ) -> Endpoint:
    """Parse ``[KIND:][HOST:]PORT``; raises ValueError with a one-line message."""
    parts = text.strip().split(":")
    kind = default_kind
    if parts and parts[0] in KINDS + ("udp",):
        kind = "udpin" if parts[0] == "udp" else parts[0]
        parts = parts[1:]
    if len(parts) == 1:
        host, port_s = default_host, parts[0]
    elif len(parts) == 2:
        host, port_s = parts[0] or default_host, parts[1]
    else:
        raise ValueError(f"endpoint {text!r}: expected [udpin:|udpout:|tcp:|tcpin:][HOST:]PORT")
    try:
        port = int(port_s)
    except ValueError:
        raise ValueError(f"endpoint {text!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"endpoint {text!r}: port {port} outside 0-65535")
    return Endpoint(kind, host, port)


# --------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------

class FrameParser:
    """pymavlink's parser, one datagram at a time (or a stream), with counted rejections."""

    def __init__(self, mav: mavlink.MAVLink, stats: LinkStats) -> None:
        self.mav = mav
        mav.robust_parsing = True
        self.stats = stats
        self.verifier: Verifier | None = None
        # when a list: the raw frame of every valid MAVLink 2 message parsed, in arrival
        # order, those refused by signing included (for the tlog: Link.recv)
        self.log: list[bytes] | None = None
        # decode the lockstep's messages with fcu.mavlink.codec (unsigned links); False:
        # pymavlink for every frame (the reference the codec's tests compare with)
        self.fast = True

    def _reset(self) -> None:
        m = self.mav
        m.buf = bytearray()
        m.buf_index = 0
        m.expected_length = _HEADER_RESET
        m.have_prefix_error = False

    def _sort(self, msgs: Sequence[Any] | None, out: list[Any]) -> None:
        if not msgs:
            return
        st = self.stats
        for m in msgs:
            if m._type == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if "CRC" in reason:
                    st.bad_crc += 1
                elif "unknown MAVLink message" in reason:
                    st.unknown_msg += 1
                else:
                    st.bad_frame += 1
            elif isinstance(m, _UNKNOWN):  # a valid frame of a message common.xml lacks
                st.unknown_msg += 1
            elif m._msgbuf[0] != _V2:
                st.mavlink1 += 1
            elif self.verifier is not None and not self.verifier.accept(m):
                if self.log is not None:
                    self.log.append(bytes(m.get_msgbuf()))
            else:
                st.frames_in += 1
                out.append(m)
                if self.log is not None:
                    self.log.append(bytes(m.get_msgbuf()))

    def datagram(self, data: bytes, out: list[Any]) -> None:
        """Parse one datagram on its own; append its valid MAVLink 2 messages to out.

        Without signing, the leading frames that fcu.mavlink.codec takes (the lockstep's
        messages, well formed) are decoded there; pymavlink parses the rest of the datagram
        from the first frame the codec does not take, as it would have from the start."""
        if self.fast and self.verifier is None:
            n0 = len(out)
            o = codec.decode_frames(data, out, self.log)
            if o:
                self.stats.frames_in += len(out) - n0
                if o == len(data):
                    return
                data = data[o:]
        try:
            self._sort(self.mav.parse_buffer(data), out)
        except Exception:  # pymavlink raises on some malformed input even when robust
            self.stats.bad_frame += 1
        if len(self.mav.buf) - self.mav.buf_index > 0:
            self.stats.truncated += 1
        self._reset()

    def stream(self, data: bytes, out: list[Any]) -> None:
        """Parse the next piece of a byte stream (a frame may continue in the next piece)."""
        try:
            self._sort(self.mav.parse_buffer(data), out)
        except Exception:
            self.stats.bad_frame += 1
            self._reset()


# --------------------------------------------------------------------------------------------
# Transports
# --------------------------------------------------------------------------------------------

class Transport(Protocol):
    """A non-blocking socket that delivers MAVLink messages."""

    sock: socket.socket | None

    def receive(self, parser: FrameParser, out: list[Any]) -> None: ...

    def transmit(self, data: bytes, stats: LinkStats) -> None: ...

    def close(self) -> None: ...


@dataclass
class UdpTransport:
    """A bound UDP socket. Sends go to ``remote`` (if any) and to the last ``learn`` distinct
    addresses that sent a valid datagram (most recent first)."""

    bind: tuple[str, int] = ("127.0.0.1", 0)
    remote: tuple[str, int] | None = None
    learn: int = 1
    sock: socket.socket | None = None
    peers: list[tuple[str, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(self.bind)
        except OSError as exc:
            s.close()
            raise LinkError(f"cannot bind UDP {self.bind[0]}:{self.bind[1]}: "
                            f"{exc.strerror}") from None
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock = s
        # readiness without a failing recvfrom (a raised BlockingIOError costs about 3x a
        # zero-timeout poll): checked before every read
        self._ready = select.poll()
        self._ready.register(s.fileno(), select.POLLIN)
        if self.remote is not None:
            self.remote = (socket.gethostbyname(self.remote[0]), self.remote[1])
        self._targets: tuple[tuple[str, int], ...] = self._compute_targets()

    @property
    def local_port(self) -> int:
        assert self.sock is not None
        return int(self.sock.getsockname()[1])

    def _compute_targets(self) -> tuple[tuple[str, int], ...]:
        t = [self.remote] if self.remote is not None else []
        return tuple(t + [p for p in self.peers if p != self.remote])

    def _learn(self, addr: tuple[str, int]) -> None:
        if self.learn <= 0 or (self.peers and self.peers[0] == addr):
            return
        if addr in self.peers:
            self.peers.remove(addr)
        self.peers.insert(0, addr)
        del self.peers[self.learn:]
        self._targets = self._compute_targets()

    def receive(self, parser: FrameParser, out: list[Any]) -> None:
        s = self.sock
        assert s is not None
        st = parser.stats
        ready = self._ready.poll
        for _ in range(_MAX_DATAGRAMS):
            if not ready(0):  # nothing to read (POLLERR of an ICMP error counts as ready)
                return
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # ICMP from an earlier send: ignore
                continue
            st.datagrams_in += 1
            st.bytes_in += len(data)
            n = len(out)
            parser.datagram(data, out)
            if len(out) > n:
                self._learn(addr)

    def transmit(self, data: bytes, stats: LinkStats) -> None:
        s = self.sock
        assert s is not None
        targets = self._targets
        if not targets:
            stats.no_peer += 1
            return
        for addr in targets:
            try:
                s.sendto(data, addr)
                stats.bytes_out += len(data)
            except OSError:
                stats.send_errors += 1

    def close(self) -> None:
        if self.sock is not None:
            self._ready.unregister(self.sock.fileno())
            self.sock.close()
            self.sock = None


class TcpTransport:
    """A connected TCP socket (as a client that connected out, or an accepted connection)."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock: socket.socket | None = sock
        self.closed_by_peer = False
        self._pending = b""

    @classmethod
    def connect(cls, host: str, port: int, timeout_s: float = 10.0) -> TcpTransport:
        """Connect out, retrying until ``timeout_s`` (a simulator may not be listening yet)."""
        deadline = time.monotonic() + timeout_s
        last = ""
        while True:
            try:
                s = socket.create_connection((host, port), timeout=min(1.0, max(0.2, timeout_s)))
                return cls(s)
            except OSError as exc:
                last = exc.strerror or str(exc)
            if time.monotonic() >= deadline:
                raise LinkError(f"cannot connect to TCP {host}:{port}: {last}")
            time.sleep(0.05)

    def receive(self, parser: FrameParser, out: list[Any]) -> None:
        s = self.sock
        if s is None:
            return
        st = parser.stats
        for _ in range(_MAX_DATAGRAMS):
            try:
                data = s.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                data = b""
            if not data:
                self.closed_by_peer = True
                self.close()
                return
            st.bytes_in += len(data)
            parser.stream(data, out)

    def transmit(self, data: bytes, stats: LinkStats) -> None:
        s = self.sock
        if s is None:
            stats.no_peer += 1
            return
        if self._pending:
            data = self._pending + data
            self._pending = b""
        try:
            n = s.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            stats.send_errors += 1
            self.closed_by_peer = True
            self.close()
            return
        stats.bytes_out += n
        if n < len(data):
            rest = data[n:]
            if len(rest) > _MAX_PENDING:  # the peer stopped reading: drop, never grow
                stats.send_errors += 1
            else:
                self._pending = rest

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class TcpListener:
    """A listening TCP socket that accepts one connection (PX4-style simulators listen)."""

    def __init__(self, host: str, port: int) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            s.close()
            raise LinkError(f"cannot listen on TCP {host}:{port}: {exc.strerror}") from None
        s.listen(1)
        self.sock = s

    @property
    def local_port(self) -> int:
        return int(self.sock.getsockname()[1])

    def accept(self, timeout_s: float | None) -> TcpTransport | None:
        """The next connection, or None after timeout_s (None: wait forever)."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return None
        conn, _ = self.sock.accept()
        return TcpTransport(conn)

    def close(self) -> None:
        self.sock.close()


# --------------------------------------------------------------------------------------------
# The link: transport + MAVLink encoder/decoder + counters + optional tlog
# --------------------------------------------------------------------------------------------

class Link:
    """A MAVLink 2 endpoint with source ids (system, component) over a transport.

    With a signing ``key`` (32 bytes, fcu.mavlink.signing) every frame sent is signed (with
    ``link_id``) and every frame received goes through a ``Verifier``: bad or replayed
    signatures are dropped, and so are unsigned frames of the ``protected`` message ids;
    the counts are in ``stats.signing``. Packing and parsing use separate pymavlink
    instances, so pymavlink's own signature check never runs (fcu.mavlink.signing says why)."""

    def __init__(self, transport: Any, system: int, component: int,
                 tlog: TlogWriter | None = None, name: str = "link", key: bytes | None = None,
                 link_id: int = 0, protected: frozenset[int] = PROTECTED) -> None:
        self.transport = transport
        self.name = name
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.stats = LinkStats()
        self.parser = FrameParser(mavlink.MAVLink(None), self.stats)
        self.tlog = tlog
        self.verifier: Verifier | None = None
        if key is not None:
            enable_outgoing(self.mav, key, link_id)
            self.verifier = Verifier(key, protected)
            self.stats.signing = self.verifier.stats
            self.parser.verifier = self.verifier  # before a UDP peer is learnt from a frame

    @property
    def signed(self) -> bool:
        return self.verifier is not None

    def fileno(self) -> int:
        s = self.transport.sock
        return -1 if s is None else s.fileno()

    @property
    def is_open(self) -> bool:
        return self.transport.sock is not None

    def pack(self, msg: Any) -> bytes:
        """The frame of one message (advances the sequence number)."""
        mav = self.mav
        seq = mav.seq
        if self.verifier is not None:
            stamp(mav)
            buf = msg.pack(mav)
        else:  # unsigned: the hot messages by fcu.mavlink.codec (the same bytes)
            lay = _FAST_PACK.get(type(msg))
            buf = (lay is not None and lay.pack(msg, seq, mav.srcSystem, mav.srcComponent)) \
                or msg.pack(mav)
        mav.seq = (seq + 1) & 0xFF
        return bytes(buf)

    def send(self, msg: Any) -> None:
        """Pack and send one message (non-blocking; failures are counted, never raised)."""
        buf = self.pack(msg)
        self.stats.frames_out += 1
        if self.tlog is not None:
            self.tlog.record(buf)
        self.transport.transmit(buf, self.stats)

    def send_batch(self, msgs: Iterable[Any]) -> list[bytes]:
        """Several messages in one datagram (one system call, one wake-up of the peer); the
        frames, for ``resend``."""
        bufs = [self.pack(m) for m in msgs]
        self.resend(bufs)
        return bufs

    def resend(self, frames: list[bytes]) -> None:
        """Send already packed frames (again) in one datagram."""
        self.stats.frames_out += len(frames)
        if self.tlog is not None:
            for b in frames:
                self.tlog.record(b)
        self.transport.transmit(b"".join(frames), self.stats)

    def recv(self) -> list[Any]:
        """Every message available now (bounded work; never blocks)."""
        out: list[Any] = []
        if self.transport.sock is None:
            return out
        tlog = self.tlog
        if tlog is None:
            self.transport.receive(self.parser, out)
            return out
        frames: list[bytes] = []
        self.parser.log = frames  # accepted and refused frames alike, in arrival order
        try:
            self.transport.receive(self.parser, out)
        finally:
            self.parser.log = None
        for f in frames:
            tlog.record(f)
        return out

    def poll(self, timeout_s: float, spin_s: float = 0.001,
             others: Sequence[Link] = ()) -> list[Any]:
        """Messages of this link: spin up to ``spin_s``, then wait in select for the rest of
        ``timeout_s`` (also waking when one of ``others`` becomes readable)."""
        out = self.recv()
        if out or timeout_s <= 0.0:
            return out
        clock = time.perf_counter
        t0 = clock()
        spin_end = t0 + min(spin_s, timeout_s)
        recv = self.recv
        yield_cpu = os.sched_yield
        while clock() < spin_end:
            out = recv()
            if out:
                return out
            yield_cpu()  # if the peer shares this core, let it run now, not a slice later
        rest = timeout_s - (clock() - t0)
        if rest > 0.0:
            wait_readable([self, *others], rest)
        return self.recv()

    def close(self) -> None:
        self.transport.close()


def wait_readable(links: Sequence[Link], timeout_s: float) -> bool:
    """Block until one of the links is readable or timeout_s passes; True if readable."""
    fds = [x.fileno() for x in links if x.fileno() >= 0]
    if not fds:
        time.sleep(max(0.0, timeout_s))
        return False
    try:
        r, _, _ = select.select(fds, [], [], max(0.0, timeout_s))
    except InterruptedError:
        return False
    except OSError as exc:
        if exc.errno == errno.EBADF:
            return False
        raise
    return bool(r)


def open_link(ep: Endpoint, system: int, component: int, tlog: TlogWriter | None = None,
              name: str = "link", learn: int = 1, connect_timeout_s: float = 10.0,
              accept_timeout_s: float | None = None, key: bytes | None = None,
              protected: frozenset[int] = frozenset()) -> Link:
    """Open an endpoint as a Link (tcpin waits for the connection)."""
    if ep.kind == "udpin":
        tr: Any = UdpTransport(bind=(ep.host, ep.port), learn=max(1, learn))
    elif ep.kind == "udpout":
        tr = UdpTransport(bind=("0.0.0.0" if ep.host not in ("127.0.0.1", "localhost")
                                else "127.0.0.1", 0), remote=(ep.host, ep.port), learn=0)
    elif ep.kind == "tcp":
        tr = TcpTransport.connect(ep.host, ep.port, connect_timeout_s)
    elif ep.kind == "tcpin":
        lst = TcpListener(ep.host, ep.port)
        try:
            tr = lst.accept(accept_timeout_s)
        finally:
            lst.close()
        if tr is None:
            raise LinkError(f"no connection on TCP {ep.host}:{ep.port}")
    else:
        raise ValueError(f"unknown endpoint kind {ep.kind!r}")
    return Link(tr, system, component, tlog=tlog, name=name, key=key, protected=protected)
