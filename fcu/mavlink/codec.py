"""A fixed-layout MAVLink 2 codec for the lockstep's hot messages, byte for byte pymavlink's.

One job: pack and decode the few messages of every lockstep round trip (HIL_SENSOR,
HIGHRES_IMU, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS) in a few struct calls instead of
pymavlink's general path (a header object, a CRC object, Python loops over the payload's
trailing zeros and the decoded fields: about 45 % of a round trip, benchmarks/README.md
"MAVLink link"). The result is the same: a packed frame equal to ``msg.pack(mav)`` byte for
byte (MAVLink 2 zero-truncation of the payload, CRC-16/MCRF4XX over the header after the
magic byte, the payload and the message's CRC_EXTRA), and a decoded message object of the
same class with the same attributes as pymavlink's ``MAVLink.decode`` (zero-extension of a
truncated payload, arrays as lists, ``_header``, ``_msgbuf``, ``_payload``, ``_crc``).

The fast path takes only what it can do exactly: unsigned MAVLink 2 frames (incompat_flags 0)
of these message ids whose CRC is right and whose payload is not longer than the message's.
Everything else (other messages, MAVLink 1, signed frames, bad CRCs, truncated frames,
garbage) is pymavlink's, through ``fcu.mavlink.link.FrameParser``, which counts rejections as
before: ``decode_frames`` stops at the first frame it does not take and says where.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from operator import attrgetter, itemgetter
from typing import Any

from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import common as mavlink

_V2 = mavlink.PROTOCOL_MARKER_V2
HEADER_LEN = mavlink.HEADER_LEN_V2  # 10 bytes: magic .. msgid
FRAME_MIN = HEADER_LEN + 2  # a header and the CRC
_HEAD = struct.Struct("<BBBBBB")  # after the magic byte: len, incompat, compat, seq, sys, comp
_CRC = struct.Struct("<H")
#: The messages the fast path packs and decodes (the lockstep round trip's).
HOT = (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_highres_imu_message,
       mavlink.MAVLink_hil_state_quaternion_message,
       mavlink.MAVLink_hil_actuator_controls_message)
_new = object.__new__
_Header = mavlink.MAVLink_header
_DECODED = ("_msgbuf", "_payload", "_crc", "_header")  # set by decode, not the constructor


class Layout:
    """One message's fixed layout: its payload struct, CRC_EXTRA, field order and the
    attributes pymavlink's constructor sets (``template``)."""

    def __init__(self, cls: type) -> None:
        if "char" in cls.fieldtypes:  # strings: pymavlink strips their trailing NULs
            raise ValueError(f"{cls.msgname}: char fields are not handled by the fast codec")
        self.cls = cls
        self.msg_id: int = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self.id3 = cls.id.to_bytes(3, "little")  # the header's last three bytes
        self.struct: struct.Struct = cls.unpacker
        self.size: int = cls.unpacker.size
        self.zeros = bytes(self.size)
        self.names: tuple[str, ...] = tuple(cls.fieldnames)  # the constructor's order
        wire = tuple(cls.ordered_fieldnames)  # the payload's order (largest type first)
        alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        self.get: Callable[[Any], tuple[Any, ...]] = attrgetter(*wire)
        # (position in the wire tuple, length) of the array field, if any (at most one)
        arrays = [(i, alen[n]) for i, n in enumerate(wire) if alen[n]]
        if len(arrays) > 1:
            raise ValueError(f"{cls.msgname}: more than one array field")
        self.array: tuple[int, int] | None = arrays[0] if arrays else None
        # decode, as MAVLink.decode: constructor field i is the unpacked item at
        # sum(lengths[:orders[i]]), or the lengths[orders[i]] items from there (an array, as
        # a list); ``identity``: the unpacked tuple is already in the constructor's order
        lens = cls.lengths
        at = [(name, sum(lens[:o]), lens[o]) for name, o in zip(self.names, cls.orders,
                                                                  strict=True)]
        self.identity = self.array is None and [a[1] for a in at] == list(range(len(at)))
        scalars = [(name, tip) for name, tip, n in at if n == 1]
        self.scalar_names = tuple(name for name, _ in scalars)
        self.scalars: Callable[[tuple[Any, ...]], tuple[Any, ...]] = itemgetter(
            *(tip for _, tip in scalars))
        arr = [(name, slice(tip, tip + n)) for name, tip, n in at if n > 1]
        self.array_field: tuple[str, slice] | None = arr[0] if arr else None
        if len(scalars) < 2:  # itemgetter of one index returns the item, not a tuple
            raise ValueError(f"{cls.msgname}: fewer than two scalar fields")
        sample = cls(*[[0] * alen[f] if alen[f] else 0 for f in cls.fieldnames])
        # what the constructor sets besides the fields, less what ``message`` sets itself
        self.template = {k: v for k, v in vars(sample).items()
                         if k not in self.names and k not in _DECODED}

    def pack(self, msg: Any, seq: int, system: int, component: int) -> bytes | None:
        """The unsigned MAVLink 2 frame of msg, as ``MAVLink_message._pack``: the payload's
        trailing zero bytes dropped (at least one kept), CRC-16/MCRF4XX over the header after
        the magic byte, the payload and CRC_EXTRA. None when the array field does not have
        exactly its length (pymavlink's own pack then says what is wrong)."""
        v = self.get(msg)
        arr = self.array
        if arr is None:
            payload = self.struct.pack(*v)
        else:
            i, n = arr
            a = v[i]
            if len(a) != n:
                return None
            payload = self.struct.pack(*v[:i], *a, *v[i + 1:])
        body = payload.rstrip(b"\x00") or payload[:1]
        x = _HEAD.pack(len(body), 0, 0, seq, system, component) + self.id3 + body
        return b"\xfd" + x + _CRC.pack(mcrf4xx(self.crc_extra, mcrf4xx(x)))

    def message(self, frame: bytes, mlen: int, crc: int) -> Any:
        """The message of a checked frame (header, payload of mlen <= size bytes, CRC), with
        the attributes MAVLink.decode gives it."""
        if mlen == self.size:
            t = self.struct.unpack_from(frame, HEADER_LEN)
        else:
            t = self.struct.unpack(frame[HEADER_LEN:HEADER_LEN + mlen]
                                   + self.zeros[mlen:])
        d = self.template.copy()
        # (the unpacked tuple has one item per name: strict would only re-check the struct)
        if self.identity:
            d.update(zip(self.names, t, strict=False))
        else:
            d.update(zip(self.scalar_names, self.scalars(t), strict=False))
            if self.array_field is not None:
                name, part = self.array_field
                d[name] = list(t[part])
        buf = bytearray(frame)
        d["_msgbuf"] = buf
        d["_payload"] = buf[6:-2]  # sic: MAVLink.decode slices from 6
        d["_crc"] = crc
        d["_header"] = _Header(self.msg_id, 0, frame[3], mlen, frame[4], frame[5], frame[6])
        m = _new(self.cls)
        m.__dict__ = d
        return m


LAYOUTS = tuple(Layout(c) for c in HOT)
BY_CLASS: dict[type, Layout] = {lay.cls: lay for lay in LAYOUTS}
BY_ID: dict[int, Layout] = {lay.msg_id: lay for lay in LAYOUTS}


def pack(msg: Any, seq: int, system: int, component: int) -> bytes | None:
    """The unsigned MAVLink 2 frame of msg, byte for byte ``msg.pack(mav)`` for a MAVLink
    instance with these ids and sequence number and signing off; None when msg is not one of
    HOT (or cannot be packed exactly here): pack it with pymavlink."""
    lay = BY_CLASS.get(type(msg))
    return None if lay is None else lay.pack(msg, seq, system, component)


def decode_frames(data: bytes, out: list[Any], log: list[bytes] | None = None) -> int:
    """Decode the frames at the start of one datagram that the fast path takes (unsigned
    MAVLink 2 frames of HOT messages, complete, with a good CRC), appending their messages to
    out (and their raw frames to log); the offset of the first byte not taken (len(data)
    when every frame was)."""
    n = len(data)
    o = 0
    by_id = BY_ID
    while n - o >= FRAME_MIN:
        if data[o] != _V2 or data[o + 2]:  # not MAVLink 2, or signed / unknown flags
            return o
        mlen = data[o + 1]
        end = o + FRAME_MIN + mlen
        if end > n:
            return o
        lay = by_id.get(data[o + 7] | data[o + 8] << 8 | data[o + 9] << 16)
        if lay is None or mlen > lay.size:
            return o
        frame = data[o:end] if o or end != n else data
        crc = frame[-2] | frame[-1] << 8
        if mcrf4xx(lay.crc_extra, mcrf4xx(frame[1:-2])) != crc:
            return o
        out.append(lay.message(frame, mlen, crc))
        if log is not None:
            log.append(bytes(frame))
        o = end
    return o
