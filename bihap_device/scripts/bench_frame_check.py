#!/usr/bin/env python3
"""Residual error rate of the frame check under multi-byte corruption (prints numbers).

    python bihap_device/scripts/bench_frame_check.py [--bodies 1000000] [--seed 1] [--min-bytes 2] [--max-bytes 8]

Each trial takes a valid frame body (device telemetry, host commands, a MAC-carrying command),
replaces 2..8 distinct bytes with other random values (a multi-byte corruption: noise bursts,
a baud glitch, a buffer overrun) and asks whether the receiver would still accept it:

* protocol 1: CRC-16/CCITT-FALSE, then header (version, type) and payload-length checks;
* protocol 1 + the field checks of protocol 2 (``Message.problem``);
* protocol 2: CRC-32C, then header / length, then the field checks (the real decoder).

A corruption that is accepted is a *residual*: a garbage frame handed on as data. The same
messages are framed both ways, so the two protocols see the same payloads. The script also
prints the cost of each check per frame (pure-Python CRC-32C against binascii's C CRC-16).
"""
from __future__ import annotations

import argparse
import binascii
import os
import random
import struct
import sys
import time
import timeit

from cobs import cobs

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from bihap_device import protocol as p  # noqa: E402

V1_TYPES = {cls.TYPE: cls for cls in (p.ImuSample, p.MotorState, p.TorqueSensorSample, p.Pong, p.TorqueCommand,
                                      p.Config, p.Ping, p.Recentre)}
V1_STATUS = struct.Struct("<f5IB")  # protocol 1's Status payload


def _messages(rng: random.Random) -> list[p.Message]:
    out = []
    for _ in range(8):
        out += [
            p.ImuSample(seq=rng.randrange(65536), stamp_us=rng.getrandbits(36), gyro_x=rng.gauss(0, 0.3),
                        gyro_y=rng.gauss(0, 0.3), gyro_z=rng.gauss(0, 1.0), accel_x=rng.gauss(0, 0.5),
                        accel_y=rng.gauss(0, 0.5), accel_z=9.81 + rng.gauss(0, 0.2), quat_z=0.6, quat_w=0.8, flags=1),
            p.MotorState(seq=rng.randrange(65536), stamp_us=rng.getrandbits(36), speed=rng.uniform(-120, 120),
                         speed_target=rng.uniform(-120, 120), phase_voltage=rng.uniform(-6, 6),
                         torque_estimate=rng.uniform(-0.05, 0.05), torque_command=rng.uniform(-0.05, 0.05),
                         vibration_amplitude=rng.random(), mode=rng.randrange(2)),
            p.TorqueSensorSample(seq=rng.randrange(65536), stamp_us=rng.getrandbits(36),
                                 torque_z=rng.uniform(-0.05, 0.05)),
            p.Pong(seq=rng.randrange(65536), nonce=rng.getrandbits(32), ping_stamp_us=rng.getrandbits(40)),
            p.TorqueCommand(seq=rng.randrange(65536), stamp_us=rng.getrandbits(40), torque=rng.uniform(-0.05, 0.05),
                            vibration_amplitude=rng.random(), vibration_frequency=rng.uniform(0, 400)),
            p.Config(seq=rng.randrange(65536)), p.Ping(seq=rng.randrange(65536), nonce=rng.getrandbits(32)),
        ]
    return out


def _v1_body(msg: p.Message) -> bytes:
    body = p.HEADER.pack(1, msg.TYPE, msg.seq, msg.stamp_us) + msg.FORMAT.pack(*msg.payload_values())
    return body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def _v2_body(msg: p.Message, mac_key: bytes | None = None, counter: int = 0) -> bytes:
    return cobs.decode(p.encode(msg, mac_key=mac_key, counter=counter)[:-1])


def _v1_accepts(body: bytes, validate: bool) -> bool:
    """Protocol 1's receiver: CRC-16, version, type, length (and optionally protocol 2's field checks)."""
    if len(body) < 14 or binascii.crc_hqx(body[:-2], 0xFFFF) != struct.unpack_from("<H", body, len(body) - 2)[0]:
        return False
    version, type_id, seq, stamp = p.HEADER.unpack_from(body, 0)
    cls = V1_TYPES.get(type_id)
    if version != 1 or cls is None or len(body) - 14 != cls.FORMAT.size:
        return False
    if not validate:
        return True
    msg = cls(seq=seq, stamp_us=stamp, **dict(zip(cls.FIELDS, cls.FORMAT.unpack(body[12:-2]))))
    return msg.problem() is None


def _v2_accepts(body: bytes, validate: bool) -> bool:
    try:
        p._decode_body(body, validate)
    except p.ProtocolError:
        return False
    return True


def _corrupt(rng: random.Random, body: bytes, lo: int, hi: int) -> bytes:
    out = bytearray(body)
    for i in rng.sample(range(len(out)), min(len(out), rng.randint(lo, hi))):
        out[i] = (out[i] + rng.randrange(1, 256)) % 256  # a different value at each position
    return bytes(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", type=int, default=1_000_000, help="corrupted bodies per protocol")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--min-bytes", type=int, default=2)
    ap.add_argument("--max-bytes", type=int, default=8)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    msgs = _messages(rng)
    key = bytes(range(32))
    v1 = [_v1_body(m) for m in msgs]
    v2 = [_v2_body(m) for m in msgs] + [_v2_body(m, key, k + 1) for k, m in enumerate(msgs)
                                       if isinstance(m, p.HOST_TO_DEVICE)]
    assert all(_v1_accepts(b, True) for b in v1) and all(_v2_accepts(b, True) for b in v2)

    counts = {"v1_crc": 0, "v1_header": 0, "v1_fields": 0, "v2_crc": 0, "v2_header": 0, "v2_fields": 0}
    t0 = time.perf_counter()
    for _ in range(a.bodies):
        bad = _corrupt(rng, rng.choice(v1), a.min_bytes, a.max_bytes)
        if binascii.crc_hqx(bad[:-2], 0xFFFF) == struct.unpack_from("<H", bad, len(bad) - 2)[0]:
            counts["v1_crc"] += 1
            counts["v1_header"] += _v1_accepts(bad, False)
            counts["v1_fields"] += _v1_accepts(bad, True)
        bad = _corrupt(rng, rng.choice(v2), a.min_bytes, a.max_bytes)
        if p.crc32c(bad[:-4]) == struct.unpack_from("<I", bad, len(bad) - 4)[0]:
            counts["v2_crc"] += 1
            counts["v2_header"] += _v2_accepts(bad, False)
            counts["v2_fields"] += _v2_accepts(bad, True)
    elapsed = time.perf_counter() - t0

    n = a.bodies
    print(f"multi-byte corruption: {n} bodies per protocol, {a.min_bytes}..{a.max_bytes} distinct bytes replaced, "
          f"seed {a.seed} ({elapsed:.1f} s)")
    print(f"{'check':52s} {'passed':>8s} {'rate':>10s}")
    rows = [("protocol 1: CRC-16", "v1_crc"), ("protocol 1: CRC-16 + header/length", "v1_header"),
            ("protocol 1: CRC-16 + header/length + field checks", "v1_fields"),
            ("protocol 2: CRC-32C", "v2_crc"), ("protocol 2: CRC-32C + header/length", "v2_header"),
            ("protocol 2: CRC-32C + header/length + field checks", "v2_fields")]
    for label, key_ in rows:
        print(f"{label:52s} {counts[key_]:8d} {counts[key_] / n:10.2e}")
    print(f"expected for a random corruption: CRC-16 {n / 65536:.1f} ({1 / 65536:.2e}), "
          f"CRC-32C {n / 2**32:.4f} ({1 / 2**32:.2e})")

    body1, body2 = v1[0], v2[0]
    reps = 2000
    for label, fn in (("CRC-16 (binascii, C)", lambda: binascii.crc_hqx(body1[:-2], 0xFFFF)),
                      ("CRC-32C (pure Python)", lambda: p.crc32c(body2[:-4])),
                      ("protocol 2 decode + field checks", lambda: p._decode_body(body2))):
        us = min(timeit.repeat(fn, number=reps, repeat=9)) / reps * 1e6  # the least-disturbed run
        print(f"cost per {len(body2)}-byte ImuSample body: {label:34s} {us:6.2f} us "
              f"({us * 810 / 1e3:5.2f} ms/s at the device's 810 frames/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
