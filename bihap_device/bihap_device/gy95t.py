"""GY-95T IMU module, its own UART protocol (rclpy-free): decoder, commands, frame encoder.

The GY-95T is the IMU of the Bi-Hap device. Read directly over a USB-UART adapter (the
"stock parts" configuration, no Bi-Hap firmware), it streams 40-byte frames::

    A4 03 08 23 | 35 data bytes = registers 0x08..0x2A | checksum

* ``A4`` is the module address, ``03`` the read function, ``08`` the first register, ``23``
  (35) the number of registers that follow. ``checksum`` = low byte of the sum of bytes 0..38.
* Registers (every value int16, **low byte first**):

  ========  ============  =======================================================
  register  frame bytes   field, scale
  ========  ============  =======================================================
  08..0D    4..9          accelerometer x, y, z: 4/65536 g per LSB x 2^acc_range
  0E..13    10..15        gyro x, y, z: 500/65536 deg/s per LSB x 2^gyro_range
  14..19    16..21        roll, pitch, yaw: 0.01 deg per LSB
  1A        22            (not named by either source; kept raw as ``reg_1a``)
  1B..1C    23..24        temperature: 0.01 degC per LSB
  1D..22    25..30        magnetometer x, y, z: 4/65536 per LSB x 2^mag_range (unit not given)
  23..2A    31..38        quaternion Q0..Q3: 1/10000 per LSB (see "unconfirmed" below)
  ========  ============  =======================================================

* Commands (host -> module): ``A4 06 <register> <value> <checksum>`` (06 = write, checksum =
  low byte of the sum of the 4 bytes); the module echoes the 5 bytes back. Register 0x02 is the
  output rate (0: 10 Hz, 1: 50 Hz, 2: 100 Hz, 3: 200 Hz), 0x03 the output mode (0: continuous),
  0x07 mounting and ranges (bit 7 horizontal mounting, bits 0-1 gyro range, 2-3 accelerometer
  range, 4-5 magnetometer range; each 0..3 doubles the full scale: gyro +-250 .. +-2000 deg/s,
  accelerometer +-2 .. +-16 g), 0x05 commands (0x57 accelerometer/gyro calibration, 0x55 save).

Sources (read, not copied; each fact above from both unless noted):

* robotflow-initiative/rfmarkit-esp-node (GitHub), ``lib/gy95/gy95.c`` and ``lib/gy95/parse.c``
  (commit 0945622, an ESP32 firmware that reads a GY-95T over UART): the frame header
  (address 0xA4, read op 0x03, start register, length; registers below 0x2C), the sum-mod-256
  checksum over everything before it, the command format ``A4 06 reg value sum`` and its echo,
  rate ``A4 06 02 02`` = 100 Hz, continuous output ``A4 06 03 00``, register 0x07 bits (mount,
  gyro/acc/mag range), the field offsets of a frame starting at register 0x08 (accel at byte 4,
  gyro 10, roll/pitch/yaw 16/18/20, temperature 23, magnetometer 25), int16 low byte first,
  and the scales (accel 4/65536 g, gyro 500/65536 deg/s, each x 2^range; angles and
  temperature 0.01; magnetometer 4/65536 x 2^range).
* ChengTszYin/GY-95T_I2C_STM32_HAL_LIB (GitHub), ``Core/Inc/gy95t.h``, ``Core/Inc/gy95REG.h``,
  ``Core/Src/gy95t.c`` (commit 878210c, STM32 I2C driver): the register map (ACC 0x08..0x0D,
  GYRO 0x0E..0x13, ROLL/PITCH/YAW 0x14..0x19, TEMP 0x1B..0x1C, MAG 0x1D..0x22, Q0..Q3
  0x23..0x2A), int16 as ``(H << 8) | L``, module address 0xA4 (7-bit 0x52), the rate register
  0x02 with 0x00 10 Hz / 0x01 50 Hz / 0x02 100 Hz / 0x03 200 Hz.

**Unconfirmed by either source** (taken from this project's device model, ``sensors.py``, and
to be checked on a real module): the quaternion scale 1/10000 and its order (Q0 = w, then x,
y, z); the Euler convention (roll about x, pitch about y, yaw about z, z-y-x); the module's
axes coinciding with the device body frame (x forward, y left, z up; horizontal mounting).
Because a wrong guess there would make every real frame look inconsistent, the decoder counts
such frames separately (``inconsistent``) and :class:`Gy95tDecoder` takes ``cross_check=False``.

The decoder resynchronises after any garbage (it searches the next ``A4 03 08 23`` and never
skips past one), counts every bad checksum, and turns each frame into the
:class:`~bihap_device.protocol.ImuSample` the bridge already folds into its orientation
estimate (bias calibration, recentring, EF_t).

Integrity: an 8-bit sum catches every error confined to one byte (bit flips included) and
every dropped or inserted byte whose frame it does not happen to re-align (about 1 in 256);
on top of it the decoder requires a unit quaternion whose tilt agrees with roll/pitch and a
plausible temperature. Two or more independently corrupted bytes that cancel in the sum and
fall outside the cross-checked fields cannot be detected by any receiver of this format; the
fuzz test (``test_device_gy95t.py``) measures that residual.
"""

from __future__ import annotations

import math
import struct
from dataclasses import asdict, dataclass, field

from . import protocol as p
from . import quaternion as qt
from .sensors import GRAVITY

ADDRESS = 0xA4
"""Module address: first byte of every frame and command."""
OP_READ = 0x03
"""Function byte of a data frame (module -> host)."""
OP_WRITE = 0x06
"""Function byte of a command (host -> module) and of its echo."""
START_REGISTER = 0x08
DATA_LEN = 0x23
HEADER = bytes((ADDRESS, OP_READ, START_REGISTER, DATA_LEN))
FRAME_LEN = len(HEADER) + DATA_LEN + 1
"""40 bytes: header, registers 0x08..0x2A, checksum."""
COMMAND_LEN = 5

REG_RATE = 0x02
REG_OUTPUT_MODE = 0x03
REG_COMMAND = 0x05
REG_MOUNT_RANGE = 0x07
RATE_CODES: dict[float, int] = {10.0: 0x00, 50.0: 0x01, 100.0: 0x02, 200.0: 0x03}
"""Output rate (Hz) -> value of register 0x02."""
MOUNT_HORIZONTAL = 0x80

_DATA = struct.Struct("<9hBh3h4h")
"""accel xyz, gyro xyz, roll pitch yaw, reg 0x1A, temperature, mag xyz, q0..q3 (35 bytes)."""
assert _DATA.size == DATA_LEN

QUAT_SCALE = 1.0e-4
ANGLE_SCALE = 0.01
TEMPERATURE_SCALE = 0.01


def checksum(data: bytes) -> int:
    """Low byte of the sum of ``data``."""
    return sum(data) & 0xFF


def command(register: int, value: int) -> bytes:
    """A write command: ``A4 06 register value checksum``."""
    if not (0 <= register <= 0xFF and 0 <= value <= 0xFF):
        raise ValueError(f"register 0x{register:x} / value 0x{value:x} must be bytes")
    body = bytes((ADDRESS, OP_WRITE, register, value))
    return body + bytes((checksum(body),))


def rate_command(rate_hz: float) -> bytes:
    """The command that sets the output rate (10, 50, 100 or 200 Hz)."""
    try:
        return command(REG_RATE, RATE_CODES[float(rate_hz)])
    except KeyError:
        raise ValueError(f"GY-95T rate {rate_hz} Hz: one of {sorted(RATE_CODES)}") from None


def continuous_output_command() -> bytes:
    """The command that makes the module stream frames continuously."""
    return command(REG_OUTPUT_MODE, 0x00)


@dataclass(frozen=True)
class Ranges:
    """Full-scale codes 0..3 of register 0x07 (each step doubles the range).

    gyro: 0 +-250 .. 3 +-2000 deg/s. accel: 0 +-2 .. 3 +-16 g. mag: 0..3.
    Default: +-2000 deg/s and +-16 g (the ranges ``ImuSample`` allows).
    """

    gyro: int = 3
    accel: int = 3
    mag: int = 0

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if v not in (0, 1, 2, 3):
                raise ValueError(f"GY-95T {name} range code {v}: must be 0..3")

    @property
    def accel_g_per_lsb(self) -> float:
        return 4.0 / 65536.0 * (1 << self.accel)

    @property
    def gyro_dps_per_lsb(self) -> float:
        return 500.0 / 65536.0 * (1 << self.gyro)

    @property
    def mag_per_lsb(self) -> float:
        return 4.0 / 65536.0 * (1 << self.mag)

    def register_value(self, horizontal: bool = True) -> int:
        """Value of register 0x07 for these ranges."""
        return (MOUNT_HORIZONTAL if horizontal else 0) | self.gyro | self.accel << 2 | self.mag << 4

    def command(self, horizontal: bool = True) -> bytes:
        """The command that sets these ranges (and the mounting)."""
        return command(REG_MOUNT_RANGE, self.register_value(horizontal))


@dataclass(frozen=True)
class Gy95tFrame:
    """One decoded frame, in the module's units.

    accel: g. gyro: deg/s. roll, pitch, yaw: deg. temperature: degC. mag: module units.
    quat: (w, x, y, z) as sent (Q0..Q3). reg_1a: the raw byte of register 0x1A.
    """

    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    roll: float
    pitch: float
    yaw: float
    temperature: float
    mag: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    reg_1a: int = 0

    def to_imu_sample(self, *, seq: int = 0, stamp_us: int = 0, use_quaternion: bool = True) -> p.ImuSample:
        """The protocol's ImuSample: gyro rad/s, accel m/s^2, quaternion in ROS order (x, y, z, w).

        ``use_quaternion=False`` leaves the quaternion out (flags 0): the bridge then integrates
        the gyro after its own bias calibration.
        """
        d = math.pi / 180.0
        w, x, y, z = self.quat
        return p.ImuSample(seq=seq, stamp_us=stamp_us,
                           gyro_x=self.gyro[0] * d, gyro_y=self.gyro[1] * d, gyro_z=self.gyro[2] * d,
                           accel_x=self.accel[0] * GRAVITY, accel_y=self.accel[1] * GRAVITY,
                           accel_z=self.accel[2] * GRAVITY,
                           quat_x=x if use_quaternion else 0.0, quat_y=y if use_quaternion else 0.0,
                           quat_z=z if use_quaternion else 0.0, quat_w=w if use_quaternion else 1.0,
                           flags=p.IMU_FLAG_QUAT_VALID if use_quaternion else 0)


def _i16(x: float) -> int:
    if not math.isfinite(x):
        return 0
    return max(-32768, min(32767, int(round(x))))


def encode_frame(frame: Gy95tFrame, ranges: Ranges = Ranges()) -> bytes:  # noqa: B008 - frozen default
    """The 40 bytes the module sends for ``frame`` (values saturate at the int16 range)."""
    a, g, m = ranges.accel_g_per_lsb, ranges.gyro_dps_per_lsb, ranges.mag_per_lsb
    data = _DATA.pack(*(_i16(v / a) for v in frame.accel), *(_i16(v / g) for v in frame.gyro),
                      _i16(frame.roll / ANGLE_SCALE), _i16(frame.pitch / ANGLE_SCALE), _i16(frame.yaw / ANGLE_SCALE),
                      frame.reg_1a & 0xFF, _i16(frame.temperature / TEMPERATURE_SCALE),
                      *(_i16(v / m) for v in frame.mag), *(_i16(v / QUAT_SCALE) for v in frame.quat))
    body = HEADER + data
    return body + bytes((checksum(body),))


def euler_of(q_xyzw: qt.Quat) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in deg of a quaternion (x, y, z, w), z-y-x convention."""
    x, y, z, w = q_xyzw
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


EARTH_FIELD = (0.2, 0.0, -0.4)
"""World magnetic field the emulator rotates into the body frame (module units, an assumption)."""


def frame_from_imu(fields: dict, temperature: float = 25.0) -> Gy95tFrame:
    """A GY-95T frame for one emulated IMU sample (``ImuModel.sample`` output, fused quaternion)."""
    q = (fields["quat_x"], fields["quat_y"], fields["quat_z"], fields["quat_w"])
    roll, pitch, yaw = euler_of(q)
    mag = qt.rotate(qt.conjugate(q), EARTH_FIELD)
    d = 180.0 / math.pi
    return Gy95tFrame(accel=tuple(fields[k] / GRAVITY for k in ("accel_x", "accel_y", "accel_z")),
                      gyro=tuple(fields[k] * d for k in ("gyro_x", "gyro_y", "gyro_z")),
                      roll=roll, pitch=pitch, yaw=yaw, temperature=temperature, mag=mag,
                      quat=(q[3], q[0], q[1], q[2]))


def consistency_problem(frame: Gy95tFrame, tilt_tolerance: float = 0.05) -> str | None:
    """Why a checksum-valid frame cannot be a real measurement (None: plausible).

    The quaternion must be a unit quaternion (|q|^2 within 2 %), the cosine of its tilt
    (1 - 2(x^2 + y^2), the body z axis against the vertical) must agree with
    cos(roll) cos(pitch) within ``tilt_tolerance``, and the temperature must lie in -40..125 degC.
    """
    w, x, y, z = frame.quat
    n2 = w * w + x * x + y * y + z * z
    if not abs(n2 - 1.0) <= 0.02:
        return f"quaternion norm^2 {n2:.4f}"
    tilt_q = (1.0 - 2.0 * (x * x + y * y)) / n2
    tilt_e = math.cos(math.radians(frame.roll)) * math.cos(math.radians(frame.pitch))
    if not abs(tilt_q - tilt_e) <= tilt_tolerance:
        return f"quaternion tilt cos {tilt_q:.3f} != roll/pitch tilt cos {tilt_e:.3f}"
    if not -40.0 <= frame.temperature <= 125.0:
        return f"temperature {frame.temperature:.2f} degC"
    return None


@dataclass
class Gy95tStats:
    """Decoder counters (monotonic).

    bytes: fed. frames: good frames. bad_checksum: frames whose checksum failed.
    inconsistent: checksum-valid frames whose values cannot be real (:func:`consistency_problem`).
    resyncs: runs of bytes discarded while searching a frame start (garbage, broken headers).
    skipped: bytes discarded in those runs. echoes: command echoes (valid ``A4 06 ...``).
    """

    bytes: int = 0
    frames: int = 0
    bad_checksum: int = 0
    inconsistent: int = 0
    resyncs: int = 0
    skipped: int = 0
    echoes: int = 0

    @property
    def dropped(self) -> int:
        """Bad frames and garbage runs."""
        return self.bad_checksum + self.inconsistent + self.resyncs

    def as_dict(self) -> dict[str, int]:
        out = asdict(self)
        out["dropped"] = self.dropped
        return out


@dataclass
class Gy95tDecoder:
    """Byte stream in any chunking -> :class:`Gy95tFrame` list; never raises on input.

    ranges: the full-scale codes the module was set to. cross_check: drop checksum-valid
    frames that fail :func:`consistency_problem` (counted ``inconsistent``).
    """

    ranges: Ranges = field(default_factory=Ranges)
    cross_check: bool = True
    stats: Gy95tStats = field(default_factory=Gy95tStats)
    echoes: list[bytes] = field(default_factory=list)
    """Command echoes received (the caller may compare them with what it sent; the last 16 kept)."""
    last_problem: str = ""
    _buf: bytearray = field(default_factory=bytearray, repr=False)
    _in_garbage: bool = field(default=False, repr=False)

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect)."""
        self._buf.clear()
        self._in_garbage = False

    def _discard(self, n: int) -> None:
        if n <= 0:
            return
        del self._buf[:n]
        self.stats.skipped += n
        if not self._in_garbage:
            self._in_garbage = True
            self.stats.resyncs += 1

    def feed(self, data: bytes) -> list[Gy95tFrame]:
        """Consume ``data``; return the frames it completes, in order."""
        out: list[Gy95tFrame] = []
        if not data:
            return out
        self.stats.bytes += len(data)
        buf = self._buf
        buf += data
        while buf:
            start = buf.find(ADDRESS)
            if start < 0:
                self._discard(len(buf))
                break
            self._discard(start)
            if len(buf) < 2:
                break
            if buf[1] == OP_WRITE:
                if len(buf) < COMMAND_LEN:
                    break
                if checksum(buf[:4]) == buf[4]:
                    self.stats.echoes += 1
                    self.echoes = (self.echoes + [bytes(buf[:COMMAND_LEN])])[-16:]
                    del buf[:COMMAND_LEN]
                    self._in_garbage = False
                else:
                    self._discard(1)
                continue
            if buf[1] != OP_READ or (len(buf) >= 3 and buf[2] != START_REGISTER) or \
                    (len(buf) >= 4 and buf[3] != DATA_LEN):
                self._discard(1)
                continue
            if len(buf) < FRAME_LEN:
                break
            if checksum(buf[:FRAME_LEN - 1]) != buf[FRAME_LEN - 1]:
                self.stats.bad_checksum += 1
                self.last_problem = "bad checksum"
                self._discard(1)  # search the next start inside it: never skip past a real frame
                continue
            if buf[FRAME_LEN - 1] == ADDRESS:
                # A checksum byte of 0xA4 may instead be the next frame's first byte (a byte of this
                # one was lost and the sum matched by chance): wait for 3 more bytes to tell.
                if len(buf) < FRAME_LEN + 3:
                    break
                if buf[FRAME_LEN:FRAME_LEN + 3] == HEADER[1:]:
                    self.stats.bad_checksum += 1
                    self.last_problem = "short frame: the next frame starts at its checksum byte"
                    self._discard(FRAME_LEN - 1)
                    continue
            frame = self._decode(bytes(buf[4:FRAME_LEN - 1]))
            why = consistency_problem(frame) if self.cross_check else None
            if why is not None:
                self.stats.inconsistent += 1
                self.last_problem = why
                self._discard(1)
                continue
            del buf[:FRAME_LEN]
            self._in_garbage = False
            self.stats.frames += 1
            out.append(frame)
        return out

    def _decode(self, data: bytes) -> Gy95tFrame:
        v = _DATA.unpack(data)
        a, g, m = self.ranges.accel_g_per_lsb, self.ranges.gyro_dps_per_lsb, self.ranges.mag_per_lsb
        return Gy95tFrame(accel=(v[0] * a, v[1] * a, v[2] * a), gyro=(v[3] * g, v[4] * g, v[5] * g),
                          roll=v[6] * ANGLE_SCALE, pitch=v[7] * ANGLE_SCALE, yaw=v[8] * ANGLE_SCALE,
                          reg_1a=v[9], temperature=v[10] * TEMPERATURE_SCALE,
                          mag=(v[11] * m, v[12] * m, v[13] * m),
                          quat=(v[14] * QUAT_SCALE, v[15] * QUAT_SCALE, v[16] * QUAT_SCALE, v[17] * QUAT_SCALE))


@dataclass
class Gy95tModule:
    """The module's side (for emulators): answers commands (echo, applies rate and ranges).

    rate: output rate, Hz. ranges: full-scale codes. commands: valid commands received.
    bad_commands: command-like byte runs with a bad checksum.
    """

    rate: float = 200.0
    ranges: Ranges = field(default_factory=Ranges)
    commands: int = 0
    bad_commands: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    def receive(self, data: bytes) -> bytes:
        """Host bytes in; the module's echoes out."""
        self._buf += data
        out = bytearray()
        buf = self._buf
        while True:
            start = buf.find(ADDRESS)
            if start < 0:
                buf.clear()
                break
            del buf[:start]
            if len(buf) < COMMAND_LEN:
                break
            if buf[1] != OP_WRITE or checksum(buf[:4]) != buf[4]:
                self.bad_commands += 1
                del buf[:1]
                continue
            reg, value = buf[2], buf[3]
            self.commands += 1
            if reg == REG_RATE:
                for hz, code in RATE_CODES.items():
                    if code == value:
                        self.rate = hz
            elif reg == REG_MOUNT_RANGE:
                self.ranges = Ranges(gyro=value & 3, accel=(value >> 2) & 3, mag=(value >> 4) & 3)
            out += buf[:COMMAND_LEN]
            del buf[:COMMAND_LEN]
        return bytes(out)


@dataclass
class Gy95tImuStream:
    """GY-95T bytes -> the protocol's :class:`~bihap_device.protocol.ImuSample` stream.

    The module sends no time stamps: sample ``n`` of a connection is stamped ``n / rate``
    (the module's own clock). A frame lost to an error is not counted as a slot, so each one
    stamps the later samples one period early on this clock; the bridge's lower-envelope clock
    mapping then follows at its drift rate (1 ms/s). seq counts samples mod 2**16 like a device's.
    use_quaternion: pass the module's fused quaternion (else the bridge integrates the gyro
    after its bias calibration).
    """

    rate: float = 200.0
    use_quaternion: bool = True
    decoder: Gy95tDecoder = field(default_factory=Gy95tDecoder)
    _n: int = field(default=0, repr=False)

    def reset(self) -> None:
        """A new connection: sample count and partial frame forgotten."""
        self.decoder.reset()
        self._n = 0

    def feed(self, data: bytes) -> list[p.ImuSample]:
        """Consume ``data``; the samples of the frames it completes."""
        out = []
        for frame in self.decoder.feed(data):
            out.append(frame.to_imu_sample(seq=self._n % 65536, stamp_us=int(round(self._n * 1e6 / self.rate)),
                                           use_quaternion=self.use_quaternion))
            self._n += 1
        return out
