"""Bi-Hap device wire protocol (rclpy-free).

One frame on the wire is::

    COBS( body ) 0x00            body = header | payload | crc16

* ``header`` (12 bytes, little-endian): ``version:u8  type:u8  seq:u16  stamp_us:u64``
* ``payload``: fixed layout per message type (see the ``FORMAT`` of each class and
  the tables in ``bihap_device/README.md``). Floats are IEEE-754 **float32,
  little-endian**; integers are unsigned little-endian.
* ``crc16``: CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740: poly 0x1021, init 0xFFFF,
  no reflection, no final xor) over ``header | payload``, stored little-endian.
  Computed with :func:`binascii.crc_hqx` (C, in the standard library), which is the
  same function as ``crc.Calculator(crc.Crc16.IBM_3740)`` (tested) and ~200x faster.
* COBS (PyPI ``cobs``) removes every 0x00 from the body, so 0x00 only ever appears
  as the frame delimiter and a receiver resynchronises at the next 0x00 after any
  error. Runs of 0x00 (empty frames) are legal idle/sync filler and ignored.

``seq`` counts frames per direction and sender modulo 2**16; ``stamp_us`` is the
sender's monotonic clock in microseconds (the device's clock for device frames,
the host's for host frames).

Use :func:`encode` to produce one complete delimited frame and
:class:`StreamDecoder` to turn a byte stream in any chunking into messages; bad
frames are dropped and counted in :attr:`StreamDecoder.stats`, never raised.
"""

from __future__ import annotations

import binascii
import dataclasses
import math
import struct
from dataclasses import dataclass, field
from typing import ClassVar, Union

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
    "ProtocolError",
    "CorruptFrame",
    "TruncatedFrame",
    "BadVersion",
    "UnknownType",
    "BadLength",
    "Message",
    "ImuSample",
    "MotorState",
    "TorqueSensorSample",
    "Status",
    "Pong",
    "TorqueCommand",
    "Config",
    "Ping",
    "Recentre",
    "DEVICE_TO_HOST",
    "HOST_TO_DEVICE",
    "MESSAGE_TYPES",
    "crc16",
    "encode",
    "decode_frame",
    "DecoderStats",
    "StreamDecoder",
]

PROTOCOL_VERSION = 1
"""Version byte carried by every frame; a receiver drops other versions (``bad_version``)."""

HEADER = struct.Struct("<BBHQ")
"""version u8, type u8, seq u16, stamp_us u64 (12 bytes)."""

CRC = struct.Struct("<H")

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


@dataclass(frozen=True, kw_only=True)
class Message:
    """Common part of every message.

    Attributes:
        seq: frame sequence number, 0..65535 (wraps), per sender and direction.
        stamp_us: sender's monotonic time in microseconds, 0..2**64-1.
    """

    TYPE: ClassVar[int] = -1
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<")
    FIELDS: ClassVar[tuple[str, ...]] = ()

    seq: int = 0
    stamp_us: int = 0

    @property
    def stamp(self) -> float:
        """Sender time in seconds."""
        return self.stamp_us * 1e-6

    def payload_values(self) -> tuple:
        """Payload fields in wire order."""
        return tuple(getattr(self, name) for name in self.FIELDS)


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


@dataclass(frozen=True, kw_only=True)
class TorqueSensorSample(Message):
    """Test-rig torque sensor sample, 500 Hz (device/rig -> host).

    torque_z: measured torque about the device z axis acting on the body, N*m (CCW positive).
    """

    TYPE: ClassVar[int] = 0x03
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<f")
    FIELDS: ClassVar[tuple[str, ...]] = ("torque_z",)
    torque_z: float = 0.0


@dataclass(frozen=True, kw_only=True)
class Status(Message):
    """Device status, 10 Hz and right after a Config (device -> host).

    battery_voltage: V. faults: FAULT_BITS mask. watchdog_trips: since boot.
    commands_received: valid host frames since boot. rx_corrupt: host frames the device
    dropped (framing/CRC/...). rx_rejected: host frames rejected for their values.
    mode: rendering mode in use (MODE_*).
    """

    TYPE: ClassVar[int] = 0x04
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<f5IB")
    FIELDS: ClassVar[tuple[str, ...]] = (
        "battery_voltage", "faults", "watchdog_trips", "commands_received",
        "rx_corrupt", "rx_rejected", "mode",
    )
    battery_voltage: float = 0.0
    faults: int = 0
    watchdog_trips: int = 0
    commands_received: int = 0
    rx_corrupt: int = 0
    rx_rejected: int = 0
    mode: int = MODE_VELOCITY_PID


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


AnyMessage = Union[
    ImuSample, MotorState, TorqueSensorSample, Status, Pong, TorqueCommand, Config, Ping, Recentre
]

DEVICE_TO_HOST: tuple[type[Message], ...] = (ImuSample, MotorState, TorqueSensorSample, Status, Pong)
HOST_TO_DEVICE: tuple[type[Message], ...] = (TorqueCommand, Config, Ping, Recentre)
MESSAGE_TYPES: dict[int, type[Message]] = {cls.TYPE: cls for cls in DEVICE_TO_HOST + HOST_TO_DEVICE}

MAX_BODY_LEN = HEADER.size + max(cls.FORMAT.size for cls in MESSAGE_TYPES.values()) + CRC.size
"""Longest valid body (header + payload + CRC), bytes."""
MAX_ENCODED_LEN = cobs.max_encoded_length(MAX_BODY_LEN)
"""Longest valid COBS-encoded frame without its delimiter, bytes."""
_MIN_BODY_LEN = HEADER.size + CRC.size
_INT_FIELD_CODES = frozenset("BHIQbhiq")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (IBM-3740) of ``data``: poly 0x1021, init 0xFFFF, no reflection, xorout 0."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode(message: Message) -> bytes:
    """Encode one message into a complete frame: COBS(body) + b'\\x00'.

    Raises:
        ProtocolError: unknown message class, a value that does not fit its wire type
            (negative or too large integer, float beyond float32 range), seq/stamp out of range.
    """
    cls = type(message)
    if MESSAGE_TYPES.get(cls.TYPE) is not cls:
        raise ProtocolError(f"not a protocol message: {cls.__name__}")
    try:
        body = HEADER.pack(PROTOCOL_VERSION, cls.TYPE, message.seq, message.stamp_us)
        body += cls.FORMAT.pack(*message.payload_values())
    except (struct.error, OverflowError, TypeError) as exc:
        raise ProtocolError(f"cannot encode {cls.__name__}: {exc}") from exc
    body += CRC.pack(crc16(body))
    return cobs.encode(body) + b"\x00"


def _decode_body(body: bytes) -> Message:
    if len(body) < _MIN_BODY_LEN:
        raise TruncatedFrame(f"{len(body)} bytes < {_MIN_BODY_LEN}")
    (crc_rx,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc16(body[: -CRC.size]) != crc_rx:
        raise CorruptFrame("CRC mismatch")
    version, type_id, seq, stamp_us = HEADER.unpack_from(body, 0)
    if version != PROTOCOL_VERSION:
        raise BadVersion(f"version {version} != {PROTOCOL_VERSION}")
    cls = MESSAGE_TYPES.get(type_id)
    if cls is None:
        raise UnknownType(f"type 0x{type_id:02x}")
    payload = body[HEADER.size: -CRC.size]
    if len(payload) != cls.FORMAT.size:
        raise BadLength(f"{cls.__name__}: payload {len(payload)} bytes != {cls.FORMAT.size}")
    values = cls.FORMAT.unpack(payload)
    return cls(seq=seq, stamp_us=stamp_us, **dict(zip(cls.FIELDS, values)))


def decode_frame(frame: bytes) -> Message:
    """Decode one COBS-encoded frame (without, or with a trailing, 0x00 delimiter).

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
    return _decode_body(body)


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder` (all monotonically increasing).

    bytes: bytes fed. frames: valid frames decoded. corrupt: COBS or CRC failure.
    truncated: frame shorter than header + CRC. bad_version / unknown_type / bad_length:
    CRC-valid frames with an unusable header or payload size. oversize: delimiter-free runs
    longer than the longest valid frame (discarded up to the next delimiter).
    lost: frames missing according to sequence-number gaps (per message stream of a sender).
    """

    bytes: int = 0
    frames: int = 0
    corrupt: int = 0
    truncated: int = 0
    bad_version: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    oversize: int = 0
    lost: int = 0

    @property
    def dropped(self) -> int:
        """All frames dropped for any reason."""
        return (self.corrupt + self.truncated + self.bad_version + self.unknown_type
                + self.bad_length + self.oversize)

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
}


@dataclass
class StreamDecoder:
    """Incremental frame decoder: bytes in any chunking -> messages.

    Every bad frame is dropped and counted in :attr:`stats`; decoding resumes at the next
    0x00 delimiter. ``accept`` optionally restricts the message classes (e.g. the host
    accepts only :data:`DEVICE_TO_HOST`); others count as ``unknown_type``.
    """

    accept: tuple[type[Message], ...] | None = None
    stats: DecoderStats = field(default_factory=DecoderStats)
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _overflow: bool = field(default=False, repr=False)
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

    def feed(self, data: bytes) -> list[Message]:
        """Consume ``data`` and return the messages of every frame it completes, in order."""
        out: list[Message] = []
        if not data:
            return out
        self.stats.bytes += len(data)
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
        try:
            msg = decode_frame(frame)
        except ProtocolError as exc:
            setattr(self.stats, _ERROR_COUNTER[type(exc)],
                    getattr(self.stats, _ERROR_COUNTER[type(exc)]) + 1)
            return
        if self.accept is not None and not isinstance(msg, self.accept):
            self.stats.unknown_type += 1
            return
        if self._last_seq is not None:
            gap = (msg.seq - self._last_seq - 1) % 65536
            if gap < 32768:  # larger "gaps" are duplicates, reordering or a sender restart
                self.stats.lost += gap
        self._last_seq = msg.seq
        self.stats.frames += 1
        out.append(msg)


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
    return all(math.isfinite(v) for v in values)
