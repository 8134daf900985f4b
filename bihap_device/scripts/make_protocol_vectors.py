#!/usr/bin/env python3
"""Write (or check) the protocol test vectors: ``bihap_device/test/data/protocol_vectors.json``.

Usage::

    ./bihap python bihap_device/scripts/make_protocol_vectors.py           # rewrite the file
    ./bihap python bihap_device/scripts/make_protocol_vectors.py --check   # exit 1 if it is stale

Everything comes from the Python encoder (:mod:`bihap_device.protocol`, the truth) with fixed
inputs, so the output is byte for byte the same on every run. A firmware author feeds every
``valid`` vector's ``wire`` bytes to the device decoder and expects ``fields``; feeds every
``invalid`` one and expects it dropped and counted under ``counter`` (the ``DecoderStats`` field
named there); and encodes ``fields`` and expects ``body`` / ``wire``. See ``bihap_device/PROTOCOL.md``.

Conventions of the file: bytes are lowercase hex; a float field holds the float32 value
(encoded, then decoded: what the wire carries) as a JSON number, exact; ``16s`` fields are hex.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from pathlib import Path

from cobs import cobs

from bihap_device import protocol as p
from bihap_device.session import device_proof, host_proof, session_key

OUT = Path(__file__).resolve().parents[1] / "test" / "data" / "protocol_vectors.json"

KEY = bytes(range(32))
"""Shared key of the keyed vectors (bytes 0x00..0x1f)."""
HOST_NONCE = bytes(range(16))
CHALLENGE = bytes(range(16, 32))
DEVICE_ID = p.encode_device_id("cube-01")
SESSION_KEY = session_key(KEY, HOST_NONCE, CHALLENGE, DEVICE_ID)


def _values(msg: p.Message) -> dict:
    out = {}
    for name in msg.FIELDS:
        v = getattr(msg, name)
        out[name] = v.hex() if isinstance(v, (bytes, bytearray)) else v
    return out


def _valid_messages() -> list[tuple[str, p.Message, int | None]]:
    """(name, message, MAC counter or None) for every message type; floats exact in float32."""
    did = DEVICE_ID
    return [
        ("ImuSample flat at rest, fused quaternion", p.ImuSample(
            seq=1, stamp_us=5000, gyro_x=0.001, gyro_y=-0.002, gyro_z=0.25, accel_x=0.1, accel_y=-0.05,
            accel_z=9.81, quat_x=0.0, quat_y=0.0, quat_z=0.1736, quat_w=0.9848, flags=p.IMU_FLAG_QUAT_VALID), None),
        ("ImuSample without quaternion", p.ImuSample(
            seq=2, stamp_us=10000, gyro_x=-1.5, gyro_y=0.5, gyro_z=-34.9, accel_x=-20.0, accel_y=3.0,
            accel_z=150.0, flags=0), None),
        ("MotorState velocity PID", p.MotorState(
            seq=3, stamp_us=20000, speed=52.5, speed_target=55.0, phase_voltage=-3.25, torque_estimate=0.0125,
            torque_command=0.01, vibration_amplitude=0.5, mode=p.MODE_VELOCITY_PID), None),
        ("MotorState feed-forward", p.MotorState(
            seq=4, stamp_us=30000, speed=-119.0, speed_target=-120.0, phase_voltage=6.0, torque_estimate=-0.05,
            torque_command=-0.05, vibration_amplitude=0.0, mode=p.MODE_FEEDFORWARD), None),
        ("TorqueSensorSample", p.TorqueSensorSample(seq=5, stamp_us=32000, torque_z=-0.0123), None),
        ("Status with WATCHDOG and LOW_BATTERY", p.Status(
            seq=6, stamp_us=100000, battery_voltage=10.25,
            faults=p.FAULT_BITS["WATCHDOG"] | p.FAULT_BITS["LOW_BATTERY"], watchdog_trips=3,
            commands_received=1234, rx_corrupt=2, rx_rejected=1, auth_failures=0, rx_unauthenticated=0,
            mode=p.MODE_VELOCITY_PID, session=p.AUTH_NONE), None),
        ("Status keyed session", p.Status(
            seq=7, stamp_us=200000, battery_voltage=12.2, faults=0, watchdog_trips=0, commands_received=99,
            rx_corrupt=0, rx_rejected=0, auth_failures=1, rx_unauthenticated=4, mode=p.MODE_FEEDFORWARD,
            session=p.AUTH_HMAC_SHA256), None),
        ("Pong", p.Pong(seq=8, stamp_us=250000, nonce=0x01020304, ping_stamp_us=1000), None),
        ("Announce keyless", p.Announce(seq=0, stamp_us=100, device_id=did, auth=p.AUTH_NONE, protocol=2), None),
        ("Announce keyed", p.Announce(seq=1, stamp_us=100100, device_id=did, auth=p.AUTH_HMAC_SHA256,
                                      protocol=2), None),
        ("HelloAck keyed (challenge, device proof)", p.HelloAck(
            seq=2, stamp_us=150000, host_nonce=HOST_NONCE, device_id=did, auth=p.AUTH_HMAC_SHA256, protocol=2,
            challenge=CHALLENGE, proof=device_proof(KEY, HOST_NONCE, CHALLENGE, did)), None),
        ("HelloAck keyless", p.HelloAck(seq=2, stamp_us=150000, host_nonce=HOST_NONCE, device_id=did,
                                        auth=p.AUTH_NONE, protocol=2), None),
        ("AuthResult ok", p.AuthResult(seq=3, stamp_us=160000, ok=1, reason=0), None),
        ("AuthResult refused: bad proof", p.AuthResult(seq=3, stamp_us=160000, ok=0, reason=1), None),
        ("ConfigResult applied", p.ConfigResult(seq=9, stamp_us=300000, ok=1, field=255, reason=0,
                                                config_seq=4), None),
        ("ConfigResult refused: torque_limit above the hard limit", p.ConfigResult(
            seq=10, stamp_us=300500, ok=0, field=p.Config.FIELDS.index("torque_limit"), reason=2,
            config_seq=5), None),
        ("Hello for cube-01", p.Hello(seq=0, stamp_us=1_000_000, host_nonce=HOST_NONCE, device_id=did,
                                      protocol=2), None),
        ("Hello for any device", p.Hello(seq=0, stamp_us=1_000_000, host_nonce=HOST_NONCE, protocol=2), None),
        ("Auth (host proof)", p.Auth(seq=1, stamp_us=1_001_000, challenge=CHALLENGE,
                                     proof=host_proof(KEY, CHALLENGE, HOST_NONCE, did)), None),
        ("TorqueCommand keyless", p.TorqueCommand(seq=2, stamp_us=1_002_000, torque=0.01,
                                                  vibration_amplitude=0.25, vibration_frequency=150.0), None),
        ("TorqueCommand with MAC, counter 1", p.TorqueCommand(seq=2, stamp_us=2000, torque=0.01), 1),
        ("Config defaults (velocity PID)", p.Config(seq=3, stamp_us=1_003_000), None),
        ("Config feed-forward with MAC, counter 2", p.Config(
            seq=3, stamp_us=1_003_000, mode=p.MODE_FEEDFORWARD, vel_p=0.2, vel_i=2.0, vel_d=0.0), 2),
        ("Ping", p.Ping(seq=1, stamp_us=1000, nonce=0x01020304), None),
        ("Ping with MAC, counter 3", p.Ping(seq=4, stamp_us=1_004_000, nonce=7), 3),
        ("Recentre", p.Recentre(seq=5, stamp_us=1_005_000), None),
        ("Recentre with MAC, counter 4", p.Recentre(seq=5, stamp_us=1_005_000), 4),
    ]


def _wire(msg: p.Message, counter: int | None) -> bytes:
    if counter is None:
        return p.encode(msg)
    return p.encode(msg, mac_key=SESSION_KEY, counter=counter)


def _frame_from_body(body: bytes) -> bytes:
    """A body with a fresh, correct CRC, framed: for vectors that must pass the CRC and fail later."""
    body = body + struct.pack("<I", p.crc32c(body))
    return cobs.encode(body) + b"\x00"


def _raw_body(version: int, type_byte: int, payload: bytes, seq: int = 1, stamp_us: int = 1000) -> bytes:
    return p.HEADER.pack(version, type_byte, seq, stamp_us) + payload


def _invalid() -> list[dict]:
    ping = p.encode(p.Ping(seq=1, stamp_us=1000, nonce=0x01020304))
    body = cobs.decode(ping[:-1])
    out = []

    def add(name: str, wire: bytes, reason: str, counter: str, detail: str) -> None:
        out.append({"name": name, "wire": wire.hex(), "reason": reason, "counter": counter, "detail": detail})

    flipped = bytearray(body)
    flipped[12] ^= 0x01
    add("bad CRC: one payload bit flipped", cobs.encode(bytes(flipped)) + b"\x00", "CorruptFrame", "corrupt",
        "Ping with bit 0 of byte 12 flipped after the CRC was computed")
    bad_crc = bytearray(body)
    bad_crc[-1] ^= 0xFF
    add("bad CRC: CRC byte changed", cobs.encode(bytes(bad_crc)) + b"\x00", "CorruptFrame", "corrupt",
        "last CRC byte inverted")
    wire = bytearray(ping)
    wire[0] = 0x30  # first code byte points past the end of the frame
    add("bad COBS: code byte past the end", bytes(wire), "CorruptFrame", "corrupt",
        "the first COBS code byte says 0x30 bytes follow; fewer do before the delimiter")
    add("truncated: 8-byte body", cobs.encode(body[:8]) + b"\x00", "TruncatedFrame", "truncated",
        "body shorter than header (12) + CRC (4)")
    add("wrong length: Ping payload 3 bytes", _frame_from_body(_raw_body(2, p.Ping.TYPE, b"\x04\x03\x02")),
        "BadLength", "bad_length", "CRC valid, payload 3 bytes where Ping has 4")
    add("wrong length: TorqueCommand payload 16 bytes",
        _frame_from_body(_raw_body(2, p.TorqueCommand.TYPE, bytes(16))), "BadLength", "bad_length",
        "CRC valid, payload 16 bytes where TorqueCommand has 12")
    add("unknown type 0x3f", _frame_from_body(_raw_body(2, 0x3F, b"")), "UnknownType", "unknown_type",
        "CRC valid, message type 0x3f is not defined")
    add("unknown type 0x00", _frame_from_body(_raw_body(2, 0x00, b"")), "UnknownType", "unknown_type",
        "CRC valid, message type 0x00 is not defined")
    add("bad version 1", _frame_from_body(_raw_body(1, p.Ping.TYPE, struct.pack("<I", 1))), "BadVersion",
        "bad_version", "CRC valid, version byte 1 (protocol v1 is not spoken)")
    imu = p.ImuSample.FORMAT.pack(0.0, 0.0, 41.0, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 1.0, 0)
    add("out of range: ImuSample gyro_z 41 rad/s", _frame_from_body(_raw_body(2, p.ImuSample.TYPE, imu)),
        "InvalidValue", "invalid", "|gyro| must be <= 40 rad/s")
    imu_nan = p.ImuSample.FORMAT.pack(float("nan"), 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 1.0, 0)
    add("out of range: ImuSample gyro_x NaN", _frame_from_body(_raw_body(2, p.ImuSample.TYPE, imu_nan)),
        "InvalidValue", "invalid", "non-finite float")
    imu_q = p.ImuSample.FORMAT.pack(0.0, 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 0.5, 1)
    add("out of range: ImuSample quaternion not unit", _frame_from_body(_raw_body(2, p.ImuSample.TYPE, imu_q)),
        "InvalidValue", "invalid", "flagged valid, |q|^2 = 0.25")
    imu_flags = p.ImuSample.FORMAT.pack(0.0, 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 1.0, 0x02)
    add("out of range: ImuSample undefined flag bit", _frame_from_body(_raw_body(2, p.ImuSample.TYPE, imu_flags)),
        "InvalidValue", "invalid", "flags bit 1 is undefined")
    motor = p.MotorState.FORMAT.pack(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2)
    add("out of range: MotorState mode 2", _frame_from_body(_raw_body(2, p.MotorState.TYPE, motor)),
        "InvalidValue", "invalid", "mode must be 0 or 1")
    status = p.Status.FORMAT.pack(12.0, 1 << 7, 0, 0, 0, 0, 0, 0, 0, 0)
    add("out of range: Status undefined fault bit 7", _frame_from_body(_raw_body(2, p.Status.TYPE, status)),
        "InvalidValue", "invalid", "fault bits above bit 6 are undefined")
    announce = p.Announce.FORMAT.pack(b"cube 01".ljust(16, b"\x00"), 0, 2)
    add("out of range: Announce device id with a space",
        _frame_from_body(_raw_body(2, p.Announce.TYPE, announce)), "InvalidValue", "invalid",
        "device ids are printable ASCII without spaces")
    add("oversize: 100 bytes without a delimiter", b"\x01" * 100 + b"\x00", "BadLength", "oversize",
        "longer than the longest valid frame (95 bytes without the delimiter)")
    good = p.encode(p.TorqueCommand(seq=2, stamp_us=2000, torque=0.01), mac_key=SESSION_KEY, counter=1)
    tampered_body = bytearray(cobs.decode(good[:-1]))
    tampered_body[-5] ^= 0x01  # last MAC byte; the CRC is recomputed, so only the MAC check catches it
    add("bad MAC: TorqueCommand, last MAC byte changed, CRC recomputed",
        _frame_from_body(bytes(tampered_body[:-4])), "BadMac", "rx_unauthenticated",
        "decodes (CRC valid); the session's MAC check refuses it (device: Status.rx_unauthenticated)")
    return out


def build() -> dict:
    """The whole vector file as a JSON-ready dict."""
    valid = []
    for name, msg, counter in _valid_messages():
        wire = _wire(msg, counter)
        decoded = p.decode_frame(wire)  # float fields as float32 holds them
        entry = {
            "name": name,
            "type": type(msg).__name__,
            "type_id": msg.TYPE,
            "direction": "device_to_host" if isinstance(msg, p.DEVICE_TO_HOST) else "host_to_device",
            "seq": msg.seq,
            "stamp_us": msg.stamp_us,
            "fields": _values(decoded),
        }
        if counter is not None:
            entry["mac"] = {"counter": counter, "mac": decoded.tag.mac.hex()}
        entry["body"] = cobs.decode(wire[:-1]).hex()
        entry["wire"] = wire.hex()
        valid.append(entry)
    return {
        "about": "Bi-Hap wire protocol v2 test vectors; generated by bihap_device/scripts/make_protocol_vectors.py "
                 "from bihap_device/protocol.py; see bihap_device/PROTOCOL.md",
        "protocol_version": p.PROTOCOL_VERSION,
        "crc32c": {"poly_reflected": "0x82f63b78", "poly": "0x1edc6f41", "init": "0xffffffff",
                   "xorout": "0xffffffff", "reflect_in": True, "reflect_out": True,
                   "check_input": "123456789", "check": f"0x{p.crc32c(b'123456789'):08x}"},
        "handshake": {
            "key": KEY.hex(), "device_id": DEVICE_ID.hex(), "host_nonce": HOST_NONCE.hex(),
            "challenge": CHALLENGE.hex(),
            "device_proof": device_proof(KEY, HOST_NONCE, CHALLENGE, DEVICE_ID).hex(),
            "host_proof": host_proof(KEY, CHALLENGE, HOST_NONCE, DEVICE_ID).hex(),
            "session_key": SESSION_KEY.hex(),
        },
        "valid": valid,
        "invalid": _invalid(),
    }


def render() -> str:
    """The file's exact text."""
    return json.dumps(build(), indent=1, sort_keys=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed file; exit 1 when it differs")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        same = args.out.is_file() and args.out.read_text(encoding="utf-8") == text
        print(f"{args.out}: {'up to date' if same else 'STALE: rerun without --check'}")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
