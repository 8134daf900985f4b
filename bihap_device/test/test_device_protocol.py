"""Wire protocol v2: round trips, CRC-32C, MAC trailer, field validation, error classification,
stream decoding in any chunking."""

import dataclasses
import math
import struct

import pytest
from crc import Calculator, Configuration
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_device import protocol as p

F32 = st.floats(width=32, allow_nan=False)
U8 = st.integers(0, 255)
U32 = st.integers(0, 2**32 - 1)
U64 = st.integers(0, 2**64 - 1)
CODE_STRATEGY = {"f": F32, "B": U8, "I": U32, "Q": U64, "H": st.integers(0, 65535)}
CRC32C = Configuration(width=32, polynomial=0x1EDC6F41, init_value=0xFFFFFFFF, final_xor_value=0xFFFFFFFF,
                       reverse_input=True, reverse_output=True)


def _codes(cls):
    """One code per field: a struct code, or ``("s", n)`` for an n-byte field."""
    fmt = cls.FORMAT.format.lstrip("<")
    out, n = [], ""
    for ch in fmt:
        if ch.isdigit():
            n += ch
        elif ch == "s":
            out.append(("s", int(n or 1)))
            n = ""
        else:
            out += [ch] * (int(n) if n else 1)
            n = ""
    return out


def _strategy(code):
    return st.binary(min_size=code[1], max_size=code[1]) if isinstance(code, tuple) else CODE_STRATEGY[code]


@st.composite
def messages(draw, classes=tuple(p.MESSAGE_TYPES.values())):  # noqa: B008 - evaluated once, on purpose
    cls = draw(st.sampled_from(classes))
    values = {name: draw(_strategy(code)) for name, code in zip(cls.FIELDS, _codes(cls))}
    return cls(seq=draw(st.integers(0, 65535)), stamp_us=draw(U64), **values)


def test_crc_is_crc32c_like_the_crc_package():
    calc = Calculator(CRC32C)
    for data in (b"", b"123456789", bytes(range(256)), b"\x00" * 40):
        assert p.crc32c(data) == calc.checksum(data)
    assert p.crc32c(b"123456789") == 0xE3069283  # the CRC-32C check value
    assert p.crc32c(b"56789", p.crc32c(b"1234")) == 0xE3069283  # continuation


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
    assert p.decode_frame(frame, validate=False) == msg  # random values: most are implausible


@settings(max_examples=200, deadline=None)
@given(messages(p.HOST_TO_DEVICE), U32, st.binary(min_size=16, max_size=32))
def test_authenticated_round_trip_carries_a_verifiable_mac(msg, counter, key):
    frame = p.encode(msg, mac_key=key, counter=counter)
    back = p.decode_frame(frame, validate=False)
    assert back == msg and back.tag is not None and back.tag.counter == counter
    assert back.tag.mac == p.frame_mac(key, back.tag.signed)
    assert p.frame_mac(b"another key of 16+ bytes", back.tag.signed) != back.tag.mac
    assert p.decode_frame(p.encode(msg), validate=False).tag is None


@settings(max_examples=200, deadline=None)
@given(st.lists(messages(), min_size=1, max_size=20), st.lists(st.integers(1, 80), min_size=1, max_size=50))
def test_stream_decoding_is_independent_of_chunking(msgs, cuts):
    stream = b"".join(p.encode(m) for m in msgs)
    dec = p.StreamDecoder(validate=False)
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
    assert int.from_bytes(body[-4:], "little") == p.crc32c(body[:-4])
    assert len(body) == 12 + 12 + 4
    # with the authentication trailer: type | 0x80, counter u32, 8 MAC bytes, then the CRC
    key = bytes(range(32))
    body = cobs.decode(p.encode(msg, mac_key=key, counter=7)[:-1])
    assert body[1] == 0x41 | p.AUTH_FLAG and len(body) == 12 + 12 + 4 + 8 + 4
    assert body[24:28] == b"\x07\x00\x00\x00"
    assert body[28:36] == p.frame_mac(key, body[:28])
    assert int.from_bytes(body[-4:], "little") == p.crc32c(body[:-4])


@pytest.mark.parametrize("bad", [
    p.Ping(nonce=-1), p.Ping(nonce=2**32), p.ImuSample(flags=256), p.Ping(seq=70000),
    p.TorqueCommand(torque=1e39), p.Ping(stamp_us=-5), p.Hello(host_nonce=b"short"),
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
    return cobs.encode(body_without_crc + struct.pack("<I", p.crc32c(body_without_crc))) + b"\x00"


def _motor_state_body(**values) -> bytes:
    fields = {**dict(zip(p.MotorState.FIELDS, p.MotorState().payload_values())), **values}
    return p.HEADER.pack(2, 0x02, 0, 0) + p.MotorState.FORMAT.pack(*(fields[n] for n in p.MotorState.FIELDS))


@pytest.mark.parametrize("frame, counter", [
    (_frame(p.HEADER.pack(1, 0x43, 0, 0) + b"\0\0\0\0"), "bad_version"),  # a protocol-1 sender
    (_frame(p.HEADER.pack(2, 0x7E, 0, 0) + b"\0\0\0\0"), "unknown_type"),
    (_frame(p.HEADER.pack(2, 0x43, 0, 0) + b"\0\0\0"), "bad_length"),
    (_frame(p.HEADER.pack(2, 0x43 | 0x80, 0, 0) + b"\0\0\0"), "bad_length"),  # trailer flag, no trailer
    (_frame(_motor_state_body(mode=11)), "invalid"),  # CRC-valid, impossible value
    (_frame(b"\x02\x43"), "truncated"),
    (b"\x05\x01\x02\x00", "corrupt"),  # COBS code points past the end
    (b"\x01" * (p.MAX_ENCODED_LEN + 10) + b"\x00", "oversize"),
])
def test_bad_frames_are_dropped_and_counted_by_reason(frame, counter):
    good = p.Ping(nonce=7)
    dec = p.StreamDecoder()
    out = dec.feed(frame + p.encode(good))
    assert out == [good]
    assert getattr(dec.stats, counter) == 1 and dec.stats.dropped == 1


@pytest.mark.parametrize("msg", [
    p.MotorState(mode=11), p.MotorState(speed=float("nan")), p.MotorState(vibration_amplitude=1.5),
    p.MotorState(phase_voltage=1e6), p.ImuSample(gyro_z=500.0), p.ImuSample(accel_x=float("inf")),
    p.ImuSample(flags=0x81), p.ImuSample(flags=1, quat_w=0.5), p.TorqueSensorSample(torque_z=3e4),
    p.Status(battery_voltage=-1.0), p.Status(faults=1 << 20), p.Status(mode=9), p.Status(session=5),
    p.Announce(auth=7), p.Announce(device_id=b"bad\x00id" + bytes(10)), p.HelloAck(auth=3),
    p.AuthResult(ok=2), p.ConfigResult(field=40), p.ConfigResult(reason=99),
])
def test_impossible_device_values_are_dropped_as_invalid(msg):
    dec = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
    assert dec.feed(p.encode(msg) + p.encode(p.Pong(nonce=3))) == [p.Pong(nonce=3)]
    assert dec.stats.invalid == 1 and dec.stats.dropped == 1
    assert type(p.decode_frame(p.encode(msg), validate=False)) is type(msg)  # the frame itself is well formed


def test_plausible_device_values_pass_validation():
    for msg in (p.ImuSample(gyro_z=0.3, accel_z=9.81, quat_w=1.0, flags=1), p.MotorState(speed=140.0, mode=1),
                p.TorqueSensorSample(torque_z=-1.9), p.Status(battery_voltage=12.2, faults=0x7F, session=1),
                p.Announce(device_id=p.encode_device_id("cube-01"), auth=1), p.ConfigResult(ok=0, field=7, reason=2)):
        assert msg.problem() is None, msg


def test_device_ids_are_printable_ascii_up_to_16_bytes():
    assert p.decode_device_id(p.encode_device_id("cube-01")) == "cube-01"
    assert p.encode_device_id("") == bytes(16) and p.decode_device_id(bytes(16)) == ""
    for bad in ("x" * 17, "with space", "ümlaut"):
        with pytest.raises(p.ProtocolError):
            p.encode_device_id(bad)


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


def test_resync_skips_to_the_next_delimiter_without_counting_a_bad_frame():
    dec = p.StreamDecoder()
    frames = [p.encode(p.Ping(seq=s, nonce=s)) for s in range(4)]
    dec.feed(frames[0])
    dec.resync()  # the reader discarded bytes: the stream goes on mid-frame
    out = dec.feed(frames[1][5:] + frames[2] + frames[3])
    assert [m.seq for m in out] == [2, 3]
    assert dec.stats.dropped == 0 and dec.stats.lost == 1  # frame 1 is lost, not corrupt


def test_skipped_types_are_counted_and_sequenced_not_decoded() -> None:
    """A skipped stream: CRC-checked, counted in frames and skipped, its sequence numbers noted
    (no false 'lost' on the next decoded frame); corrupt ones still count as corrupt."""
    frames = [p.encode(p.TorqueSensorSample(seq=i, stamp_us=1000 * i, torque_z=0.01)) if i % 3 else
              p.encode(p.ImuSample(seq=i, stamp_us=1000 * i, accel_z=9.81)) for i in range(12)]
    bad = bytearray(p.encode(p.TorqueSensorSample(seq=12, stamp_us=12000, torque_z=0.01)))
    bad[5] ^= 0x40  # a flipped bit: CRC mismatch
    dec = p.StreamDecoder(accept=p.DEVICE_TO_HOST, skip_types=frozenset({p.TorqueSensorSample.TYPE}))
    out = dec.feed(b"".join(frames) + bytes(bad) + p.encode(p.ImuSample(seq=13, stamp_us=13000, accel_z=9.81)))
    assert [type(m) for m in out] == [p.ImuSample] * 5
    assert [m.seq for m in out] == [0, 3, 6, 9, 13]
    assert (dec.stats.frames, dec.stats.skipped, dec.stats.corrupt, dec.stats.lost) == (13, 8, 1, 1)
    dec.skip_types = frozenset()
    assert [type(m) for m in dec.feed(frames[1])] == [p.TorqueSensorSample]
