"""Wire protocol: round trips, CRC, error classification, stream decoding in any chunking."""

import dataclasses
import math
import struct

import pytest
from crc import Calculator, Crc16
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_device import protocol as p

F32 = st.floats(width=32, allow_nan=False)
U8 = st.integers(0, 255)
U32 = st.integers(0, 2**32 - 1)
U64 = st.integers(0, 2**64 - 1)
CODE_STRATEGY = {"f": F32, "B": U8, "I": U32, "Q": U64, "H": st.integers(0, 65535)}


def _codes(cls):
    fmt = cls.FORMAT.format.lstrip("<")
    out, n = [], ""
    for ch in fmt:
        if ch.isdigit():
            n += ch
        else:
            out += [ch] * (int(n) if n else 1)
            n = ""
    return out


@st.composite
def messages(draw, classes=tuple(p.MESSAGE_TYPES.values())):
    cls = draw(st.sampled_from(classes))
    values = {name: draw(CODE_STRATEGY[code]) for name, code in zip(cls.FIELDS, _codes(cls))}
    return cls(seq=draw(st.integers(0, 65535)), stamp_us=draw(U64), **values)


def test_crc_is_ccitt_false_like_the_crc_package():
    calc = Calculator(Crc16.IBM_3740)
    for data in (b"", b"123456789", bytes(range(256)), b"\x00" * 40):
        assert p.crc16(data) == calc.checksum(data)
    assert p.crc16(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value


def test_every_message_type_has_a_unique_id_and_fits_the_size_bound():
    ids = [cls.TYPE for cls in p.DEVICE_TO_HOST + p.HOST_TO_DEVICE]
    assert len(ids) == len(set(ids))
    for cls in p.MESSAGE_TYPES.values():
        assert len(cls.FIELDS) == len(_codes(cls))
        assert len(p.encode(cls())) - 1 <= p.MAX_ENCODED_LEN


@settings(max_examples=400, deadline=None)
@given(messages())
def test_round_trip(msg):
    frame = p.encode(msg)
    assert frame.endswith(b"\x00") and frame.count(0) == 1
    assert p.decode_frame(frame) == msg


@settings(max_examples=200, deadline=None)
@given(st.lists(messages(), min_size=1, max_size=20), st.lists(st.integers(1, 80), min_size=1, max_size=50))
def test_stream_decoding_is_independent_of_chunking(msgs, cuts):
    stream = b"".join(p.encode(m) for m in msgs)
    dec = p.StreamDecoder()
    out, i, k = [], 0, 0
    while i < len(stream):
        n = cuts[k % len(cuts)]
        out += dec.feed(stream[i:i + n])
        i, k = i + n, k + 1
    assert out == msgs
    assert dec.stats.frames == len(msgs) and dec.stats.dropped == 0 and dec.pending == 0


def test_nan_and_inf_travel_as_float32():
    msg = p.TorqueCommand(torque=float("nan"), vibration_amplitude=float("inf"))
    back = p.decode_frame(p.encode(msg))
    assert math.isnan(back.torque) and back.vibration_amplitude == float("inf")


def test_float_fields_are_little_endian_float32_at_documented_offsets():
    msg = p.TorqueCommand(seq=0x0102, stamp_us=0x1122334455667788, torque=0.5, vibration_amplitude=0.25,
                          vibration_frequency=150.0)
    from cobs import cobs
    body = cobs.decode(p.encode(msg)[:-1])
    assert body[0] == p.PROTOCOL_VERSION and body[1] == 0x41
    assert body[2:4] == b"\x02\x01" and body[4:12] == bytes.fromhex("8877665544332211")
    assert struct.unpack_from("<3f", body, 12) == (0.5, 0.25, 150.0)
    assert int.from_bytes(body[-2:], "little") == p.crc16(body[:-2])
    assert len(body) == 12 + 12 + 2


@pytest.mark.parametrize("bad", [
    p.Ping(nonce=-1), p.Ping(nonce=2**32), p.ImuSample(flags=256), p.Ping(seq=70000),
    p.TorqueCommand(torque=1e39), p.Ping(stamp_us=-5),
])
def test_encode_rejects_values_that_do_not_fit(bad):
    with pytest.raises(p.ProtocolError):
        p.encode(bad)


def test_encode_rejects_foreign_objects():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Fake(p.Message):
        TYPE = 0x41

    with pytest.raises(p.ProtocolError):
        p.encode(Fake())


def _frame(body_without_crc: bytes) -> bytes:
    from cobs import cobs
    return cobs.encode(body_without_crc + struct.pack("<H", p.crc16(body_without_crc))) + b"\x00"


@pytest.mark.parametrize("frame, counter", [
    (_frame(p.HEADER.pack(2, 0x43, 0, 0) + b"\0\0\0\0"), "bad_version"),
    (_frame(p.HEADER.pack(1, 0x7E, 0, 0) + b"\0\0\0\0"), "unknown_type"),
    (_frame(p.HEADER.pack(1, 0x43, 0, 0) + b"\0\0\0"), "bad_length"),
    (_frame(b"\x01\x43"), "truncated"),
    (b"\x05\x01\x02\x00", "corrupt"),  # COBS code points past the end
    (b"\x01" * (p.MAX_ENCODED_LEN + 10) + b"\x00", "oversize"),
])
def test_bad_frames_are_dropped_and_counted_by_reason(frame, counter):
    good = p.Ping(nonce=7)
    dec = p.StreamDecoder()
    out = dec.feed(frame + p.encode(good))
    assert out == [good]
    assert getattr(dec.stats, counter) == 1 and dec.stats.dropped == 1


def test_crc_error_is_counted_as_corrupt():
    frame = bytearray(p.encode(p.ImuSample(gyro_z=1.0)))
    frame[5] ^= 0x10 if frame[5] ^ 0x10 else 0x20
    dec = p.StreamDecoder()
    assert dec.feed(bytes(frame)) == [] and dec.stats.corrupt == 1


def test_oversize_run_split_over_many_chunks_is_dropped_once():
    dec = p.StreamDecoder()
    for _ in range(50):
        assert dec.feed(b"\x07" * 31) == []
    assert dec.pending <= p.MAX_ENCODED_LEN
    assert dec.feed(b"\x00" + p.encode(p.Recentre())) == [p.Recentre()]
    assert dec.stats.oversize == 1


def test_accept_filter_and_sequence_gaps():
    dec = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
    frames = [p.encode(p.TorqueSensorSample(seq=s)) for s in (10, 11, 14, 15)]
    frames.insert(1, p.encode(p.Ping()))  # host message on the device stream
    out = dec.feed(b"".join(frames))
    assert [m.seq for m in out] == [10, 11, 14, 15]
    assert dec.stats.unknown_type == 1 and dec.stats.lost == 2


def test_empty_frames_are_idle_filler():
    dec = p.StreamDecoder()
    assert dec.feed(b"\x00\x00\x00" + p.encode(p.Ping()) + b"\x00\x00") == [p.Ping()]
    assert dec.stats.dropped == 0


def test_sequencer_wraps():
    s = p.Sequencer(next_seq=65535)
    assert s.stamp(p.Ping(), 5).seq == 65535
    msg = s.stamp(p.Ping(), -3)
    assert msg.seq == 0 and msg.stamp_us == 0
