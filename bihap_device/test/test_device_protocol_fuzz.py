"""Fuzz: >= 1e5 random and mutated frames; nothing escapes, every bad frame is counted,
and the valid frame after it is decoded. (The residual rate of multi-byte corruptions that
pass CRC-32C and field validation is measured by scripts/bench_frame_check.py, not here.)"""

import random
import struct

from cobs import cobs

from bihap_device import protocol as p

N_CASES = 100_000


def _valid_messages(rng):
    """One message of every type, with float32-exact values (as they come back off the wire)."""
    return [p.decode_frame(p.encode(m)) for m in _raw_messages(rng)]


def _raw_messages(rng):
    return [
        p.ImuSample(seq=rng.randrange(65536), stamp_us=rng.getrandbits(40), gyro_z=rng.uniform(-5, 5),
                    accel_z=9.81, quat_w=1.0, flags=1),
        p.MotorState(speed=rng.uniform(-100, 100), phase_voltage=rng.uniform(-6, 6)),
        p.TorqueSensorSample(torque_z=rng.uniform(-0.05, 0.05)),
        p.Status(battery_voltage=12.1, faults=rng.getrandbits(6)),
        p.Pong(nonce=rng.getrandbits(32), ping_stamp_us=rng.getrandbits(50)),
        p.TorqueCommand(torque=rng.uniform(-0.05, 0.05), vibration_amplitude=0.5, vibration_frequency=200),
        p.Config(), p.Ping(nonce=rng.getrandbits(32)), p.Recentre(),
        p.Announce(device_id=p.encode_device_id("cube-01"), auth=1),
        p.HelloAck(host_nonce=rng.randbytes(16), device_id=p.encode_device_id("cube-01"), auth=1,
                   challenge=rng.randbytes(16), proof=rng.randbytes(16)),
        p.AuthResult(ok=1), p.ConfigResult(ok=0, field=7, reason=2, config_seq=9),
        p.Hello(host_nonce=rng.randbytes(16)), p.Auth(challenge=rng.randbytes(16), proof=rng.randbytes(16)),
    ]


def _frames(pool):
    """Every pool message encoded plainly, host messages also with the authentication trailer."""
    out = [p.encode(m) for m in pool]
    out += [p.encode(m, mac_key=bytes(range(32)), counter=k + 1) for k, m in enumerate(pool)
            if isinstance(m, p.HOST_TO_DEVICE)]
    return out


def _mutate(rng, frame: bytes) -> bytes:
    """A bad frame that still ends with its delimiter."""
    body = bytearray(frame[:-1])
    kind = rng.randrange(7)
    if kind == 0:  # garbage of any bytes
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 120))) + b"\x00"
    if kind == 1:  # 1-3 distinct bit flips
        for bit in rng.sample(range(len(body) * 8), rng.randrange(1, 4)):
            body[bit // 8] ^= 1 << (bit % 8)
    elif kind == 2:  # truncated: bytes lost before the delimiter
        body = body[: rng.randrange(0, len(body))]
    elif kind == 3:  # one byte lost
        del body[rng.randrange(len(body))]
    elif kind == 4:  # one byte inserted
        body.insert(rng.randrange(len(body) + 1), rng.randrange(1, 256))
    elif kind == 5:  # one byte replaced
        i = rng.randrange(len(body))
        body[i] = (body[i] + rng.randrange(1, 256)) % 256
    else:  # well-formed CRC but bad header/length
        choice = rng.randrange(3)
        raw = bytearray(cobs.decode(bytes(body))[:-4])
        if choice == 0:
            raw[0] = rng.choice([0, 1, 3, 255])
        elif choice == 1:
            raw[1] = rng.choice([0x00, 0x0F, 0x40, 0x4F, 0x7F, 0xFF])
        else:
            raw += b"\x01"
        raw += struct.pack("<I", p.crc32c(bytes(raw)))
        return cobs.encode(bytes(raw)) + b"\x00"
    return bytes(body) + b"\x00"


def test_fuzz_random_and_mutated_frames():
    rng = random.Random(20240611)
    dec = p.StreamDecoder()
    pool = _valid_messages(rng)
    frames = _frames(pool)
    pool = [p.decode_frame(f) for f in frames]
    undetected = 0
    for case in range(N_CASES):
        k = rng.randrange(len(pool))
        bad = _mutate(rng, frames[k])
        expected_fragments = sum(1 for frag in bad.split(b"\x00") if frag)
        j = rng.randrange(len(pool))
        before = dec.stats.dropped
        stream = bad + frames[j]
        out = []
        cut = rng.randrange(len(stream) + 1)  # any chunking
        out += dec.feed(stream[:cut])
        out += dec.feed(stream[cut:])
        assert out and out[-1] == pool[j], f"case {case}: valid frame after a bad one not decoded"
        undetected += len(out) - 1  # a mutation that happens to pass CRC, header and length checks
        assert dec.stats.dropped - before + (len(out) - 1) == expected_fragments, f"case {case}"
    assert dec.stats.frames == N_CASES + undetected
    assert undetected == 0  # CRC-32C (+ field checks): ~2**-32 of random corruptions pass
    assert dec.pending == 0


def test_lost_delimiter_costs_exactly_the_next_frame():
    rng = random.Random(7)
    pool = _valid_messages(rng)
    dec = p.StreamDecoder()
    for _ in range(2000):
        a, b, c = (rng.choice(pool) for _ in range(3))
        stream = p.encode(a)[:-1] + p.encode(b) + p.encode(c)  # a's delimiter lost
        assert dec.feed(stream) == [c]
    assert dec.stats.dropped == 2000


def test_pure_noise_never_raises():
    rng = random.Random(3)
    dec = p.StreamDecoder()
    for _ in range(2000):
        dec.feed(bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300))))
    dec.feed(b"\x00")
    assert dec.feed(p.encode(p.Ping(nonce=1))) == [p.Ping(nonce=1)]
