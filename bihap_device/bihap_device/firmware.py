"""The device firmware's behaviour (rclpy-free): what the ESP32 runs at ~1 kHz.

Per loop iteration (``dt`` ~ 1 ms):

1. **Watchdog.** No valid host frame (command, ping, config, recentre) for
   ``watchdog_timeout`` (0.2 s) -> torque and vibration commands forced to zero, the
   trip counted, fault bit WATCHDOG set until the next host frame.
2. **Torque -> wheel speed target.** The body feels tau = -J dw/dt, so the commanded
   body torque tau_cmd (clamped to +-torque_limit) asks for wheel acceleration
   a_cmd = -tau_cmd / J, integrated into the speed target w_t.
3. **Desaturation (momentum washout with a dead band).** Speed beyond the dead band
   ``washout_deadband`` is bled off with time constant ``washout_tau``:
   dw_t/dt = a_cmd - sign(w_t) max(|w_t| - deadband, 0) / washout_tau.
   Inside the dead band the commanded torque is rendered exactly; outside it the
   bleed adds a torque J (|w_t| - deadband) / washout_tau opposing the stored momentum,
   so the wheel never stays near the limit. The target is hard-clamped to
   +-``speed_limit`` (fault bit SPEED_LIMIT: that torque is not rendered).
4. **Velocity measurement.** Encoder angle difference / dt, then SimpleFOC's
   ``LPF_velocity`` (Tf = 0.01 s).
5. **Rendering mode.**
   * ``MODE_VELOCITY_PID`` (the paper): Uq = PID_velocity(w_t - w_f) exactly as SimpleFOC
     (P 0.2, I 20, D 0, Tustin integral clamped to the voltage limit, output clamp,
     1000 V/s output ramp).
   * ``MODE_FEEDFORWARD`` (ours): Uq = R/Kt (J a_t + tau_f(w_t)) + Ke w_t (the voltage that
     gives the wanted wheel acceleration a_t in the firmware's motor model, back-EMF
     and friction compensated) + PID_velocity(LPF(w_t) - w_f). The PID corrects model
     error only: its reference goes through the same low-pass filter as the
     measurement, so the filter lag of the measured speed is not mistaken for an error.
6. **Vibration.** Uq += A V_vib sin(2 pi f t): a voltage carrier superposed on the wheel
   command (above the velocity loop's bandwidth, so the loop does not fight it).
7. Uq clamped to +-voltage_limit (SimpleFOC ``move()``), applied to the motor.

Host frames with NaN/Inf or out-of-range values are rejected and counted (never applied).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from . import protocol as p
from .physics import MotorParams
from .simplefoc import LowPassFilter, PIDController, constrain


DEFAULT_GAINS: dict[int, tuple[float, float, float]] = {
    p.MODE_VELOCITY_PID: (0.2, 20.0, 0.0),  # the paper (SimpleFOC velocity example)
    p.MODE_FEEDFORWARD: (0.2, 2.0, 0.0),  # correction loop only: I/P = 10 rad/s, well damped
}
"""Velocity-PID gains (P V/(rad/s), I V/rad, D V*s/rad) per rendering mode."""


@dataclass(frozen=True)
class FirmwareConfig:
    """Run-time configuration (what a :class:`~bihap_device.protocol.Config` frame sets).

    mode: MODE_VELOCITY_PID | MODE_FEEDFORWARD. vel_p V/(rad/s), vel_i V/rad, vel_d V*s/rad.
    voltage_limit: V. output_ramp: V/s. lpf_tf: s. torque_limit: N*m. speed_limit: rad/s.
    washout_tau: s. washout_deadband: rad/s.
    """

    mode: int = p.MODE_VELOCITY_PID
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

    @classmethod
    def for_mode(cls, mode: int, **overrides: float) -> "FirmwareConfig":
        """Defaults of a rendering mode: its PID gains from :data:`DEFAULT_GAINS`."""
        p_, i_, d_ = DEFAULT_GAINS[mode]
        values = {"mode": mode, "vel_p": p_, "vel_i": i_, "vel_d": d_}
        values.update(overrides)
        return cls(**values)

    def validate(self, supply_voltage: float = 12.0) -> None:
        """Raise ValueError unless every value is finite and in range."""
        if self.mode not in (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD):
            raise ValueError(f"unknown rendering mode {self.mode}")
        values = dataclasses.asdict(self)
        for name, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"{name} is not finite")
        for name in ("vel_p", "vel_i", "vel_d", "output_ramp", "washout_deadband"):
            if values[name] < 0.0:
                raise ValueError(f"{name} must be >= 0")
        for name in ("lpf_tf", "torque_limit", "speed_limit", "washout_tau", "voltage_limit"):
            if values[name] <= 0.0:
                raise ValueError(f"{name} must be > 0")
        if self.voltage_limit > supply_voltage:
            raise ValueError(f"voltage_limit {self.voltage_limit} V > supply {supply_voltage} V")
        if self.torque_limit > 0.2:
            raise ValueError("torque_limit above 0.2 N*m is beyond this device")

    @classmethod
    def from_message(cls, msg: p.Config) -> "FirmwareConfig":
        """Configuration carried by a Config frame (not validated)."""
        return cls(**{name: getattr(msg, name) for name in p.Config.FIELDS})

    def to_message(self) -> p.Config:
        """The Config frame that sets this configuration."""
        return p.Config(**dataclasses.asdict(self))


@dataclass(frozen=True)
class FirmwareConstants:
    """Fixed firmware constants (not changeable over the link).

    watchdog_timeout: s. vibration_voltage: Uq amplitude at vibration amplitude 1, V.
    vibration_max_frequency: Hz. max_command_torque: |torque| in a command accepted
    at all (larger is rejected, not clamped), N*m.
    """

    watchdog_timeout: float = 0.2
    vibration_voltage: float = 2.0
    vibration_max_frequency: float = 400.0
    max_command_torque: float = 1.0


@dataclass
class Firmware:
    """Firmware state machine + control loop. Time ``now`` is the device clock in s.

    model: the motor model the firmware believes (used by the feed-forward mode and the
    torque estimate); it can differ from the emulated plant on purpose.
    """

    config: FirmwareConfig = field(default_factory=FirmwareConfig)
    model: MotorParams = field(default_factory=MotorParams)
    constants: FirmwareConstants = field(default_factory=FirmwareConstants)
    # command state
    torque_request: float = 0.0
    vibration_amplitude: float = 0.0
    vibration_frequency: float = 0.0
    last_host_time: float | None = None
    watchdog_tripped: bool = False
    watchdog_trips: int = 0
    watchdog_trip_time: float | None = None  # device time of the last trip (s)
    commands_received: int = 0
    rx_rejected: int = 0
    # loop state
    speed_target: float = 0.0
    speed_filtered: float = 0.0
    voltage: float = 0.0
    torque_command: float = 0.0  # commanded body torque in use, after watchdog and clamp (N*m)
    torque_active: float = 0.0  # torque the wheel target asks for, washout included (N*m)
    torque_estimate: float = 0.0
    vib_phase: float = 0.0
    faults_latched: int = 0
    recentre_requested: bool = False
    _pid: PIDController = field(init=False, repr=False)
    _lpf: LowPassFilter = field(init=False, repr=False)
    _lpf_ref: LowPassFilter = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.config.validate(self.model.supply_voltage)
        self._build_controllers()

    def _build_controllers(self) -> None:
        c = self.config
        self._pid = PIDController(c.vel_p, c.vel_i, c.vel_d, c.output_ramp, c.voltage_limit)
        self._lpf = LowPassFilter(c.lpf_tf)
        self._lpf_ref = LowPassFilter(c.lpf_tf)
        self._lpf.reset(self.speed_filtered)
        self._lpf_ref.reset(self.speed_target)

    # ------------------------------------------------------------------ host frames

    def handle(self, msg: p.Message, now: float) -> list[p.Message]:
        """Apply one host frame received at ``now``; returns the device's answers (unstamped)."""
        if isinstance(msg, p.TorqueCommand):
            if not p.is_finite(msg.torque, msg.vibration_amplitude, msg.vibration_frequency) or \
                    abs(msg.torque) > self.constants.max_command_torque:
                self._reject()
                return []
            self.torque_request = msg.torque
            self.vibration_amplitude = constrain(msg.vibration_amplitude, 0.0, 1.0)
            self.vibration_frequency = constrain(msg.vibration_frequency, 0.0,
                                                 self.constants.vibration_max_frequency)
            self._feed(now)
            return []
        if isinstance(msg, p.Ping):
            self._feed(now)
            return [p.Pong(nonce=msg.nonce, ping_stamp_us=msg.stamp_us)]
        if isinstance(msg, p.Config):
            try:
                config = FirmwareConfig.from_message(msg)
                config.validate(self.model.supply_voltage)
            except (ValueError, TypeError):
                self._reject()
                return [self.status()]
            self._feed(now)
            self.apply_config(config)
            return [self.status()]
        if isinstance(msg, p.Recentre):
            self._feed(now)
            self.recentre_requested = True
            return []
        return []

    def apply_config(self, config: FirmwareConfig) -> None:
        """Switch to ``config`` (validated), keeping the wheel state; controllers restart."""
        config.validate(self.model.supply_voltage)
        self.config = config
        self._build_controllers()

    def _feed(self, now: float) -> None:
        self.commands_received += 1
        self.last_host_time = now
        self.watchdog_tripped = False

    def _reject(self) -> None:
        self.rx_rejected += 1
        self.faults_latched |= p.FAULT_BITS["CMD_REJECTED"]

    # ------------------------------------------------------------------ control loop

    def tick(self, now: float, dt: float, raw_velocity: float) -> float:
        """One loop iteration at device time ``now``; returns the phase voltage Uq (V)."""
        c, m = self.config, self.model
        # 1. watchdog
        if self.last_host_time is not None and not self.watchdog_tripped and \
                now - self.last_host_time > self.constants.watchdog_timeout:
            self.watchdog_tripped = True
            self.watchdog_trips += 1
            self.watchdog_trip_time = now
        if self.watchdog_tripped or self.last_host_time is None:
            self.torque_request = 0.0
            self.vibration_amplitude = 0.0
        # 2. torque -> wanted wheel acceleration
        tau = constrain(self.torque_request, -c.torque_limit, c.torque_limit)
        self.torque_command = tau
        accel = -tau / m.inertia
        # 3. desaturation
        excess = abs(self.speed_target) - c.washout_deadband
        if excess > 0.0:
            accel -= math.copysign(excess, self.speed_target) / c.washout_tau
        target = self.speed_target + accel * dt
        if abs(target) > c.speed_limit:
            target = math.copysign(c.speed_limit, target)
            self.faults_latched |= p.FAULT_BITS["SPEED_LIMIT"]
        accel = (target - self.speed_target) / dt if dt > 0.0 else 0.0
        self.speed_target = target
        self.torque_active = -m.inertia * accel
        # 4. measured speed
        self.speed_filtered = self._lpf(raw_velocity, dt)
        # 5. rendering mode
        if c.mode == p.MODE_FEEDFORWARD:
            ff = m.resistance / m.kt * (m.inertia * accel + m.friction(target)) + m.ke * target
            uq = ff + self._pid(self._lpf_ref(target, dt) - self.speed_filtered, dt)
        else:
            uq = self._pid(target - self.speed_filtered, dt)
        # 6. vibration
        if self.vibration_amplitude > 0.0 and self.vibration_frequency > 0.0:
            self.vib_phase = (self.vib_phase + 2.0 * math.pi * self.vibration_frequency * dt) % (2.0 * math.pi)
            uq += self.vibration_amplitude * self.constants.vibration_voltage * math.sin(self.vib_phase)
        # 7. SimpleFOC move(): voltage.q constrained to the limit
        if abs(uq) >= c.voltage_limit:
            self.faults_latched |= p.FAULT_BITS["VOLTAGE_SAT"]
        self.voltage = constrain(uq, -c.voltage_limit, c.voltage_limit)
        # model estimate of the reaction torque (voltage mode: no current sensing)
        w = self.speed_filtered
        self.torque_estimate = -(m.kt * (self.voltage - m.ke * w) / m.resistance - m.friction(w))
        return self.voltage

    # ------------------------------------------------------------------ telemetry

    def faults(self, battery_voltage: float) -> int:
        """Fault bitmask now (latched bits included)."""
        bits = self.faults_latched
        if self.watchdog_tripped:
            bits |= p.FAULT_BITS["WATCHDOG"]
        if battery_voltage < 10.5:
            bits |= p.FAULT_BITS["LOW_BATTERY"]
        return bits

    def status(self, battery_voltage: float | None = None, rx_corrupt: int = 0) -> p.Status:
        """A Status message (unstamped). Latched fault bits stay until :meth:`clear_latched`."""
        vb = self.model.supply_voltage if battery_voltage is None else battery_voltage
        msg = p.Status(battery_voltage=vb, faults=self.faults(vb), watchdog_trips=self.watchdog_trips,
                       commands_received=self.commands_received, rx_corrupt=rx_corrupt,
                       rx_rejected=self.rx_rejected, mode=self.config.mode)
        return msg

    def clear_latched(self) -> None:
        """Forget latched fault bits (after they were reported in a Status)."""
        self.faults_latched = 0

    def motor_state(self) -> p.MotorState:
        """A MotorState message (unstamped)."""
        return p.MotorState(speed=self.speed_filtered, speed_target=self.speed_target,
                            phase_voltage=self.voltage, torque_estimate=self.torque_estimate,
                            torque_command=self.torque_command,
                            vibration_amplitude=self.vibration_amplitude, mode=self.config.mode)
