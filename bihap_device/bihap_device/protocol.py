"""Bi-Hap device wire protocol, version 2 (rclpy-free).

One frame on the wire is::

    COBS( body ) 0x00        body = header | payload | [counter | mac] | crc32c

* ``header`` (12 bytes, little-endian): ``version:u8  type:u8  seq:u16  stamp_us:u64``.
  Bit 7 of ``type`` (:data:`AUTH_FLAG`) says the frame carries the authentication
  trailer; the message type is ``type & 0x7F``.
* ``payload``: fixed layout per message type (see the ``FORMAT`` of each class and
  the tables in ``bihap_device/PROTOCOL.md``). Floats are IEEE-754 **float32,
  little-endian**; integers are unsigned little-endian; ``16s`` fields are raw bytes.
* ``counter | mac`` (12 bytes, only with :data:`AUTH_FLAG`): a u32 counter that increases
  with every authenticated frame of a session, and the first 8 bytes of
  HMAC-SHA256(session key, header | payload | counter). The session key comes from the
  handshake (:mod:`bihap_device.session`); a receiver rejects a bad MAC and any counter
  not above the last one it accepted (replay).
* ``crc32c``: CRC-32C (Castagnoli: poly 0x1EDC6F41 reflected = 0x82F63B78, init and
  xorout 0xFFFFFFFF; check value of ``"123456789"`` is 0xE3069283) over everything
  before it, stored little-endian (:func:`crc32c`, PyPI ``google-crc32c``).
* COBS (PyPI ``cobs``) removes every 0x00 from the body, so 0x00 only ever appears
  as the frame delimiter and a receiver resynchronises at the next 0x00 after any
  error. Runs of 0x00 (empty frames) are legal idle/sync filler and ignored.

A frame that passes the CRC is still checked field by field (:meth:`Message.problem`):
device telemetry with values no device can produce (a non-finite float, an unknown
mode, undefined fault bits, a "valid" quaternion that is not a unit quaternion, ...)
is dropped and counted as ``invalid``, never handed on as data.

``seq`` counts frames per direction and sender modulo 2**16; ``stamp_us`` is the
sender's monotonic clock in microseconds (the device's clock for device frames,
the host's for host frames).

Use :func:`encode` to produce one complete delimited frame and
:class:`StreamDecoder` to turn a byte stream in any chunking into messages; bad
frames are dropped and counted in :attr:`StreamDecoder.stats`, never raised.

Version 1 (CRC-16, no handshake, no authentication) is not spoken any more: a v1 peer's
frames are dropped as ``bad_version`` and it never hears a v2 frame it accepts.
"""

from __future__ import annotations

import dataclasses
import hmac
import math
import struct
from dataclasses import dataclass, field
from typing import ClassVar, Union

import google_crc32c
from cobs import cobs

__all__ = [
    "PROTOCOL_VERSION",
    "HEADER",
    "MAX_BODY_LEN",
    "MAX_ENCODED_LEN",
    "FAULT_BITS",
    "MODE_VELOCITY_PID",
    "MODE_FEEDFORWARD",
    "IMU_FLAG_QUAT_VALID",
    "AUTH_FLAG",
    "MAC_LEN",
    "AUTH_NONE",
    "AUTH_HMAC_SHA256",
    "DEVICE_ID_LEN",
    "NONCE_LEN",
    "PROOF_LEN",
    "AUTH_REASONS",
    "CONFIG_REASONS",
    "ProtocolError",
    "CorruptFrame",
    "TruncatedFrame",
    "BadVersion",
    "UnknownType",
    "BadLength",
    "InvalidValue",
    "AuthTag",
    "Message",
    "ImuSample",
    "MotorState",
    "TorqueSensorSample",
    "Status",
    "Pong",
    "Announce",
    "HelloAck",
    "AuthResult",
    "ConfigResult",
    "TorqueCommand",
    "Config",
    "Ping",
    "Recentre",
    "Hello",
    "Auth",
    "COMMANDS",
    "DEVICE_TO_HOST",
    "HOST_TO_DEVICE",
    "MESSAGE_TYPES",
    "crc32c",
    "frame_mac",
    "encode_device_id",
    "decode_device_id",
    "encode",
    "decode_frame",
    "DecoderStats",
    "StreamDecoder",
]

PROTOCOL_VERSION = 2
"""Version byte carried by every frame; a receiver drops other versions (``bad_version``)."""

HEADER = struct.Struct("<BBHQ")
"""version u8, type u8, seq u16, stamp_us u64 (12 bytes)."""

CRC = struct.Struct("<I")
"""CRC-32C, little-endian, last 4 bytes of the body."""

AUTH_FLAG = 0x80
"""Bit of the header's type byte: the frame carries ``counter u32 | mac[8]`` before the CRC."""
MAC_LEN = 8
"""Bytes of HMAC-SHA256 kept as the frame MAC (64 bits: forging one takes ~2**63 tries)."""
COUNTER = struct.Struct("<I")
AUTH_TRAILER_LEN = COUNTER.size + MAC_LEN

AUTH_NONE = 0
"""Announce/HelloAck.auth: the device accepts a host without a key (serial links)."""
AUTH_HMAC_SHA256 = 1
"""Announce/HelloAck.auth: the host must prove the shared key (HMAC-SHA256 challenge)."""
DEVICE_ID_LEN = 16
"""Bytes of a device id on the wire: printable ASCII, NUL-padded."""
NONCE_LEN = 16
PROOF_LEN = 16

AUTH_REASONS: dict[int, str] = {
    0: "ok",
    1: "bad proof (wrong key)",
    2: "no challenge pending (Auth without a fresh HelloAck)",
    3: "busy: another host holds the session",
    4: "wrong device id",
    5: "key required: the device accepts only authenticated hosts",
}
"""AuthResult.reason codes."""

CONFIG_REASONS: dict[int, str] = {
    0: "ok",
    1: "not finite",
    2: "above the firmware's hard limit",
    3: "below the minimum (must be > 0 or >= 0)",
    4: "unknown rendering mode",
    5: "above the supply voltage",
}
"""ConfigResult.reason codes."""

MODE_VELOCITY_PID = 0
"""Rendering mode: the paper's torque -> speed target -> SimpleFOC velocity PID."""
MODE_FEEDFORWARD = 1
"""Rendering mode: model-based feedforward voltage + velocity PID correction."""

IMU_FLAG_QUAT_VALID = 0x01
"""ImuSample.flags bit: the quaternion fields hold a fused orientation."""

FAULT_BITS: dict[str, int] = {
    "WATCHDOG": 1 << 0,  # command watchdog tripped: torque forced to zero until the next host frame
    "SPEED_LIMIT": 1 << 1,  # speed target clamped at the speed limit (torque not rendered)
    "VOLTAGE_SAT": 1 << 2,  # phase voltage at the limit during the last status period
    "CMD_REJECTED": 1 << 3,  # a host frame was rejected (NaN/Inf or out of range) since the last status
    "LOW_BATTERY": 1 << 4,  # battery below 10.5 V (3S)
    "IMU_FAULT": 1 << 5,  # IMU not responding
    "AUTH_REFUSED": 1 << 6,  # a peer failed the handshake or sent unauthenticated commands since the last status
}
"""Status.faults bitmask (device -> host)."""


class ProtocolError(ValueError):
    """Base class of everything that makes a frame unusable."""


class CorruptFrame(ProtocolError):
    """COBS decoding failed or the CRC does not match."""


class TruncatedFrame(ProtocolError):
    """Frame shorter than header + CRC."""


class BadVersion(ProtocolError):
    """Version byte is not :data:`PROTOCOL_VERSION`."""


class UnknownType(ProtocolError):
    """Message type byte is not a known message type."""


class BadLength(ProtocolError):
    """Payload length does not match the message type's layout."""


class InvalidValue(ProtocolError):
    """CRC-valid frame whose field values no sender can produce (see :meth:`Message.problem`)."""


@dataclass(frozen=True)
class AuthTag:
    """The authentication trailer of a received frame.

    counter: the sender's frame counter. mac: the 8 MAC bytes received. signed: the bytes
    the MAC covers (header | payload | counter), for the receiver to verify.
    """

    counter: int
    mac: bytes
    signed: bytes


def frame_mac(key: bytes, signed: bytes) -> bytes:
    """The frame MAC: the first :data:`MAC_LEN` bytes of HMAC-SHA256(key, signed)."""
    return hmac.digest(key, signed, "sha256")[:MAC_LEN]


def encode_device_id(device_id: str) -> bytes:
    """A device id as its 16 wire bytes (printable ASCII, NUL-padded).

    Raises:
        ProtocolError: longer than 16 bytes or not printable ASCII.
    """
    raw = device_id.encode("utf-8")
    if len(raw) > DEVICE_ID_LEN or not all(0x20 < b < 0x7F for b in raw):
        raise ProtocolError(f"device id {device_id!r} must be 0..{DEVICE_ID_LEN} printable ASCII characters "
                            "without spaces")
    return raw.ljust(DEVICE_ID_LEN, b"\x00")


def decode_device_id(raw: bytes) -> str:
    """The device id carried in ``raw`` ('' for all zeros); raises ProtocolError when malformed."""
    text = raw.rstrip(b"\x00")
    if b"\x00" in text or not all(0x20 < b < 0x7F for b in text):
        raise ProtocolError("malformed device id")
    return text.decode("ascii")


def _finite(msg: "Message", names: tuple[str, ...]) -> str | None:
    values = map(msg.__dict__.__getitem__, names)
    if all(map(math.isfinite, values)):  # (the common case in C: no Python loop at 800 frames/s)
        return None
    for name in names:
        if not math.isfinite(getattr(msg, name)):
            return f"{name} not finite"
    return None


def _bounded(msg: "Message", bound: float, names: tuple[str, ...]) -> str | None:
    values = tuple(map(msg.__dict__.__getitem__, names))
    if all(map(math.isfinite, values)) and max(map(abs, values)) <= bound:  # (C: no Python loop)
        return None
    for name in names:
        v = getattr(msg, name)
        if not abs(v) <= bound:
            return f"{name} = {v} outside +-{bound}"
    return None


@dataclass(frozen=True, kw_only=True)
class Message:
    """Common part of every message.

    Attributes:
        seq: frame sequence number, 0..65535 (wraps), per sender and direction.
        stamp_us: sender's monotonic time in microseconds, 0..2**64-1.
        tag: the authentication trailer of a received frame (None: the frame had none);
            set by the decoder, ignored by :func:`encode` and by ``==``.
    """

    TYPE: ClassVar[int] = -1
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")
    FIELDS: ClassVar[tuple[str, ...]] = ()

    seq: int = 0
    stamp_us: int = 0
    tag: AuthTag | None = field(default=None, compare=False, repr=False)

    def problem(self) -> str | None:
        """Why these field values cannot come from a working sender (None: plausible).

        Device -> host messages check ranges and enumerations; host -> device messages
        are checked by the firmware instead (a rejected command is counted there).
        """
        return None

    @property
    def stamp(self) -> float:
        """Sender time in seconds."""
        return self.stamp_us * 1e-6

    def payload_values(self) -> tuple:
        """Payload fields in wire order."""
        return tuple(map(self.__dict__.__getitem__, self.FIELDS))


# ---------------------------------------------------------------- device -> host


@dataclass(frozen=True, kw_only=True)
class ImuSample(Message):
    """IMU sample, 200 Hz (device -> host).

    gyro_*: angular velocity in the device body frame (x fwd, y left, z up), rad/s.
    accel_*: specific force (includes the reaction to gravity: +9.81 on z at rest, flat), m/s^2.
    quat_*: fused orientation of the body in the device's world frame, ROS order (x, y, z, w);
        meaningful only when ``flags & IMU_FLAG_QUAT_VALID``.
    """

    TYPE: ClassVar[int] = 0x01
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<10fB")
    FIELDS: ClassVar[tuple[str, ...]] = (
        "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
        "quat_x", "quat_y", "quat_z", "quat_w", "flags",
    )
    gyro_x: float = 0.0
    gyro_y: float = 0.0
    gyro_z: float = 0.0
    accel_x: float = 0.0
    accel_y: float = 0.0
    accel_z: float = 0.0
    quat_x: float = 0.0
    quat_y: float = 0.0
    quat_z: float = 0.0
    quat_w: float = 1.0
    flags: int = 0

    @property
    def quat_valid(self) -> bool:
        """True when the quaternion fields carry a fused orientation."""
        return bool(self.flags & IMU_FLAG_QUAT_VALID)

    def problem(self) -> str | None:
        """Finite values, |gyro| <= 40 rad/s (GY-95T: +-2000 deg/s), |accel| <= 160 m/s^2 (+-16 g),
        only defined flag bits, a unit quaternion (|q|^2 within 1 %) when flagged valid."""
        bad = (_finite(self, self.FIELDS[:10]) or _bounded(self, 40.0, self.FIELDS[0:3])
               or _bounded(self, 160.0, self.FIELDS[3:6]))
        if bad:
            return bad
        if self.flags & ~IMU_FLAG_QUAT_VALID:
            return f"undefined flag bits 0x{self.flags:02x}"
        if self.quat_valid:
            n2 = self.quat_x ** 2 + self.quat_y ** 2 + self.quat_z ** 2 + self.quat_w ** 2
            if not abs(n2 - 1.0) <= 0.01:
                return f"quaternion norm^2 {n2:.4g} is not 1"
        return None


@dataclass(frozen=True, kw_only=True)
class MotorState(Message):
    """Flywheel motor state, 100 Hz (device -> host).

    speed: measured (filtered) flywheel speed relative to the body, rad/s.
    speed_target: velocity-loop target, rad/s.
    phase_voltage: q-axis voltage command Uq, V.
    torque_estimate: device estimate of the reaction torque on the body, -J*dw/dt, N*m.
    torque_command: torque the firmware is rendering now (after watchdog/limits), N*m.
    vibration_amplitude: vibration amplitude in use, 0..1.
    mode: rendering mode (MODE_*).
    """

    TYPE: ClassVar[int] = 0x02
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<6fB")
    FIELDS: ClassVar[tuple[str, ...]] = (
        "speed", "speed_target", "phase_voltage", "torque_estimate",
        "torque_command", "vibration_amplitude", "mode",
    )
    speed: float = 0.0
    speed_target: float = 0.0
    phase_voltage: float = 0.0
    torque_estimate: float = 0.0
    torque_command: float = 0.0
    vibration_amplitude: float = 0.0
    mode: int = MODE_VELOCITY_PID

    def problem(self) -> str | None:
        """Finite values, speeds within +-1000 rad/s, |Uq| <= 30 V, torques within +-2 N*m,
        vibration in [0, 1], a known mode."""
        bad = (_finite(self, self.FIELDS[:6]) or _bounded(self, 1000.0, self.FIELDS[0:2])
               or _bounded(self, 30.0, ("phase_voltage",)) or _bounded(self, 2.0, self.FIELDS[3:5]))
        if bad:
            return bad
        if not 0.0 <= self.vibration_amplitude <= 1.0:
            return f"vibration_amplitude {self.vibration_amplitude} outside [0, 1]"
        if self.mode not in RENDERING_MODES:
            return f"unknown mode {self.mode}"
        return None


@dataclass(frozen=True, kw_only=True)
class TorqueSensorSample(Message):
    """Test-rig torque sensor sample, 500 Hz (device/rig -> host).

    torque_z: measured torque about the device z axis acting on the body, N*m (CCW positive).
    """

    TYPE: ClassVar[int] = 0x03
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<f")
    FIELDS: ClassVar[tuple[str, ...]] = ("torque_z",)
    torque_z: float = 0.0

    def problem(self) -> str | None:
        """Finite and within +-2.5 N*m (the rig sensor is a +-2 N*m class part, clipped there)."""
        return _finite(self, self.FIELDS) or _bounded(self, 2.5, self.FIELDS)


@dataclass(frozen=True, kw_only=True)
class Status(Message):
    """Device status, 10 Hz and right after a Config (device -> host).

    battery_voltage: V. faults: FAULT_BITS mask. watchdog_trips: since boot.
    commands_received: valid host frames since boot. rx_corrupt: host frames the device
    dropped (framing/CRC/...). rx_rejected: host frames rejected for their values.
    auth_failures: handshakes the device refused (wrong key, wrong id, busy) since boot.
    rx_unauthenticated: command frames dropped because their sender had no session, or a
    bad MAC, or a replayed counter, since boot. mode: rendering mode in use (MODE_*).
    session: AUTH_NONE (0) an unauthenticated session, AUTH_HMAC_SHA256 (1) an
    authenticated one (the status goes to the session's host only).
    """

    TYPE: ClassVar[int] = 0x04
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<f7IBB")
    FIELDS: ClassVar[tuple[str, ...]] = (
        "battery_voltage", "faults", "watchdog_trips", "commands_received",
        "rx_corrupt", "rx_rejected", "auth_failures", "rx_unauthenticated", "mode", "session",
    )
    battery_voltage: float = 0.0
    faults: int = 0
    watchdog_trips: int = 0
    commands_received: int = 0
    rx_corrupt: int = 0
    rx_rejected: int = 0
    auth_failures: int = 0
    rx_unauthenticated: int = 0
    mode: int = MODE_VELOCITY_PID
    session: int = AUTH_NONE

    def problem(self) -> str | None:
        """Battery within [0, 60] V, only defined fault bits, known mode and session kind."""
        if not 0.0 <= self.battery_voltage <= 60.0:
            return f"battery_voltage {self.battery_voltage} outside [0, 60] V"
        if self.faults & ~ALL_FAULT_BITS:
            return f"undefined fault bits 0x{self.faults:x}"
        if self.mode not in RENDERING_MODES:
            return f"unknown mode {self.mode}"
        if self.session not in (AUTH_NONE, AUTH_HMAC_SHA256):
            return f"unknown session kind {self.session}"
        return None


@dataclass(frozen=True, kw_only=True)
class Pong(Message):
    """Answer to a Ping (device -> host).

    nonce: the Ping's nonce. ping_stamp_us: the Ping's header stamp (host clock), us.
    """

    TYPE: ClassVar[int] = 0x05
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IQ")
    FIELDS: ClassVar[tuple[str, ...]] = ("nonce", "ping_stamp_us")
    nonce: int = 0
    ping_stamp_us: int = 0


def _device_id_problem(raw: bytes) -> str | None:
    try:
        decode_device_id(raw)
    except ProtocolError as exc:
        return str(exc)
    return None


@dataclass(frozen=True, kw_only=True)
class Announce(Message):
    """"A Bi-Hap device is here" (device -> host): sent to a peer without a session, at once
    when it connects and every 0.1 s after. A host speaks only after it heard a valid
    device frame, so whatever else sits behind a port never receives a byte.

    device_id: 16 B, printable ASCII, NUL-padded. auth: AUTH_NONE | AUTH_HMAC_SHA256.
    protocol: highest protocol version the device speaks.
    """

    TYPE: ClassVar[int] = 0x06
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<16sBB")
    FIELDS: ClassVar[tuple[str, ...]] = ("device_id", "auth", "protocol")
    device_id: bytes = bytes(DEVICE_ID_LEN)
    auth: int = AUTH_NONE
    protocol: int = PROTOCOL_VERSION

    def problem(self) -> str | None:
        """Well-formed id, known auth kind."""
        if self.auth not in (AUTH_NONE, AUTH_HMAC_SHA256):
            return f"unknown auth kind {self.auth}"
        return _device_id_problem(self.device_id)


@dataclass(frozen=True, kw_only=True)
class HelloAck(Message):
    """Answer to a Hello (device -> host).

    host_nonce: the Hello's nonce, echoed. device_id, auth, protocol: as in Announce.
    challenge: fresh random bytes the host must sign in its Auth (zeros with AUTH_NONE).
    proof: HMAC-SHA256(key, "bihap/2 device" | host_nonce | challenge | device_id)[:16]: the
    device proves it holds the key (zeros with AUTH_NONE). With AUTH_NONE the session is
    established by this frame; with AUTH_HMAC_SHA256 by the AuthResult after the host's Auth.
    """

    TYPE: ClassVar[int] = 0x07
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<16s16sBB16s16s")
    FIELDS: ClassVar[tuple[str, ...]] = ("host_nonce", "device_id", "auth", "protocol", "challenge", "proof")
    host_nonce: bytes = bytes(NONCE_LEN)
    device_id: bytes = bytes(DEVICE_ID_LEN)
    auth: int = AUTH_NONE
    protocol: int = PROTOCOL_VERSION
    challenge: bytes = bytes(NONCE_LEN)
    proof: bytes = bytes(PROOF_LEN)

    def problem(self) -> str | None:
        """Well-formed id, known auth kind."""
        if self.auth not in (AUTH_NONE, AUTH_HMAC_SHA256):
            return f"unknown auth kind {self.auth}"
        return _device_id_problem(self.device_id)


@dataclass(frozen=True, kw_only=True)
class AuthResult(Message):
    """Outcome of a handshake (device -> host): ok 1 = session established (after Auth), ok 0 =
    refused, ``reason`` one of :data:`AUTH_REASONS`. A refused TCP peer is disconnected."""

    TYPE: ClassVar[int] = 0x08
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BB")
    FIELDS: ClassVar[tuple[str, ...]] = ("ok", "reason")
    ok: int = 0
    reason: int = 0

    def problem(self) -> str | None:
        """ok in {0, 1}, a known reason."""
        if self.ok not in (0, 1) or self.reason not in AUTH_REASONS:
            return f"ok {self.ok} / reason {self.reason} undefined"
        return None


@dataclass(frozen=True, kw_only=True)
class ConfigResult(Message):
    """Answer to every Config (device -> host): ok 1 = applied; ok 0 = refused whole (nothing
    changed) because field ``field`` (index into :attr:`Config.FIELDS`, 255 = none) is
    ``reason`` (:data:`CONFIG_REASONS`). config_seq: the Config frame's seq."""

    TYPE: ClassVar[int] = 0x09
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BBBH")
    FIELDS: ClassVar[tuple[str, ...]] = ("ok", "field", "reason", "config_seq")
    ok: int = 1
    field: int = 255
    reason: int = 0
    config_seq: int = 0

    def problem(self) -> str | None:
        """ok in {0, 1}, a Config field index or 255, a known reason."""
        if self.ok not in (0, 1) or self.reason not in CONFIG_REASONS or \
                not (self.field < len(Config.FIELDS) or self.field == 255):
            return f"ok {self.ok} / field {self.field} / reason {self.reason} undefined"
        return None

    @property
    def field_name(self) -> str:
        """Name of the refused Config field ('' when none)."""
        return Config.FIELDS[self.field] if self.field < len(Config.FIELDS) else ""


# ---------------------------------------------------------------- host -> device


@dataclass(frozen=True, kw_only=True)
class TorqueCommand(Message):
    """Torque and vibration command (host -> device), 25-500 Hz.

    torque: torque the body (and so the hand) should feel about z, N*m (CCW positive).
    vibration_amplitude: 0..1 of the device's vibration full scale.
    vibration_frequency: vibration carrier frequency, Hz (0 = off).
    """

    TYPE: ClassVar[int] = 0x41
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<3f")
    FIELDS: ClassVar[tuple[str, ...]] = ("torque", "vibration_amplitude", "vibration_frequency")
    torque: float = 0.0
    vibration_amplitude: float = 0.0
    vibration_frequency: float = 0.0


@dataclass(frozen=True, kw_only=True)
class Config(Message):
    """Firmware configuration (host -> device). The device answers with a Status.

    mode: MODE_VELOCITY_PID or MODE_FEEDFORWARD.
    vel_p (V/(rad/s)), vel_i (V/rad), vel_d (V*s/rad): velocity PID gains.
    voltage_limit: phase-voltage clamp, V. output_ramp: PID output ramp, V/s.
    lpf_tf: velocity low-pass time constant, s. torque_limit: |torque| clamp, N*m.
    speed_limit: |speed target| clamp, rad/s. washout_tau: desaturation time constant, s.
    washout_deadband: speed below which no desaturation acts, rad/s.
    """

    TYPE: ClassVar[int] = 0x42
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B10f")
    FIELDS: ClassVar[tuple[str, ...]] = (
        "mode", "vel_p", "vel_i", "vel_d", "voltage_limit", "output_ramp", "lpf_tf",
        "torque_limit", "speed_limit", "washout_tau", "washout_deadband",
    )
    mode: int = MODE_VELOCITY_PID
    vel_p: float = 0.2
    vel_i: float = 20.0
    vel_d: float = 0.0
    voltage_limit: float = 6.0
    output_ramp: float = 1000.0
    lpf_tf: float = 0.01
    torque_limit: float = 0.05
    speed_limit: float = 120.0
    washout_tau: float = 0.5
    washout_deadband: float = 50.0


@dataclass(frozen=True, kw_only=True)
class Ping(Message):
    """Keep-alive and round-trip probe (host -> device); feeds the device watchdog.

    nonce: any u32, echoed in the Pong.
    """

    TYPE: ClassVar[int] = 0x43
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<I")
    FIELDS: ClassVar[tuple[str, ...]] = ("nonce",)
    nonce: int = 0


@dataclass(frozen=True, kw_only=True)
class Recentre(Message):
    """Reset the device's fused-orientation yaw reference to the current pose (host -> device). No payload."""

    TYPE: ClassVar[int] = 0x44
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")
    FIELDS: ClassVar[tuple[str, ...]] = ()


@dataclass(frozen=True, kw_only=True)
class Hello(Message):
    """Start of a session (host -> device), sent only after the host heard a valid device frame.

    host_nonce: 16 fresh random bytes. device_id: the device the host wants (zeros: any).
    protocol: highest protocol version the host speaks.
    """

    TYPE: ClassVar[int] = 0x45
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<16s16sB")
    FIELDS: ClassVar[tuple[str, ...]] = ("host_nonce", "device_id", "protocol")
    host_nonce: bytes = bytes(NONCE_LEN)
    device_id: bytes = bytes(DEVICE_ID_LEN)
    protocol: int = PROTOCOL_VERSION


@dataclass(frozen=True, kw_only=True)
class Auth(Message):
    """The host's proof of the key (host -> device), answering a HelloAck with AUTH_HMAC_SHA256.

    challenge: the HelloAck's challenge, echoed. proof: HMAC-SHA256(key, "bihap/2 host" |
    challenge | host_nonce | device_id)[:16].
    """

    TYPE: ClassVar[int] = 0x46
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<16s16s")
    FIELDS: ClassVar[tuple[str, ...]] = ("challenge", "proof")
    challenge: bytes = bytes(NONCE_LEN)
    proof: bytes = bytes(PROOF_LEN)


AnyMessage = Union[
    ImuSample, MotorState, TorqueSensorSample, Status, Pong, Announce, HelloAck, AuthResult, ConfigResult,
    TorqueCommand, Config, Ping, Recentre, Hello, Auth,
]

DEVICE_TO_HOST: tuple[type[Message], ...] = (ImuSample, MotorState, TorqueSensorSample, Status, Pong,
                                             Announce, HelloAck, AuthResult, ConfigResult)
HOST_TO_DEVICE: tuple[type[Message], ...] = (TorqueCommand, Config, Ping, Recentre, Hello, Auth)
COMMANDS: tuple[type[Message], ...] = (TorqueCommand, Config, Ping, Recentre)
"""Host frames that act on the device: only from the session's host (with a MAC when keyed)."""
MESSAGE_TYPES: dict[int, type[Message]] = {cls.TYPE: cls for cls in DEVICE_TO_HOST + HOST_TO_DEVICE}
RENDERING_MODES = (MODE_VELOCITY_PID, MODE_FEEDFORWARD)
ALL_FAULT_BITS = sum(FAULT_BITS.values())

MAX_BODY_LEN = (HEADER.size + max(cls.FORMAT.size for cls in MESSAGE_TYPES.values()) + AUTH_TRAILER_LEN
                + CRC.size)
"""Longest valid body (header + payload + authentication trailer + CRC), bytes."""
MAX_ENCODED_LEN = cobs.max_encoded_length(MAX_BODY_LEN)
"""Longest valid COBS-encoded frame without its delimiter, bytes."""
_MIN_BODY_LEN = HEADER.size + CRC.size


def crc32c(data: bytes, crc: int = 0) -> int:
    """CRC-32C (Castagnoli, iSCSI) of ``data``; pass a previous result as ``crc`` to continue it.

    Google's C implementation (PyPI ``google-crc32c``, SSE4.2 where the CPU has it): ~0.2 us
    a frame where a table-driven Python loop took ~5 us, at the device's 800 frames/s."""
    return google_crc32c.extend(crc, data)


def encode(message: Message, *, mac_key: bytes | None = None, counter: int = 0) -> bytes:
    """Encode one message into a complete frame: COBS(body) + b'\\x00'.

    With ``mac_key`` (a session key) the frame carries the authentication trailer:
    ``counter`` (u32) and the 8-byte MAC over header | payload | counter.

    Raises:
        ProtocolError: unknown message class, a value that does not fit its wire type
            (negative or too large integer, float beyond float32 range, wrong byte-field
            length), seq/stamp/counter out of range.
    """
    cls = type(message)
    if MESSAGE_TYPES.get(cls.TYPE) is not cls:
        raise ProtocolError(f"not a protocol message: {cls.__name__}")
    values = message.payload_values()
    for name, size in _BYTES_LEN[cls].items():
        value = getattr(message, name)
        if not isinstance(value, (bytes, bytearray)) or len(value) != size:
            raise ProtocolError(f"{cls.__name__}.{name}: needs {size} bytes, got {value!r}")
    try:
        type_byte = cls.TYPE | (AUTH_FLAG if mac_key is not None else 0)
        body = HEADER.pack(PROTOCOL_VERSION, type_byte, message.seq, message.stamp_us)
        body += cls.FORMAT.pack(*values)
        if mac_key is not None:
            body += COUNTER.pack(counter)
            body += frame_mac(mac_key, body)
    except (struct.error, OverflowError, TypeError) as exc:
        raise ProtocolError(f"cannot encode {cls.__name__}: {exc}") from exc
    body += CRC.pack(crc32c(body))
    return cobs.encode(body) + b"\x00"


def _byte_field_lengths(cls: type[Message]) -> dict[str, int]:
    out, n, names = {}, "", iter(cls.FIELDS)
    for ch in cls.FORMAT.format.lstrip("<"):
        if ch.isdigit():
            n += ch
            continue
        if ch == "s":
            out[next(names)] = int(n or 1)
        else:
            for _ in range(int(n or 1)):
                next(names)
        n = ""
    return out


_BYTES_LEN = {cls: _byte_field_lengths(cls) for cls in MESSAGE_TYPES.values()}


_new_object = object.__new__


def _from_wire(cls: type[Message], seq: int, stamp_us: int, tag: AuthTag | None, values: tuple) -> Message:
    """The message of decoded wire values, without the dataclass ``__init__``: a frozen
    dataclass sets each field through ``object.__setattr__`` (~4 us for an ImuSample, half its
    decode), here one dict update. Every field of a message is a wire field, ``seq``,
    ``stamp_us`` or ``tag`` (checked at import: :data:`_WIRE_COMPLETE`)."""
    msg = _new_object(cls)
    d = msg.__dict__
    d.update(zip(cls.FIELDS, values))
    d["seq"], d["stamp_us"], d["tag"] = seq, stamp_us, tag
    return msg


_WIRE_COMPLETE = all({f.name for f in dataclasses.fields(cls)} == {*cls.FIELDS, "seq", "stamp_us", "tag"}
                     for cls in MESSAGE_TYPES.values())
if not _WIRE_COMPLETE:
    raise RuntimeError("a message has a field that is not on the wire: _from_wire cannot build it")


def _decode_body(body: bytes, validate: bool = True) -> Message:
    if len(body) < _MIN_BODY_LEN:
        raise TruncatedFrame(f"{len(body)} bytes < {_MIN_BODY_LEN}")
    (crc_rx,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc32c(body[: -CRC.size]) != crc_rx:
        raise CorruptFrame("CRC mismatch")
    version, type_byte, seq, stamp_us = HEADER.unpack_from(body, 0)
    if version != PROTOCOL_VERSION:
        raise BadVersion(f"version {version} != {PROTOCOL_VERSION}")
    cls = MESSAGE_TYPES.get(type_byte & ~AUTH_FLAG)
    if cls is None:
        raise UnknownType(f"type 0x{type_byte:02x}")
    end = len(body) - CRC.size
    tag = None
    if type_byte & AUTH_FLAG:
        end -= AUTH_TRAILER_LEN
        if end < HEADER.size:
            raise BadLength(f"{cls.__name__}: too short for the authentication trailer")
        (counter,) = COUNTER.unpack_from(body, end)
        tag = AuthTag(counter, bytes(body[end + COUNTER.size: end + AUTH_TRAILER_LEN]),
                       bytes(body[: end + COUNTER.size]))
    payload = body[HEADER.size: end]
    if len(payload) != cls.FORMAT.size:
        raise BadLength(f"{cls.__name__}: payload {len(payload)} bytes != {cls.FORMAT.size}")
    msg = _from_wire(cls, seq, stamp_us, tag, cls.FORMAT.unpack(payload))
    if validate:
        why = msg.problem()
        if why is not None:
            raise InvalidValue(f"{cls.__name__}: {why}")
    return msg


def decode_frame(frame: bytes, *, validate: bool = True) -> Message:
    """Decode one COBS-encoded frame (without, or with a trailing, 0x00 delimiter).

    ``validate``: also reject field values no sender can produce (:meth:`Message.problem`).

    Raises:
        ProtocolError: (a subclass naming the reason) when the frame is unusable.
    """
    if frame.endswith(b"\x00"):
        frame = frame[:-1]
    if len(frame) > MAX_ENCODED_LEN:
        raise BadLength(f"frame of {len(frame)} bytes > {MAX_ENCODED_LEN}")
    try:
        body = cobs.decode(frame)
    except cobs.DecodeError as exc:
        raise CorruptFrame(f"COBS: {exc}") from exc
    return _decode_body(body, validate)


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder` (all monotonically increasing).

    bytes: bytes fed. frames: valid frames decoded. corrupt: COBS or CRC failure.
    truncated: frame shorter than header + CRC. bad_version / unknown_type / bad_length:
    CRC-valid frames with an unusable header or payload size. invalid: CRC-valid frames
    with impossible field values (:meth:`Message.problem`). oversize: delimiter-free runs
    longer than the longest valid frame (discarded up to the next delimiter).
    lost: frames missing according to sequence-number gaps (per message stream of a sender).
    skipped: CRC-valid frames of a type in ``StreamDecoder.skip_types`` (counted in ``frames``
    too; their payload is neither decoded nor validated).
    """

    bytes: int = 0
    frames: int = 0
    corrupt: int = 0
    truncated: int = 0
    bad_version: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    invalid: int = 0
    oversize: int = 0
    lost: int = 0
    skipped: int = 0

    @property
    def dropped(self) -> int:
        """All frames dropped for any reason."""
        return (self.corrupt + self.truncated + self.bad_version + self.unknown_type
                + self.bad_length + self.invalid + self.oversize)

    def as_dict(self) -> dict[str, int]:
        """Counters as a plain dict (includes ``dropped``)."""
        out = dataclasses.asdict(self)
        out["dropped"] = self.dropped
        return out


_ERROR_COUNTER = {
    CorruptFrame: "corrupt",
    TruncatedFrame: "truncated",
    BadVersion: "bad_version",
    UnknownType: "unknown_type",
    BadLength: "bad_length",
    InvalidValue: "invalid",
}


@dataclass
class StreamDecoder:
    """Incremental frame decoder: bytes in any chunking -> messages.

    Every bad frame is dropped and counted in :attr:`stats`; decoding resumes at the next
    0x00 delimiter. ``accept`` optionally restricts the message classes (e.g. the host
    accepts only :data:`DEVICE_TO_HOST`); others count as ``unknown_type``. ``validate``
    drops frames with impossible field values (``invalid``).
    """

    accept: tuple[type[Message], ...] | None = None
    validate: bool = True
    count_lost: bool = True
    """Count sequence gaps as ``lost`` (off while a receiver sees only the frames addressed to it)."""
    skip_types: frozenset[int] = frozenset()
    """Message TYPEs whose frames are only CRC-checked, sequence-tracked and counted
    (``stats.skipped``), not decoded nor returned: a stream nobody reads (the bridge's 500 Hz
    torque sensor without a subscriber) then costs a third of a decoded frame."""
    stats: DecoderStats = field(default_factory=DecoderStats)
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _overflow: bool = field(default=False, repr=False)
    _resync: bool = field(default=False, repr=False)
    _last_seq: int | None = field(default=None, repr=False)

    @property
    def pending(self) -> int:
        """Bytes buffered of a frame whose delimiter has not arrived yet."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial frame and the sequence history (e.g. after a reconnect)."""
        self._buf.clear()
        self._overflow = False
        self._last_seq = None

    def reset_sequence(self) -> None:
        """Forget the sequence history only (e.g. when a session starts: before it, a peer
        sees only the frames addressed to it, and the gaps between them are no loss)."""
        self._last_seq = None

    def resync(self) -> None:
        """The stream continues at an unknown point (the reader skipped bytes): drop what is
        buffered and everything up to the next delimiter, without counting it as a bad frame.
        Frames skipped show as ``lost`` through their sequence gap."""
        self._buf.clear()
        self._overflow = False
        self._resync = True

    def feed(self, data: bytes) -> list[Message]:
        """Consume ``data`` and return the messages of every frame it completes, in order."""
        out: list[Message] = []
        if not data:
            return out
        self.stats.bytes += len(data)
        if self._resync:
            cut = bytes(data).find(b"\x00")
            if cut < 0:
                return out
            self._resync = False
            data = data[cut + 1:]
        parts = bytes(data).split(b"\x00")
        for i, part in enumerate(parts[:-1]):
            if i == 0 and (self._buf or self._overflow):
                if self._overflow or len(self._buf) + len(part) > MAX_ENCODED_LEN:
                    self.stats.oversize += 1
                    self._buf.clear()
                    self._overflow = False
                    continue
                self._buf += part
                frame = bytes(self._buf)
                self._buf.clear()
            else:
                frame = part
            if frame:
                self._handle(frame, out)
        tail = parts[-1]
        if tail and not self._overflow:
            if len(self._buf) + len(tail) > MAX_ENCODED_LEN:
                self._buf.clear()
                self._overflow = True
            else:
                self._buf += tail
        return out

    def _handle(self, frame: bytes, out: list[Message]) -> None:
        if len(frame) > MAX_ENCODED_LEN:
            self.stats.oversize += 1
            return
        if self.skip_types and self._skipped(frame):
            return
        try:
            msg = decode_frame(frame, validate=self.validate)
        except ProtocolError as exc:
            setattr(self.stats, _ERROR_COUNTER[type(exc)],
                    getattr(self.stats, _ERROR_COUNTER[type(exc)]) + 1)
            return
        if self.accept is not None and not isinstance(msg, self.accept):
            self.stats.unknown_type += 1
            return
        self._count_frame(msg.seq)
        out.append(msg)

    def _count_frame(self, seq: int) -> None:
        """One more valid frame, ``seq`` its sequence number: counted, and its gap as ``lost``."""
        if self._last_seq is not None and self.count_lost:
            gap = (seq - self._last_seq - 1) % 65536
            if gap < 32768:  # larger "gaps" are duplicates, reordering or a sender restart
                self.stats.lost += gap
        self._last_seq = seq
        self.stats.frames += 1

    def _skipped(self, frame: bytes) -> bool:
        """True when ``frame`` is a CRC-valid frame of a skipped type (counted, sequence noted);
        False: decode it as usual (also when it is unusable: the full decode counts why)."""
        try:
            body = cobs.decode(frame)
        except cobs.DecodeError:
            return False
        if len(body) < _MIN_BODY_LEN:
            return False
        version, type_byte, seq, _stamp = HEADER.unpack_from(body, 0)
        cls = MESSAGE_TYPES.get(type_byte & ~AUTH_FLAG)
        if cls is None or cls.TYPE not in self.skip_types or version != PROTOCOL_VERSION:
            return False
        if self.accept is not None and not issubclass(cls, self.accept):
            return False
        (crc_rx,) = CRC.unpack_from(body, len(body) - CRC.size)
        if crc32c(body[: -CRC.size]) != crc_rx:
            return False
        self._count_frame(seq)
        self.stats.skipped += 1
        return True


@dataclass
class Sequencer:
    """Stamps outgoing messages with consecutive sequence numbers (mod 2**16)."""

    next_seq: int = 0

    def stamp(self, message: Message, stamp_us: int) -> Message:
        """Return ``message`` with the next ``seq`` and the given ``stamp_us`` (clamped >= 0)."""
        msg = dataclasses.replace(message, seq=self.next_seq, stamp_us=max(0, int(stamp_us)))
        self.next_seq = (self.next_seq + 1) % 65536
        return msg


def is_finite(*values: float) -> bool:
    """True when every value is a finite float (no NaN/Inf)."""
    return all(map(math.isfinite, values))
