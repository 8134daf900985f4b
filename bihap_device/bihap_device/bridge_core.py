"""Device bridge core (rclpy-free): link, decoding, orientation, command limits, keep-alive.

Threads: the link's reader thread decodes frames and calls the ``on_*`` hooks; a
supervisor thread (``supervisor_rate`` Hz) slews the command towards its target, sends
keep-alive pings, zeroes stale commands and declares the link lost when the device is
silent for ``link_timeout``. All public methods are thread-safe; nothing here raises
because of the link or of bad input.

Command path: :meth:`BridgeCore.set_command` -> :class:`~bihap_device.limits.CommandLimiter`
(NaN/Inf rejected and counted, torque clamped and slew-limited) -> TorqueCommand frame,
sent at once and re-sent by the supervisor while slewing. A command older than
``command_timeout`` is replaced by zero torque (the feedback node went quiet). On link
loss the target is zeroed too, so a reconnect never resumes a stale torque.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from . import protocol as p
from .firmware import FirmwareConfig
from .limits import CommandLimiter, LimitedCommand
from .link import SerialLink
from .orientation import Estimate, OrientationEstimator


@dataclass(frozen=True)
class BridgeConfig:
    """Bridge settings (the node's parameters; units SI).

    url: serial_for_url target (port, pty path/symlink, socket://host:port, loop://).
    baudrate: serial baud rate. torque_limit N*m, torque_rate_limit N*m/s,
    max_vibration_frequency Hz: host-side limits. keepalive_period: ping period, s.
    link_timeout: device silence that counts as link loss, s. command_timeout: age after
    which the last feedback command is replaced by zero, s. supervisor_rate: Hz.
    backoff_initial / backoff_max: reconnect delays, s. send_config: send ``device_config``
    on every (re)connection. device_config: firmware configuration to send.
    calibration_time: gyro-bias calibration at rest, s.
    """

    url: str = "/tmp/bihap_device"
    baudrate: int = 921600
    torque_limit: float = 0.05
    torque_rate_limit: float = 5.0
    max_vibration_frequency: float = 400.0
    keepalive_period: float = 0.05
    link_timeout: float = 0.5
    command_timeout: float = 0.5
    supervisor_rate: float = 200.0
    backoff_initial: float = 0.05
    backoff_max: float = 1.0
    send_config: bool = True
    device_config: FirmwareConfig = field(default_factory=FirmwareConfig)
    calibration_time: float = 1.0

    def validate(self) -> None:
        """Raise ValueError on a value out of range."""
        positive = ("torque_limit", "torque_rate_limit", "max_vibration_frequency", "keepalive_period",
                    "link_timeout", "command_timeout", "supervisor_rate", "backoff_initial",
                    "backoff_max", "calibration_time")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0")
        if self.backoff_max < self.backoff_initial:
            raise ValueError("backoff_max must be >= backoff_initial")
        if self.keepalive_period >= 0.2:
            raise ValueError("keepalive_period must be < the device watchdog (0.2 s)")
        if not self.url:
            raise ValueError("url must not be empty")
        self.device_config.validate()


class ClockMapper:
    """Maps device time stamps (us) to the host's monotonic clock (s).

    offset = host receive time - device time; its lower envelope (the least-delayed
    frames) is tracked, allowed to creep up by ``drift`` s/s to follow clock drift, and
    reset when the device clock jumps (reboot).
    """

    def __init__(self, drift: float = 1e-3) -> None:
        self.drift = drift
        self._offset: float | None = None
        self._last_rx = 0.0

    def update(self, stamp_us: int, rx_time: float) -> float:
        """Fold in one frame; returns its device stamp on the host clock, s."""
        dev = stamp_us * 1e-6
        sample = rx_time - dev
        if self._offset is None or abs(sample - self._offset) > 1.0:
            self._offset = sample
        else:
            self._offset = min(sample, self._offset + self.drift * max(0.0, rx_time - self._last_rx))
        self._last_rx = rx_time
        return dev + self._offset

    def reset(self) -> None:
        """Forget the offset."""
        self._offset = None


@dataclass
class BridgeStats:
    """Bridge counters (cumulative over reconnections)."""

    commands_sent: int = 0
    commands_rejected: int = 0
    pings_sent: int = 0
    pongs: int = 0
    link_losses: int = 0
    silent_losses: int = 0
    device_restarts: int = 0
    imu_samples: int = 0
    torque_samples: int = 0
    rtt_s: float = float("nan")


class BridgeCore:
    """Everything the ``device_bridge`` node does, without ROS.

    Hooks (called from the link thread): ``on_imu(estimate, sample, host_time)``,
    ``on_torque(sample, host_time)``, ``on_motor_state(msg, host_time)``,
    ``on_status(msg, host_time)``, ``on_link(connected: bool)``. ``host_time`` is the
    frame's device stamp mapped onto ``clock`` (the host's monotonic time, s) by a
    :class:`ClockMapper`, so samples keep their device spacing however the bytes were
    chunked.
    """

    def __init__(self, config: BridgeConfig, *, clock: Callable[[], float] = time.monotonic,
                 on_imu: Callable[[Estimate, p.ImuSample, float], None] | None = None,
                 on_torque: Callable[[p.TorqueSensorSample, float], None] | None = None,
                 on_motor_state: Callable[[p.MotorState, float], None] | None = None,
                 on_status: Callable[[p.Status, float], None] | None = None,
                 on_link: Callable[[bool], None] | None = None) -> None:
        config.validate()
        self.config = config
        self.clock = clock
        self.on_imu, self.on_torque = on_imu, on_torque
        self.on_motor_state, self.on_status, self.on_link = on_motor_state, on_status, on_link
        self.decoder = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
        self.clock_mapper = ClockMapper()
        self.estimator = OrientationEstimator(calibration_time=config.calibration_time)
        self.limiter = CommandLimiter(config.torque_limit, config.torque_rate_limit,
                                      config.max_vibration_frequency)
        self.stats = BridgeStats()
        self.motor_state: p.MotorState | None = None
        self.status: p.Status | None = None
        self.last_estimate: Estimate | None = None
        self.last_command = LimitedCommand(0.0, 0.0, 0.0)
        self._lock = threading.RLock()
        self._sequencer = p.Sequencer()
        self._target: LimitedCommand | None = None
        self._target_time = 0.0
        self._last_rx = 0.0
        self._last_ping = 0.0
        self._last_device_stamp: int | None = None
        self._ping_nonce = 0
        self._ping_sent: dict[int, float] = {}
        self._connected = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.link = SerialLink(config.url, on_bytes=self._on_bytes, on_state=self._on_state,
                               on_connect=self._hello, baudrate=config.baudrate,
                               backoff_initial=config.backoff_initial, backoff_max=config.backoff_max)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the link and the supervisor."""
        self.link.start()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._supervise, name="bihap-bridge", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Send a last zero command, stop the threads and close the link."""
        with self._lock:
            self._target = None
            if self.link.connected:
                self._send(p.TorqueCommand(torque=0.0))
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.link.stop()

    @property
    def connected(self) -> bool:
        """Link up (port open and the device heard within ``link_timeout``)."""
        return self._connected

    # ------------------------------------------------------------------ commands

    def set_command(self, torque: float, vibration_amplitude: float = 0.0,
                    vibration_frequency: float = 0.0) -> bool:
        """New haptic command (N*m, 0..1, Hz). False when rejected (NaN/Inf; counted)."""
        with self._lock:
            target = self.limiter.target(torque, vibration_amplitude, vibration_frequency)
            if target is None:
                self.stats.commands_rejected += 1
                return False
            self._target = target
            self._target_time = self.clock()
            self._forward(self._target_time, force=True)
            return True

    def recentre(self) -> None:
        """Make the present heading the zero of the end-effect target yaw (host side)."""
        self.estimator.recentre()

    def send_config(self, config: FirmwareConfig) -> bool:
        """Validate and send a firmware configuration now (also used at every reconnect)."""
        config.validate()
        with self._lock:
            self.config = dataclasses.replace(self.config, device_config=config)
            return self._send(config.to_message())

    # ------------------------------------------------------------------ internals

    def _send(self, msg: p.Message) -> bool:
        frame = p.encode(self._sequencer.stamp(msg, self.clock() * 1e6))
        return self.link.write(frame)

    def _forward(self, now: float, force: bool = False) -> None:
        """Send the slewed command if it changed (or ``force``); pings keep the device fed otherwise."""
        target = self._target
        if target is None or now - self._target_time > self.config.command_timeout:
            target = LimitedCommand(0.0, 0.0, 0.0)
        cmd = self.limiter.slew(target, now)
        if force or cmd != self.last_command:
            if self._send(p.TorqueCommand(torque=cmd.torque, vibration_amplitude=cmd.vibration_amplitude,
                                          vibration_frequency=cmd.vibration_frequency)):
                self.stats.commands_sent += 1
                self.last_command = cmd

    def _hello(self) -> bytes:
        """Bytes sent right after (re)connecting: a delimiter to flush the device's
        receiver, the configuration, a zero command."""
        with self._lock:
            self.decoder.reset()
            self.limiter.reset()
            self.last_command = LimitedCommand(0.0, 0.0, 0.0)
            self._last_rx = self.clock()
            out = b"\x00"
            if self.config.send_config:
                out += p.encode(self._sequencer.stamp(self.config.device_config.to_message(),
                                                      self.clock() * 1e6))
            out += p.encode(self._sequencer.stamp(p.TorqueCommand(), self.clock() * 1e6))
            return out

    def _on_state(self, up: bool) -> None:
        with self._lock:
            was = self._connected
            self._connected = up
            if not up:  # the device zeroes itself (watchdog); resume from zero, never a stale torque
                self._target = None
                self.limiter.reset()
                self.last_command = LimitedCommand(0.0, 0.0, 0.0)
                if was:
                    self.stats.link_losses += 1
        if self.on_link is not None and up != was:
            self.on_link(up)

    def _on_bytes(self, data: bytes) -> None:
        now = self.clock()
        messages = self.decoder.feed(data)
        if messages:
            self._last_rx = now
        for msg in messages:
            if self._last_device_stamp is not None and msg.stamp_us + 1_000_000 < self._last_device_stamp:
                self.stats.device_restarts += 1  # device clock went back: it rebooted
                self.estimator.reset()
                self.clock_mapper.reset()
            self._last_device_stamp = msg.stamp_us
            t_host = self.clock_mapper.update(msg.stamp_us, now)
            if isinstance(msg, p.ImuSample):
                est = self.estimator.update(msg)
                if est is not None:
                    self.stats.imu_samples += 1
                    self.last_estimate = est
                    if self.on_imu is not None:
                        self.on_imu(est, msg, t_host)
            elif isinstance(msg, p.TorqueSensorSample):
                self.stats.torque_samples += 1
                if self.on_torque is not None:
                    self.on_torque(msg, t_host)
            elif isinstance(msg, p.MotorState):
                self.motor_state = msg
                if self.on_motor_state is not None:
                    self.on_motor_state(msg, t_host)
            elif isinstance(msg, p.Status):
                self.status = msg
                if self.on_status is not None:
                    self.on_status(msg, t_host)
            elif isinstance(msg, p.Pong):
                sent = self._ping_sent.pop(msg.nonce, None)
                self.stats.pongs += 1
                if sent is not None:
                    self.stats.rtt_s = now - sent

    def _supervise(self) -> None:
        period = 1.0 / self.config.supervisor_rate
        while not self._stop.wait(period):
            now = self.clock()
            with self._lock:
                if not self.link.connected:
                    continue
                if now - self._last_rx > self.config.link_timeout:
                    self.stats.silent_losses += 1
                    self.link.drop()  # the reader thread closes, reports the loss and reconnects
                    continue
                self._forward(now)
                if now - self._last_ping >= self.config.keepalive_period:
                    self._ping_nonce = (self._ping_nonce + 1) % (1 << 32)
                    if self._send(p.Ping(nonce=self._ping_nonce)):
                        self.stats.pings_sent += 1
                        self._ping_sent = {self._ping_nonce: now}
                    self._last_ping = now

    # ------------------------------------------------------------------ reporting

    def snapshot(self) -> dict:
        """Counters and latest device values for DeviceState and /diagnostics."""
        ms, st = self.motor_state, self.status
        return {
            "connected": self._connected,
            "rendering_mode": (ms.mode if ms else self.config.device_config.mode),
            "flywheel_speed": ms.speed if ms else 0.0,
            "flywheel_speed_target": ms.speed_target if ms else 0.0,
            "phase_voltage": ms.phase_voltage if ms else 0.0,
            "torque_command": self.last_command.torque,
            "torque_estimate": ms.torque_estimate if ms else 0.0,
            "battery_voltage": st.battery_voltage if st else 0.0,
            "faults": st.faults if st else 0,
            "watchdog_trips": st.watchdog_trips if st else 0,
            "frames_received": self.decoder.stats.frames,
            "frames_corrupt": self.decoder.stats.dropped,
            "frames_lost": self.decoder.stats.lost,
            "commands_sent": self.stats.commands_sent,
            "commands_rejected": self.stats.commands_rejected,
            "reconnects": max(0, self.link.stats.connects - 1),
            "link_losses": self.stats.link_losses,
            "rtt_s": self.stats.rtt_s,
            "imu_samples": self.stats.imu_samples,
            "torque_samples": self.stats.torque_samples,
            "last_error": self.link.last_error,
            "orientation_source": self.last_estimate.source if self.last_estimate else "none",
            "gyro_calibrated": self.last_estimate.calibrated if self.last_estimate else False,
            "yaw_drifting": self.last_estimate.drifting if self.last_estimate else False,
        }
