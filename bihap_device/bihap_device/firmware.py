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
   * ``MODE_FEEDFORWARD`` (ours): Uq = R/Kt (J a_t + tau_f(w_m)) + Ke w_m + PID_velocity(LPF(w_m) - w_f):
     the voltage that gives the wanted wheel acceleration a_t in the firmware's motor model,
     back-EMF and friction compensated. w_m is the speed the wheel will have under that
     voltage: the current lags a voltage step by the winding's L/R, so the wheel's speed is
     the speed target w_t through a first-order lag of the believed L/R (:class:`CurrentLagModel`).
     Compensating the back-EMF of w_t itself (the wheel is not there yet) would feed the
     lag back as extra current: a zero in the torque response and ~40 % overshoot on a
     torque step even with an exact model. The PID corrects model error only: its
     reference goes through the same low-pass filter as the measurement, so the filter lag
     of the measured speed is not mistaken for an error.
6. **Vibration.** Uq += A V_vib sin(2 pi f t): a voltage carrier superposed on the wheel
   command (above the velocity loop's bandwidth, so the loop does not fight it).
7. Uq clamped to +-voltage_limit (SimpleFOC ``move()``), applied to the motor.

Host frames with NaN/Inf or out-of-range values are rejected and counted (never applied).

**Hard limits.** :data:`HARD_LIMITS` are compiled into the firmware: a Config may set any
limit or gain up to them, never beyond. A Config with a value above a hard limit (or
non-finite, or not positive where it must be) is refused whole, counted (``rx_rejected``,
``config_rejected``) and answered with a ConfigResult naming the field, never clamped.
The firmware stores float32, so every comparison is made on float32 values
(:func:`f32`): a host that validates with the same function and the same limits agrees
with the device on every value, including the limits themselves (``f32(0.2) <= f32(0.2)``).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass, field

from . import protocol as p
from .physics import MotorParams
from .simplefoc import LowPassFilter, PIDController, constrain

DEFAULT_GAINS: dict[int, tuple[float, float, float]] = {
    p.MODE_VELOCITY_PID: (0.2, 20.0, 0.0),  # the paper (SimpleFOC velocity example)
    # correction loop only (I/P = 10 rad/s): a stiffer one (0.2, 2.0) rings with the speed filter's
    # 10 ms lag and doubles the torque-step overshoot on the paper-calibrated device
    p.MODE_FEEDFORWARD: (0.05, 0.5, 0.0),
}
"""Velocity-PID gains (P V/(rad/s), I V/rad, D V*s/rad) per rendering mode."""

_F32 = struct.Struct("<f")


def f32(x: float) -> float:
    """``x`` rounded to the nearest float32 (what the wire and the firmware hold); +-inf past float32's range."""
    try:
        return _F32.unpack(_F32.pack(x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


@dataclass(frozen=True)
class HardLimits:
    """Compiled-in bounds of every Config value (float32, as the firmware stores them).

    A Config value must be finite, within [``minimum``, ``maximum``] of its field (compared
    in float32), and ``voltage_limit`` at most the supply voltage.
    """

    maximum: dict[str, float] = field(default_factory=lambda: {
        "vel_p": f32(2.0), "vel_i": f32(200.0), "vel_d": f32(0.05), "voltage_limit": f32(12.0),
        "output_ramp": f32(1.0e5), "lpf_tf": f32(1.0), "torque_limit": f32(0.2), "speed_limit": f32(250.0),
        "washout_tau": f32(100.0), "washout_deadband": f32(250.0)})
    minimum: dict[str, float] = field(default_factory=lambda: {
        "vel_p": 0.0, "vel_i": 0.0, "vel_d": 0.0, "voltage_limit": f32(0.5), "output_ramp": 0.0,
        "lpf_tf": f32(1e-4), "torque_limit": f32(1e-3), "speed_limit": f32(1.0), "washout_tau": f32(0.01),
        "washout_deadband": 0.0})

    def range_text(self, name: str) -> str:
        """``[lo, hi]`` of a field, for messages."""
        return f"[{self.minimum[name]:.6g}, {self.maximum[name]:.6g}]"


HARD_LIMITS = HardLimits()
"""The firmware's hard limits (a Config can lower a limit, never raise it past these)."""


class ConfigRejected(ValueError):
    """A configuration the firmware refuses. field: Config field name ('' none); reason: CONFIG_REASONS code."""

    def __init__(self, name: str, reason: int, text: str) -> None:
        super().__init__(text)
        self.field = name
        self.reason = reason

    @property
    def field_index(self) -> int:
        """Index of the field in :attr:`Config.FIELDS` (255 = none)."""
        return p.Config.FIELDS.index(self.field) if self.field in p.Config.FIELDS else 255


#: The firmware defaults: those of the wire Config frame.
_WIRE_DEFAULTS = p.Config()


@dataclass(frozen=True)
class FirmwareConfig:
    """Run-time configuration (what a :class:`~bihap_device.protocol.Config` frame sets).

    mode: MODE_VELOCITY_PID | MODE_FEEDFORWARD. vel_p V/(rad/s), vel_i V/rad, vel_d V*s/rad.
    voltage_limit: V. output_ramp: V/s. lpf_tf: s. torque_limit: N*m. speed_limit: rad/s.
    washout_tau: s. washout_deadband: rad/s.
    """

    # the defaults are the wire Config frame's (one set: bihap_device.protocol.Config)
    mode: int = _WIRE_DEFAULTS.mode
    vel_p: float = _WIRE_DEFAULTS.vel_p
    vel_i: float = _WIRE_DEFAULTS.vel_i
    vel_d: float = _WIRE_DEFAULTS.vel_d
    voltage_limit: float = _WIRE_DEFAULTS.voltage_limit
    output_ramp: float = _WIRE_DEFAULTS.output_ramp
    lpf_tf: float = _WIRE_DEFAULTS.lpf_tf
    torque_limit: float = _WIRE_DEFAULTS.torque_limit
    speed_limit: float = _WIRE_DEFAULTS.speed_limit
    washout_tau: float = _WIRE_DEFAULTS.washout_tau
    washout_deadband: float = _WIRE_DEFAULTS.washout_deadband

    @classmethod
    def for_mode(cls, mode: int, **overrides: float) -> "FirmwareConfig":
        """Defaults of a rendering mode: its PID gains from :data:`DEFAULT_GAINS`."""
        p_, i_, d_ = DEFAULT_GAINS[mode]
        values = {"mode": mode, "vel_p": p_, "vel_i": i_, "vel_d": d_}
        values.update(overrides)
        return cls(**values)

    def validate(self, supply_voltage: float = 12.0, limits: HardLimits = HARD_LIMITS) -> None:
        """Raise :class:`ConfigRejected` (a ValueError) unless every value, as float32, is finite
        and within ``limits`` (and ``voltage_limit`` within the supply)."""
        if self.mode not in p.RENDERING_MODES:
            raise ConfigRejected("mode", 4, f"mode = {self.mode}: unknown rendering mode (0 or 1)")
        for name, value in dataclasses.asdict(self).items():
            if name == "mode":
                continue
            v = f32(value)
            if math.isnan(v) or (math.isinf(v) and math.isinf(value)):
                raise ConfigRejected(name, 1, f"{name} = {value}: not finite")
            if v > limits.maximum[name]:
                raise ConfigRejected(name, 2, f"{name} = {value:.6g}: above the firmware's hard limit "
                                              f"{limits.maximum[name]:.6g} (allowed {limits.range_text(name)})")
            if v < limits.minimum[name]:
                raise ConfigRejected(name, 3, f"{name} = {value:.6g}: below the minimum "
                                              f"(allowed {limits.range_text(name)})")
        if f32(self.voltage_limit) > f32(supply_voltage):
            raise ConfigRejected("voltage_limit", 5, f"voltage_limit = {self.voltage_limit:.6g} V: above the "
                                                     f"supply {supply_voltage:.6g} V")

    @classmethod
    def from_message(cls, msg: p.Config) -> "FirmwareConfig":
        """Configuration carried by a Config frame (not validated)."""
        return cls(**{name: getattr(msg, name) for name in p.Config.FIELDS})

    def to_message(self) -> p.Config:
        """The Config frame that sets this configuration."""
        return p.Config(**dataclasses.asdict(self))


@dataclass(frozen=True)
class SpeedStep:
    """One step of the torque -> wheel speed target path.

    target: the new speed target, rad/s. accel: its rate of change over the step, rad/s^2.
    torque: the commanded torque after the clamp, N*m. speed_limited: the target hit the limit.
    """

    target: float
    accel: float
    torque: float
    speed_limited: bool


def speed_target_step(speed_target: float, torque: float, dt: float, *, inertia: float, torque_limit: float,
                      speed_limit: float, washout_tau: float, washout_deadband: float) -> SpeedStep:
    """Steps 2 and 3 of the firmware loop (module docstring): the body torque ``torque`` (N*m,
    clamped to +-``torque_limit``) asks for wheel acceleration -torque/J; speed beyond the dead
    band is bled off with ``washout_tau``; the target is clamped to +-``speed_limit``.

    The same function runs in the firmware (Bi-Hap protocol) and on the host in front of a stock
    SimpleFOC board (velocity targets over its Commander, :mod:`bihap_device.simplefoc_link`).
    """
    tau = constrain(torque, -torque_limit, torque_limit)
    accel = -tau / inertia
    excess = abs(speed_target) - washout_deadband
    if excess > 0.0:
        accel -= math.copysign(excess, speed_target) / washout_tau
    target = speed_target + accel * dt
    limited = abs(target) > speed_limit
    if limited:
        target = math.copysign(speed_limit, target)
    accel = (target - speed_target) / dt if dt > 0.0 else 0.0
    return SpeedStep(target, accel, tau, limited)


@dataclass
class CurrentLagModel:
    """The wheel speed a feed-forward voltage produces (rad/s): the speed target through the
    current's first-order lag behind a voltage step, time constant ``tau`` = L/R of the believed
    motor (s), discretised exactly for a target held over each loop step."""

    tau: float
    speed: float = 0.0

    def __call__(self, target: float, dt: float) -> float:
        """The modelled wheel speed after ``dt`` seconds towards ``target`` (rad/s)."""
        if self.tau <= 0.0 or dt <= 0.0:
            self.speed = target
        else:
            self.speed += (1.0 - math.exp(-dt / self.tau)) * (target - self.speed)
        return self.speed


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
    #: slew limit of the commanded torque before it becomes a wheel acceleration (N*m/s; 0 = none),
    #: in MODE_VELOCITY_PID only: the paper's command path as calibrated (bihap_device.calibration);
    #: our feed-forward mode, a different firmware path, has none.
    torque_slew: float = 0.0


@dataclass
class Firmware:
    """Firmware state machine + control loop. Time ``now`` is the device clock in s.

    model: the motor model the firmware believes (used by the feed-forward mode and the
    torque estimate); it can differ from the emulated plant on purpose.
    """

    config: FirmwareConfig = field(default_factory=FirmwareConfig)
    model: MotorParams = field(default_factory=MotorParams)
    constants: FirmwareConstants = field(default_factory=FirmwareConstants)
    limits: HardLimits = field(default_factory=lambda: HARD_LIMITS)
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
    config_rejected: int = 0  # Configs refused (also counted in rx_rejected)
    last_config_error: str = ""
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
    _slewed: float = 0.0  # the slew-limited torque request (FirmwareConstants.torque_slew), N*m
    _pid: PIDController = field(init=False, repr=False)
    _lpf: LowPassFilter = field(init=False, repr=False)
    _lpf_ref: LowPassFilter = field(init=False, repr=False)
    _wheel_model: CurrentLagModel = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.config.validate(self.model.supply_voltage, self.limits)
        self._build_controllers()

    def _build_controllers(self) -> None:
        c = self.config
        self._pid = PIDController(c.vel_p, c.vel_i, c.vel_d, c.output_ramp, c.voltage_limit)
        self._lpf = LowPassFilter(c.lpf_tf)
        self._lpf_ref = LowPassFilter(c.lpf_tf)
        self._lpf.reset(self.speed_filtered)
        self._lpf_ref.reset(self.speed_target)
        m = self.model
        self._wheel_model = CurrentLagModel(m.inductance / m.resistance if m.resistance > 0.0 else 0.0,
                                            self.speed_target)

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
                config.validate(self.model.supply_voltage, self.limits)
            except ConfigRejected as exc:
                self._reject()
                self.config_rejected += 1
                self.last_config_error = str(exc)
                return [p.ConfigResult(ok=0, field=exc.field_index, reason=exc.reason, config_seq=msg.seq),
                        self.status()]
            self._feed(now)
            self.apply_config(config)
            return [p.ConfigResult(ok=1, config_seq=msg.seq), self.status()]
        if isinstance(msg, p.Recentre):
            self._feed(now)
            self.recentre_requested = True
            return []
        return []

    def apply_config(self, config: FirmwareConfig) -> None:
        """Switch to ``config`` (validated), keeping the wheel state; controllers restart."""
        config.validate(self.model.supply_voltage, self.limits)
        self.config = config
        self._build_controllers()

    def end_session(self) -> None:
        """The host's session ended (closed, silent, replaced): stop rendering at once."""
        self.torque_request = 0.0
        self.vibration_amplitude = 0.0
        self.vibration_frequency = 0.0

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
        # 2. torque -> wanted wheel acceleration, 3. desaturation (shared with the host of a stock board)
        request = self.torque_request
        if self.constants.torque_slew > 0.0 and c.mode == p.MODE_VELOCITY_PID:
            # the paper's command path as calibrated (FirmwareConstants.torque_slew): its mode only
            step_max = self.constants.torque_slew * dt
            request = self._slewed = self._slewed + constrain(request - self._slewed, -step_max, step_max)
        else:
            self._slewed = request
        step = speed_target_step(self.speed_target, request, dt, inertia=m.inertia,
                                 torque_limit=c.torque_limit, speed_limit=c.speed_limit,
                                 washout_tau=c.washout_tau, washout_deadband=c.washout_deadband)
        self.torque_command = step.torque
        if step.speed_limited:
            self.faults_latched |= p.FAULT_BITS["SPEED_LIMIT"]
        target, accel = step.target, step.accel
        self.speed_target = target
        self.torque_active = -m.inertia * accel
        # 4. measured speed
        self.speed_filtered = self._lpf(raw_velocity, dt)
        # 5. rendering mode
        if c.mode == p.MODE_FEEDFORWARD:
            wheel = self._wheel_model(target, dt)  # where the wheel will be, not the target itself
            ff = m.resistance / m.kt * (m.inertia * accel + m.friction(wheel)) + m.ke * wheel
            uq = ff + self._pid(self._lpf_ref(wheel, dt) - self.speed_filtered, dt)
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

    def status(self, battery_voltage: float | None = None, rx_corrupt: int = 0, auth_failures: int = 0,
               rx_unauthenticated: int = 0, session: int = p.AUTH_NONE) -> p.Status:
        """A Status message (unstamped). Latched fault bits stay until :meth:`clear_latched`.
        The link counters and session kind come from the device's link layer."""
        vb = self.model.supply_voltage if battery_voltage is None else battery_voltage
        msg = p.Status(battery_voltage=vb, faults=self.faults(vb), watchdog_trips=self.watchdog_trips,
                       commands_received=self.commands_received, rx_corrupt=rx_corrupt,
                       rx_rejected=self.rx_rejected, auth_failures=auth_failures,
                       rx_unauthenticated=rx_unauthenticated, mode=self.config.mode, session=session)
        return msg

    def refused(self) -> None:
        """The link layer refused a peer or a frame: latch AUTH_REFUSED for the next status."""
        self.faults_latched |= p.FAULT_BITS["AUTH_REFUSED"]

    def clear_latched(self) -> None:
        """Forget latched fault bits (after they were reported in a Status)."""
        self.faults_latched = 0

    def motor_state(self) -> p.MotorState:
        """A MotorState message (unstamped)."""
        return p.MotorState(speed=self.speed_filtered, speed_target=self.speed_target,
                            phase_voltage=self.voltage, torque_estimate=self.torque_estimate,
                            torque_command=self.torque_command,
                            vibration_amplitude=self.vibration_amplitude, mode=self.config.mode)
