"""MAVLink 2 message signing: keys, outgoing signatures, incoming checks and replay protection.

The MAVLink 2 signing scheme (mavlink.io, "Message Signing"): a signed frame sets incompat
flag 0x01 and ends with a 13-byte block ``link_id (1) | timestamp (6, little endian) |
signature (6)``, the signature being the first 48 bits of SHA-256(secret_key (32 bytes) |
header | payload | CRC | link_id | timestamp). The timestamp counts 10 us units since
2015-01-01 00:00 UTC and must grow strictly within each stream (system, component, link_id);
a stream seen for the first time is accepted when its timestamp is at most one minute behind
the local timestamp (the wall clock, or the newest timestamp seen, whichever is later).

pymavlink packs and signs (``MAVLink.signing``; the pack instance only). Incoming frames are
checked here, not by pymavlink's decoder, for two reasons: pymavlink records a stream's
timestamp *before* it checks the signature (a forged frame with a far-future timestamp would
then lock the real sender out), and its refusals surface as an undistinguished BAD_DATA. Here a
stream's timestamp moves only after a good signature, and each refusal is counted by kind.

Policy (``Verifier``): a frame that carries a signature must carry a good, fresh one, whatever
its message: a bad signature or a replayed/old timestamp is dropped and counted. Unsigned
frames of the ``protected`` message ids (for the fcu: PARAM_SET, COMMAND_LONG, COMMAND_INT,
SET_ATTITUDE_TARGET, MANUAL_CONTROL) are dropped and counted; other unsigned frames (sensor
samples, parameter reads, heartbeats) pass.

Keys: ``fcu.mavlink.signing_keys`` (``load_key``, the ``--signing-key-*`` flags), re-exported
here.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from fcu.mavlink.signing_keys import (  # noqa: F401 - re-exported: signing's key API
    KeyInfo,
    SigningKeyError,
    add_key_arguments,
    fingerprint,
    key_from_args,
    key_from_text,
    load_key,
)

EPOCH_2015 = 1_420_070_400  # 2015-01-01 00:00:00 UTC, Unix seconds
ONE_MINUTE = 60 * 100_000  # in 10 us units
SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
SIG_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # 13
MAX_STREAMS = 256  # streams remembered (the least recently used is forgotten beyond this)
PROTECTED = frozenset({
    mavlink.MAVLINK_MSG_ID_PARAM_SET, mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT, mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
    mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL})


def now_timestamp() -> int:
    """The signing timestamp of the wall clock now (10 us units since 2015-01-01 UTC)."""
    return max(0, (time.time_ns() // 10_000) - EPOCH_2015 * 100_000)


@dataclass
class SigningStats:
    """Counters of signature checks on one link."""

    signed_ok: int = 0
    bad_signature: int = 0  # signature does not match the key
    replayed: int = 0  # timestamp not newer than the stream's last (a replay or a reorder)
    stale: int = 0  # a new stream whose timestamp is more than a minute old
    unsigned_refused: int = 0  # unsigned frames of a protected message
    unsigned_passed: int = 0

    @property
    def refused(self) -> int:
        return self.bad_signature + self.replayed + self.stale + self.unsigned_refused


class Verifier:
    """Checks incoming frames against a key; ``accept(msg)`` says whether to keep one."""

    def __init__(self, key: bytes, protected: frozenset[int] = PROTECTED) -> None:
        if len(key) != 32:
            raise SigningKeyError("a MAVLink signing key has 32 bytes")
        self._key = key
        self.protected = protected
        self.stats = SigningStats()
        self.streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self.local_ts = now_timestamp()
        self.last_refusal: str = ""  # what the last refused frame was (for the report)

    def _refuse(self, what: str, msg: Any) -> bool:
        self.last_refusal = f"{what} {msg.get_type()} from {msg.get_srcSystem()}/" \
                            f"{msg.get_srcComponent()}"
        return False

    def accept(self, msg: Any) -> bool:
        """True to keep msg (a decoded pymavlink message with its raw ``_msgbuf``)."""
        st = self.stats
        h = msg._header
        if not h.incompat_flags & SIGNED:
            if h.msgId in self.protected:
                st.unsigned_refused += 1
                return self._refuse("unsigned", msg)
            st.unsigned_passed += 1
            return True
        buf = msg._msgbuf
        if len(buf) < SIG_LEN + 12:
            st.bad_signature += 1
            return self._refuse("bad signature on", msg)
        sig = hashlib.sha256(self._key + bytes(buf[:-6])).digest()[:6]
        if sig != bytes(buf[-6:]):
            st.bad_signature += 1
            return self._refuse("bad signature on", msg)
        ts = int.from_bytes(buf[-12:-6], "little")
        key = (buf[-13], h.srcSystem, h.srcComponent)
        last = self.streams.get(key)
        if last is not None:
            if ts <= last:
                st.replayed += 1
                return self._refuse("replayed (old timestamp)", msg)
            self.streams.move_to_end(key)
        else:
            self.local_ts = max(self.local_ts, now_timestamp())
            if ts + ONE_MINUTE < self.local_ts:
                st.stale += 1
                return self._refuse("stale timestamp on", msg)
            if len(self.streams) >= MAX_STREAMS:
                self.streams.popitem(last=False)
        self.streams[key] = ts
        if ts > self.local_ts:
            self.local_ts = ts
        st.signed_ok += 1
        return True


def enable_outgoing(mav: mavlink.MAVLink, key: bytes, link_id: int) -> None:
    """Make pymavlink sign every frame ``mav`` packs (call ``stamp`` before each pack)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id & 0xFF
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = now_timestamp()


def stamp(mav: mavlink.MAVLink) -> None:
    """Keep the outgoing timestamp at or after the wall clock (strictly growing: pymavlink
    adds one per signed frame)."""
    now = now_timestamp()
    if now > mav.signing.timestamp:
        mav.signing.timestamp = now
