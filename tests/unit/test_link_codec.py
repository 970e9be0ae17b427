"""fcu.mavlink.codec against pymavlink: packed frames byte for byte, decoded messages
attribute for attribute, and FrameParser's fast path against its pymavlink-only path
(``FrameParser.fast = False``) on valid, corrupt, truncated, signed and foreign frames."""

from __future__ import annotations

import math
import struct
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from fcu.mavlink import codec
from fcu.mavlink.link import FrameParser, Link, LinkStats
from fcu.mavlink.signing import enable_outgoing
from tools.fuzz_fcu import MemoryTransport

INT_RANGE = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
             "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
             "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
             "int64_t": (-2**63, 2**63 - 1)}


def f32(x: float) -> float:
    """x as a float field stores it (pymavlink packs floats as float32)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def field_values(cls: type, sparse: bool) -> st.SearchStrategy[list[Any]]:
    """Constructor arguments of cls: any float32 (NaN, Inf, -0.0 too) or integer of the field's
    range; ``sparse``: mostly zeros (so that trailing payload bytes are zero)."""
    alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    parts = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if ftype in ("float", "double"):
            one: st.SearchStrategy[Any] = st.floats(width=32)
        else:
            lo, hi = INT_RANGE[ftype]
            one = st.integers(lo, hi)
        if sparse:
            one = st.one_of(st.just(0), one) if ftype != "float" else \
                st.one_of(st.just(0.0), st.just(-0.0), one)
        n = alen[name]
        parts.append(st.lists(one, min_size=n, max_size=n) if n else one)
    return st.tuples(*parts).map(list)


def messages(sparse: bool = False) -> st.SearchStrategy[Any]:
    return st.sampled_from(codec.HOT).flatmap(
        lambda cls: field_values(cls, sparse).map(lambda v: cls(*v)))


ids = st.tuples(st.integers(0, 255), st.integers(0, 255), st.integers(0, 255))


def same(a: Any, b: Any) -> bool:
    """Two decoded messages with the same class and attributes (NaN equal to NaN)."""
    if type(a) is not type(b):
        return False
    da, db = dict(vars(a)), dict(vars(b))
    if vars(da.pop("_header")) != vars(db.pop("_header")):
        return False
    return da.keys() == db.keys() and all(_eq(da[k], db[k]) for k in da)


def _eq(x: Any, y: Any) -> bool:
    if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
        return True
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_eq(p, q) for p, q in zip(x, y, strict=True))
    return type(x) is type(y) and x == y


def parse_both(data: bytes) -> tuple[list[Any], LinkStats, list[Any], LinkStats,
                                     list[bytes], list[bytes]]:
    """One datagram through the fast path and through pymavlink alone (with logs)."""
    results = []
    for fast in (True, False):
        stats = LinkStats()
        p = FrameParser(mavlink.MAVLink(None), stats)
        p.fast = fast
        p.log = []
        out: list[Any] = []
        p.datagram(data, out)
        results.append((out, stats, p.log))
    (a, sa, la), (b, sb, lb) = results
    return a, sa, b, sb, la, lb


def assert_parsed_alike(data: bytes) -> list[Any]:
    a, sa, b, sb, la, lb = parse_both(data)
    assert sa.as_dict() == sb.as_dict()
    assert len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    assert la == lb
    return a


@settings(max_examples=300, deadline=None)
@given(msg=messages(), sparse_msg=messages(sparse=True), seq=st.integers(0, 255), src=ids)
def test_pack_is_pymavlinks_byte_for_byte(msg: Any, sparse_msg: Any, seq: int,
                                          src: tuple[int, int, int]) -> None:
    for m in (msg, sparse_msg):
        mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
        mav.seq = seq
        assert codec.pack(m, seq, src[0], src[1]) == bytes(m.pack(mav))


def test_pack_truncates_trailing_zeros_and_keeps_one_byte() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    zero = mavlink.MAVLink_hil_sensor_message(0, *(0.0,) * 13, 0, 0)
    frame = codec.pack(zero, 0, 1, 51)
    assert frame == bytes(zero.pack(mav)) and frame[1] == 1  # one payload byte left
    last = mavlink.MAVLink_hil_sensor_message(5, *(0.0,) * 13, 0, 0)
    assert codec.pack(last, 0, 1, 51)[1] == 1  # time_usec 5: its first byte only
    act = mavlink.MAVLink_hil_actuator_controls_message(1, (0.5,) + (0.0,) * 15, 0, 0)
    assert codec.pack(act, 0, 1, 1) == bytes(act.pack(mavlink.MAVLink(None, 1, 1)))


def test_pack_leaves_other_messages_and_wrong_arrays_to_pymavlink() -> None:
    hb = mavlink.MAVLink_heartbeat_message(0, 8, 0, 0, 0, 3)
    assert codec.pack(hb, 0, 1, 1) is None
    short = mavlink.MAVLink_hil_actuator_controls_message(1, (0.5,) * 4, 0, 0)
    assert codec.pack(short, 0, 1, 1) is None


@settings(max_examples=300, deadline=None)
@given(msg=messages(), sparse_msg=messages(sparse=True), seq=st.integers(0, 255), src=ids)
def test_decode_is_pymavlinks_field_for_field(msg: Any, sparse_msg: Any, seq: int,
                                              src: tuple[int, int, int]) -> None:
    mav = mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    mav.seq = seq
    frames = [bytes(msg.pack(mav)), bytes(sparse_msg.pack(mav))]
    for f in frames:
        out = assert_parsed_alike(f)
        assert len(out) == 1
    both = assert_parsed_alike(frames[0] + frames[1])
    assert len(both) == 2
    # the values themselves (as float32 stores them), not only agreement with pymavlink
    for name in type(msg).fieldnames:
        got, want = getattr(both[0], name), getattr(msg, name)
        if isinstance(want, list):
            assert _eq(got, [f32(x) if isinstance(x, float) else x for x in want])
        elif isinstance(want, float):
            assert _eq(got, f32(want))
        else:
            assert got == want


def _sensor_frame(enc: mavlink.MAVLink | None = None) -> bytes:
    enc = enc or mavlink.MAVLink(None, 1, 51)
    return bytes(mavlink.MAVLink_hil_sensor_message(7, *(0.25,) * 13, 0x1FFF, 0).pack(enc))


def _with_crc(frame: bytearray, extra: int) -> bytes:
    """frame with its CRC recomputed (CRC_EXTRA ``extra``)."""
    crc = mavlink.x25crc(bytes(frame[1:-2]) + bytes((extra,))).crc
    frame[-2:] = struct.pack("<H", crc)
    return bytes(frame)


def test_bad_crc_truncation_and_garbage_are_rejected_as_before() -> None:
    good = _sensor_frame()
    bad_crc = bytearray(good)
    bad_crc[20] ^= 0x40
    out = assert_parsed_alike(bytes(bad_crc) + good)  # the next frame still decoded
    a, sa, *_ = parse_both(bytes(bad_crc))
    assert not a and sa.bad_crc == 1
    assert len(out) == 1
    a, sa, *_ = parse_both(good[:-5])  # the datagram ends inside the frame
    assert not a and sa.truncated == 1
    out = assert_parsed_alike(good + good[:7])
    assert len(out) == 1
    for tail in (b"\x00", b"\x17\x42", b"\xfd", b"\xfe\x01"):
        assert_parsed_alike(good + tail)
        assert_parsed_alike(tail + good)


def test_incompatibility_flags_signed_and_foreign_frames_go_to_pymavlink() -> None:
    good = bytearray(_sensor_frame())
    extra = mavlink.MAVLink_hil_sensor_message.crc_extra
    for flags in (0x02, 0x80, 0x01):  # unknown flags; signed (without its signature block)
        f = bytearray(good)
        f[2] = flags
        data = _with_crc(f, extra)
        a, sa, *_ = parse_both(data)
        assert not a and sa.rejected >= 1
        assert_parsed_alike(data + bytes(good))
    signer = mavlink.MAVLink(None, 1, 51)
    enable_outgoing(signer, bytes(range(32)), 0)
    signed = bytes(mavlink.MAVLink_hil_sensor_message(7, *(0.5,) * 13, 0x1FFF, 0).pack(signer))
    out = assert_parsed_alike(signed + bytes(good))  # pymavlink decodes both (no verifier)
    assert [m._header.incompat_flags for m in out] == [1, 0]
    v1 = bytes(mavlink.MAVLink_hil_sensor_message(7, *(0.5,) * 13, 0x1FFF, 0).pack(
        mavlink.MAVLink(None, 1, 51), force_mavlink1=True))
    a, sa, *_ = parse_both(v1 + bytes(good))
    assert sa.mavlink1 == 1 and len(a) == 1
    assert_parsed_alike(v1 + bytes(good))
    hb = bytes(mavlink.MAVLink_heartbeat_message(0, 8, 0, 0, 0, 3).pack(
        mavlink.MAVLink(None, 1, 1)))
    assert [m.get_type() for m in assert_parsed_alike(bytes(good) + hb + bytes(good))] == \
        ["HIL_SENSOR", "HEARTBEAT", "HIL_SENSOR"]
    unknown = bytearray(good)
    unknown[7:10] = (0x21, 0x43, 0x05)  # a message id common.xml does not have
    a, sa, *_ = parse_both(bytes(unknown))
    assert not a and sa.unknown_msg == 1


def test_payload_longer_than_the_message_and_zero_extension() -> None:
    """A longer payload (a newer dialect's extension fields) is pymavlink's (it truncates);
    a shorter one is zero-extended by both."""
    good = _sensor_frame()
    extra = mavlink.MAVLink_hil_sensor_message.crc_extra
    body = bytearray(good[:-2])
    body[1] += 3
    longer = _with_crc(bytearray(body + b"\x01\x02\x03" + b"\x00\x00"), extra)
    out = assert_parsed_alike(longer)
    assert len(out) == 1 and out[0].xacc == 0.25
    short = bytearray(good[:10 + 8]) + b"\x00\x00"  # time_usec only
    short[1] = 8
    out = assert_parsed_alike(_with_crc(short, extra))
    assert len(out) == 1 and out[0].time_usec == 7 and out[0].xacc == 0.0


@settings(max_examples=400, deadline=None)
@given(msgs=st.lists(messages(sparse=True), min_size=1, max_size=3),
       edits=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=3),
       cut=st.integers(0, 400))
def test_mutated_datagrams_parse_as_with_pymavlink_alone(msgs: list[Any],
                                                         edits: list[tuple[int, int]],
                                                         cut: int) -> None:
    mav = mavlink.MAVLink(None, 1, 51)
    data = bytearray(b"".join(bytes(m.pack(mav)) for m in msgs))
    for pos, value in edits:
        if pos < len(data):
            data[pos] = value
    assert_parsed_alike(bytes(data))
    assert_parsed_alike(bytes(data[:cut]))


def test_link_packs_with_sequence_and_ids_as_pymavlink() -> None:
    tr = MemoryTransport()
    link = Link(tr, 1, 51)
    ref = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    msgs = [mavlink.MAVLink_hil_sensor_message(i, *(0.1 * i,) * 13, 0x1FFF, 0)
            for i in range(300)]
    msgs.insert(5, mavlink.MAVLink_heartbeat_message(0, 8, 0, 0, 0, 3))  # pymavlink's path
    for m in msgs:
        link.send(m)
        assert tr.sent[-1] == bytes(m.pack(ref))
        ref.seq = (ref.seq + 1) & 0xFF
    assert link.mav.seq == len(msgs) & 0xFF


def test_signed_link_packs_and_parses_with_pymavlink() -> None:
    key = bytes(range(32))
    tx = Link(MemoryTransport(), 1, 51, key=key)
    frame = tx.pack(mavlink.MAVLink_hil_sensor_message(7, *(0.5,) * 13, 0x1FFF, 0))
    assert frame[2] == mavlink.MAVLINK_IFLAG_SIGNED and len(frame) > 13 + 64
    rx = Link(MemoryTransport(), 1, 1, key=key)
    out: list[Any] = []
    rx.parser.datagram(frame, out)
    assert len(out) == 1 and out[0]._header.incompat_flags == mavlink.MAVLINK_IFLAG_SIGNED
    unsigned = _sensor_frame()
    rx.parser.datagram(unsigned, out)  # HIL_SENSOR is not protected: taken, by pymavlink
    assert len(out) == 2 and rx.stats.frames_in == 2
