"""In-process device emulator (rclpy-free): firmware + physics + sensors behind the wire protocol.

``DeviceEmulator`` runs the firmware loop in fixed ticks (1 kHz by default) as fast as
Python allows; nothing in it reads the wall clock. Host bytes go in with
:meth:`DeviceEmulator.receive`, device frames come out of :meth:`DeviceEmulator.read`
(encoded) or :meth:`DeviceEmulator.pop_messages` (decoded objects). Time moves only with
:meth:`step` / :meth:`advance_to`.

Output streams (device clock): IMU 200 Hz, torque sensor 500 Hz (when the rig is
mounted), motor state 100 Hz, status 10 Hz, Pong on each Ping, Status on each Config.

Who may command it: :meth:`receive` / :meth:`handle` are the device's *trusted* inputs
(in-process experiments, like a debug cable). Over a pty or TCP the transports of
:mod:`bihap_device.emulator_server` put :class:`~bihap_device.session.DeviceSessions` in
front: only the session's host reaches :meth:`handle`, and device frames go to it alone.

How the operator's hand holds the device: :meth:`set_hand_orientation` (a setter) or the
``operator`` callback ``f(t) -> (yaw, pitch, roll)`` in rad, evaluated at every IMU sample.
The body's own angular acceleration is not fed back into the wheel dynamics (the body
is hand- or rig-held; see README "Emulator model").
"""

from __future__ import annotations

import collections
import math
import random
from dataclasses import dataclass, field
from typing import Callable

from . import protocol as p
from . import quaternion as qt
from .firmware import HARD_LIMITS, Firmware, FirmwareConfig, FirmwareConstants, HardLimits
from .physics import FlywheelMotor, MotorParams
from .sensors import Encoder, ImuModel, ImuParams, TorqueSensorModel, TorqueSensorParams

OperatorInput = Callable[[float], "tuple[float, float, float]"]


def believed_model(plant: MotorParams) -> MotorParams:
    """What the firmware believes about ``plant``: the plant with calibration error.

    R +10 %, Kt/Ke -5 %, Coulomb friction -30 % (assumed identification errors), so the
    feed-forward mode is not handed a perfect model.
    """
    return MotorParams(resistance=plant.resistance * 1.10, kt=plant.kt * 0.95, ke=plant.ke * 0.95,
                       coulomb=plant.coulomb * 0.7, viscous=plant.viscous,
                       inductance=plant.inductance, inertia=plant.inertia,
                       coulomb_speed=plant.coulomb_speed, supply_voltage=plant.supply_voltage,
                       battery_resistance=plant.battery_resistance)


def _default_firmware_model() -> MotorParams:
    return believed_model(MotorParams())


FIRMWARE_RATE_HZ = 1000.0
"""The emulated firmware's control-loop rate (Hz): :attr:`EmulatorOptions.firmware_rate`'s default."""


def ticks_per_sample(rate: float, firmware_rate: float = FIRMWARE_RATE_HZ) -> int:
    """Firmware ticks between two samples of a stream at ``rate`` Hz: a stream samples on every
    ``firmware_rate / rate``-th tick, so the rate must divide the firmware rate (ValueError else:
    zero, negative, non-finite, faster than the firmware or not a whole divisor)."""
    n = firmware_rate / rate if math.isfinite(rate) and rate > 0.0 else math.nan
    if not math.isfinite(n) or round(n) < 1 or abs(n - round(n)) > 1e-9:
        raise ValueError(f"rate {rate} Hz does not divide the firmware rate {firmware_rate:g} Hz")
    return int(round(n))


@dataclass(frozen=True)
class EmulatorOptions:
    """Emulator set-up (all rates in Hz, on the device clock).

    firmware_rate: control loop rate; imu/torque_sensor/motor_state/status rates must
    divide it. torque_sensor: emit rig torque-sensor samples. plant: the emulated motor;
    firmware_model: the model the firmware uses (feed-forward, torque estimate).
    outbox_limit: frames kept for a reader before the oldest are dropped (counted).
    limits: the firmware's compiled-in hard limits.
    """

    firmware_rate: float = FIRMWARE_RATE_HZ
    motor_state_rate: float = 100.0
    status_rate: float = 10.0
    torque_sensor: bool = True
    encoder_bits: int = 14
    plant: MotorParams = field(default_factory=MotorParams)
    firmware_model: MotorParams = field(default_factory=_default_firmware_model)
    imu: ImuParams = field(default_factory=ImuParams)
    torque_sensor_params: TorqueSensorParams = field(default_factory=TorqueSensorParams)
    config: FirmwareConfig = field(default_factory=FirmwareConfig)
    constants: FirmwareConstants = field(default_factory=FirmwareConstants)
    outbox_limit: int = 20000
    limits: HardLimits = field(default_factory=lambda: HARD_LIMITS)

    def divisor(self, rate: float) -> int:
        """Ticks between two samples of a stream at ``rate`` Hz (:func:`ticks_per_sample`)."""
        return ticks_per_sample(rate, self.firmware_rate)


@dataclass
class EmulatorStats:
    """Emulator counters. ticks: firmware iterations. frames_out: frames queued.
    outbox_dropped: frames dropped because nobody read them."""

    ticks: int = 0
    frames_out: int = 0
    outbox_dropped: int = 0
    hand_rejected: int = 0  # hand orientations refused (non-finite, zero or overflowing norm)


class DeviceEmulator:
    """The Bi-Hap device: firmware + flywheel physics + IMU + rig torque sensor.

    Args:
        options: model and rate set-up.
        seed: seeds every noise source (IMU bias/noise, torque-sensor noise).
        operator: optional hand-input callback ``f(t) -> (yaw, pitch, roll)`` (rad).
    """

    def __init__(self, options: EmulatorOptions | None = None, *, seed: int = 0,
                 operator: OperatorInput | None = None) -> None:
        self.options = options or EmulatorOptions()
        o = self.options
        self.dt = 1.0 / o.firmware_rate
        self._imu_div = o.divisor(o.imu.rate)
        self._ts_div = o.divisor(o.torque_sensor_params.rate)
        self._ms_div = o.divisor(o.motor_state_rate)
        self._st_div = o.divisor(o.status_rate)
        rng = random.Random(seed)
        self.motor = FlywheelMotor(o.plant)
        self.encoder = Encoder(o.encoder_bits)
        self.firmware = Firmware(o.config, o.firmware_model, o.constants, limits=o.limits)
        self.imu = ImuModel(o.imu, random.Random(rng.getrandbits(64)))
        self.torque_sensor = TorqueSensorModel(o.torque_sensor_params, random.Random(rng.getrandbits(64)))
        self.decoder = p.StreamDecoder(accept=p.HOST_TO_DEVICE)
        self.operator = operator
        self.stats = EmulatorStats()
        self._sequencer = p.Sequencer()
        self._outbox: collections.deque[p.Message] = collections.deque()
        self._tick = 0
        self._hand = qt.IDENTITY
        self.on_message: Callable[[p.Message], None] | None = None
        """Optional hook called with every device message as it is produced."""
        self.link = None
        """The :class:`~bihap_device.session.DeviceSessions` serving this device, if any (its
        counters go into the Status)."""

    # ------------------------------------------------------------------ time

    @property
    def time(self) -> float:
        """Device time, s (a whole number of firmware ticks)."""
        return self._tick * self.dt

    @property
    def stamp_us(self) -> int:
        """Device time, microseconds."""
        return int(round(self._tick * self.dt * 1e6))

    def step(self, duration: float) -> None:
        """Advance by ``duration`` seconds (rounded to whole firmware ticks)."""
        self.advance_to(self.time + duration)

    def advance_to(self, t: float) -> None:
        """Run firmware ticks until device time reaches ``t`` (s); never goes backwards."""
        target_tick = int(math.floor(t / self.dt + 1e-6))
        while self._tick < target_tick:
            self._one_tick()

    # ------------------------------------------------------------------ host side

    def receive(self, data: bytes) -> None:
        """Bytes from the host; complete frames are applied at the present device time."""
        for msg in self.decoder.feed(data):
            self.handle(msg)

    def handle(self, msg: p.Message) -> None:
        """Apply one decoded host message now (what :meth:`receive` does per frame)."""
        for answer in self.firmware.handle(msg, self.time):
            if isinstance(answer, p.Status):
                answer = self._status()
            self._emit(answer)
        if self.firmware.recentre_requested:
            self.firmware.recentre_requested = False
            self.imu.recentre(self._hand_orientation())

    def stamp(self, msg: p.Message) -> p.Message:
        """``msg`` with the device's next sequence number and the present device time."""
        return self._sequencer.stamp(msg, self.stamp_us)

    def end_session(self) -> None:
        """The host's session ended: the firmware stops rendering (see Firmware.end_session)."""
        self.firmware.end_session()

    def read(self) -> bytes:
        """All queued device frames, encoded and concatenated (drains the queue)."""
        out = b"".join(p.encode(m) for m in self._outbox)
        self._outbox.clear()
        return out

    def pop_messages(self) -> list[p.Message]:
        """All queued device messages (drains the queue)."""
        out = list(self._outbox)
        self._outbox.clear()
        return out

    # ------------------------------------------------------------------ operator

    def set_hand_orientation(self, yaw: float, pitch: float = 0.0, roll: float = 0.0) -> None:
        """Hold the device at this orientation (rad, REP-103 z-y-x) until changed."""
        if p.is_finite(yaw, pitch, roll):
            self._hand = qt.from_euler(yaw, pitch, roll)

    def set_hand_quaternion(self, q: qt.Quat) -> bool:
        """Hold the device at orientation ``q`` (x, y, z, w) until changed. False (counted in
        ``stats.hand_rejected``, orientation kept) when ``q`` has no finite, non-zero norm."""
        unit = qt.normalized_or_none(q)
        if unit is None:
            self.stats.hand_rejected += 1
            return False
        self._hand = unit
        return True

    def _hand_orientation(self) -> qt.Quat:
        if self.operator is not None:
            try:
                ypr = self.operator(self.time)
            except Exception:  # a broken operator model must not stop the device
                ypr = None
            if ypr is not None and p.is_finite(*ypr):
                self._hand = qt.from_euler(*ypr)
        return self._hand

    @property
    def true_yaw(self) -> float:
        """Yaw of the device body in the world, rad (ground truth)."""
        return qt.yaw(self._hand)

    # ------------------------------------------------------------------ internals

    def _status(self) -> p.Status:
        vb = self.motor.battery_voltage(self.firmware.voltage)
        link = self.link
        if link is None:
            msg = self.firmware.status(vb, rx_corrupt=self.decoder.stats.dropped)
        else:
            s = link.stats
            msg = self.firmware.status(vb, rx_corrupt=self.decoder.stats.dropped + s.rx_corrupt,
                                       auth_failures=s.auth_failures, rx_unauthenticated=s.rx_unauthenticated,
                                       session=p.AUTH_HMAC_SHA256 if link.session is not None
                                       and link.session.authenticated else p.AUTH_NONE)
        self.firmware.clear_latched()
        return msg

    def _emit(self, msg: p.Message) -> None:
        msg = self._sequencer.stamp(msg, self.stamp_us)
        if len(self._outbox) >= self.options.outbox_limit:
            self._outbox.popleft()
            self.stats.outbox_dropped += 1
        self._outbox.append(msg)
        self.stats.frames_out += 1
        if self.on_message is not None:
            self.on_message(msg)

    def _one_tick(self) -> None:
        dt = self.dt
        fw = self.firmware
        raw_velocity = self.encoder.velocity(self.motor.angle, dt)
        uq = fw.tick(self.time, dt, raw_velocity)
        self.motor.step(uq, dt)
        self.torque_sensor.update(self.motor.body_torque, dt)
        self._tick += 1
        self.stats.ticks += 1
        k = self._tick
        if self.options.torque_sensor and k % self._ts_div == 0:
            self._emit(p.TorqueSensorSample(torque_z=self.torque_sensor.sample()))
        if k % self._imu_div == 0:
            fields = self.imu.sample(self._hand_orientation(), self._imu_div * dt)
            self._emit(p.ImuSample(**fields))
        if k % self._ms_div == 0:
            self._emit(fw.motor_state())
        if k % self._st_div == 0:
            self._emit(self._status())
