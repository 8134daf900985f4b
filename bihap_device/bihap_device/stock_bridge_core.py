"""Bridge core of the tethered "stock parts" configuration (rclpy-free): one bridge, two links.

No Bi-Hap firmware: the IMU is a GY-95T read over its own UART (:mod:`bihap_device.gy95t`)
and the wheel a stock SimpleFOC board driven over its Commander
(:mod:`bihap_device.simplefoc_link`). :class:`StockBridgeCore` offers what the
``device_bridge`` node uses of :class:`~bihap_device.bridge_core.BridgeCore` (hooks,
``set_command``, ``recentre``, ``snapshot``, ``limiter``), so the node publishes the same
topics (``transport:=stock``).

* IMU link: on every connection the module is told its rate, its ranges and continuous
  output (it echoes each command); frames -> :class:`~bihap_device.gy95t.Gy95tImuStream` ->
  the same :class:`~bihap_device.orientation.OrientationEstimator` (bias calibration,
  recentring) -> ``on_imu``. Samples carry the module's own clock (sample n at n / rate),
  mapped onto the host clock by the same lower-envelope :class:`~bihap_device.bridge_core.ClockMapper`.
* Motor link: feedback torque -> host limits (NaN/Inf rejected, clamp, slew) ->
  :class:`~bihap_device.simplefoc_link.SimpleFocDriver` (torque -> velocity target, host
  watchdog). Vibration cannot be rendered by a velocity-mode board: it is dropped (counted).
* ``connected``: both ports open, IMU frames and monitoring lines each within ``link_timeout``.
  There is no handshake and no authentication: whatever answers on the two ports is taken for
  the parts (say so: the diagnostics name the link "stock parts, unauthenticated serial").
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from . import gy95t
from . import protocol as p
from .bridge_core import ClockMapper
from .limits import CommandLimiter
from .link import SerialLink
from .orientation import Estimate, OrientationEstimator
from .simplefoc_link import SimpleFocConfig, SimpleFocDriver


@dataclass(frozen=True)
class StockConfig:
    """Settings of the two links (units SI).

    imu_url / imu_baudrate: the GY-95T's UART (the module's default 115200). imu_rate: output
    rate commanded at connection (10, 50, 100, 200 Hz). use_quaternion: the module's fused
    quaternion (else gyro integration after bias calibration). motor: the SimpleFOC side.
    torque_limit / torque_rate_limit / max_vibration_frequency: host limits. link_timeout:
    silence of either part that counts as down, s. calibration_time: gyro-bias calibration, s.
    """

    imu_url: str = "/dev/ttyUSB0"
    imu_baudrate: int = 115200
    imu_rate: float = 200.0
    use_quaternion: bool = True
    motor: SimpleFocConfig = field(default_factory=SimpleFocConfig)
    torque_limit: float = 0.05
    torque_rate_limit: float = 100.0
    max_vibration_frequency: float = 400.0
    link_timeout: float = 0.5
    calibration_time: float = 1.0

    def validate(self) -> None:
        if not self.imu_url:
            raise ValueError("imu_url = '': must name the GY-95T's serial port (or a pty)")
        if not self.motor.url:
            raise ValueError("motor_url = '': must name the SimpleFOC board's serial port (or a pty)")
        if float(self.imu_rate) not in gy95t.RATE_CODES:
            raise ValueError(f"imu_rate = {self.imu_rate}: one of {sorted(gy95t.RATE_CODES)} Hz")
        self.motor.validate()


class StockBridgeCore:
    """The ``device_bridge`` core for a GY-95T and a SimpleFOC board (see the module docstring).

    Hooks as :class:`~bihap_device.bridge_core.BridgeCore`: ``on_imu(estimate, sample,
    host_time)``, ``on_link(connected, reason)``; the others are accepted and never called.
    """

    def __init__(self, config: StockConfig, *, clock: Callable[[], float] = time.monotonic,
                 on_imu: Callable[[Estimate, p.ImuSample, float], None] | None = None,
                 on_link: Callable[[bool, str], None] | None = None, **_unused_hooks) -> None:
        config.validate()
        self.config = config
        self.clock = clock
        self.on_imu, self.on_link = on_imu, on_link
        self.limiter = CommandLimiter(config.torque_limit, config.torque_rate_limit, config.max_vibration_frequency)
        self.estimator = OrientationEstimator(calibration_time=config.calibration_time)
        self.stream = gy95t.Gy95tImuStream(rate=config.imu_rate, use_quaternion=config.use_quaternion)
        self.clock_mapper = ClockMapper()
        self.driver = SimpleFocDriver(config.motor, clock=clock)
        self.last_estimate: Estimate | None = None
        self.config_error = ""
        self.imu_samples = 0
        self.commands_sent = 0
        self.commands_rejected = 0
        self.vibration_dropped = 0
        self.reconnects = 0
        self._lock = threading.RLock()
        self._last_imu = float("-inf")
        self._connected = False
        self._down_since = clock()
        self._down_cause = "not connected yet"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.imu_link = SerialLink(config.imu_url, on_bytes=self._on_imu_bytes, on_state=self._on_imu_state,
                                   on_connect=self._imu_setup, baudrate=config.imu_baudrate,
                                   backoff_initial=config.motor.backoff_initial,
                                   backoff_max=config.motor.backoff_max)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self.imu_link.start()
        self.driver.start()
        self._stop.clear()
        self._thread = threading.Thread(target=self._supervise, name="bihap-stock-bridge", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Zero and disable the wheel (``M0``, ``ME0``), stop both links (no ``on_link`` call)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.driver.stop()
        self.imu_link.stop()

    @property
    def connected(self) -> bool:
        return self._connected

    # ------------------------------------------------------------------ commands

    def set_command(self, torque: float, vibration_amplitude: float = 0.0, vibration_frequency: float = 0.0) -> bool:
        """The feedback command: False (counted) when not finite. Vibration is dropped (counted)."""
        now = self.clock()
        with self._lock:
            target = self.limiter.target(torque, vibration_amplitude, vibration_frequency)
            if target is None:
                self.commands_rejected += 1
                return False
            cmd = self.limiter.slew(target, now)
            if cmd.vibration_amplitude > 0.0:
                self.vibration_dropped += 1
            self.driver.set_torque(cmd.torque)
            self.commands_sent += 1
            return True

    def recentre(self) -> None:
        with self._lock:
            self.estimator.recentre()

    def send_config(self, _config) -> bool:
        """Bi-Hap Configs have no meaning for a stock board (its loop is set at connection)."""
        return False

    # ------------------------------------------------------------------ links

    def _imu_setup(self) -> bytes:
        with self._lock:
            self.stream.reset()
            self.clock_mapper.reset()
        return (gy95t.rate_command(self.config.imu_rate) + gy95t.Ranges().command()
                + gy95t.continuous_output_command())

    def _on_imu_state(self, up: bool) -> None:
        if not up:
            with self._lock:
                self.stream.reset()

    def _on_imu_bytes(self, data: bytes) -> None:
        rx = self.clock()
        with self._lock:
            samples = self.stream.feed(data)
            out = []
            for s in samples:
                est = self.estimator.update(s)
                if est is None:
                    continue
                host_time = self.clock_mapper.update(s.stamp_us, rx)
                self.last_estimate = est
                self.imu_samples += 1
                self._last_imu = rx
                out.append((est, s, host_time))
        if self.on_imu is not None:
            for est, s, host_time in out:
                self.on_imu(est, s, host_time)

    def _link_status(self, now: float) -> tuple[bool, str]:
        c = self.config
        imu_ok = self.imu_link.connected and now - self._last_imu <= c.link_timeout
        motor_ok = self.driver.connected and now - self.driver.state.monitor_time <= c.link_timeout
        if imu_ok and motor_ok:
            return True, (f"stock parts, unauthenticated serial: GY-95T on {self.imu_link.resolved or c.imu_url}, "
                          f"SimpleFOC on {self.driver.link.resolved or c.motor.url}")
        why = []
        if not self.imu_link.connected:
            why.append(f"GY-95T port closed ({self.imu_link.last_error or 'opening'})")
        elif not imu_ok:
            why.append(f"no GY-95T frames for {now - self._last_imu:.2f} s "
                       f"(bad checksums {self.stream.decoder.stats.bad_checksum})")
        if not self.driver.connected:
            why.append(f"SimpleFOC port closed ({self.driver.link.last_error or 'opening'})")
        elif not motor_ok:
            why.append(f"no SimpleFOC monitoring for {now - self.driver.state.monitor_time:.2f} s")
        return False, "; ".join(why)

    def _supervise(self) -> None:
        while not self._stop.wait(0.02):
            now = self.clock()
            up, reason = self._link_status(now)
            changed = False
            with self._lock:
                if up != self._connected:
                    changed = True
                    self._connected = up
                    if not up:
                        self._down_since, self._down_cause = now, reason
                    else:
                        self.reconnects += 1
            if changed and self.on_link is not None and not self._stop.is_set():
                self.on_link(up, reason)

    # ------------------------------------------------------------------ state

    def _watchdog_reaction(self) -> float:
        """Seconds from the last fresh torque to ``M0`` in the last stale period (nan: none yet)."""
        st = self.driver.stats
        if st.zero_sent_at is None or st.stale_since is None:
            return float("nan")
        return st.zero_sent_at - st.stale_since

    def snapshot(self) -> dict:
        """The keys the ``device_bridge`` node reads from ``BridgeCore.snapshot()``, plus the parts' own."""
        now = self.clock()
        up, reason = self._link_status(now)
        d = self.driver.snapshot()
        dec = self.stream.decoder.stats
        est = self.last_estimate
        with self._lock:
            return {
                "connected": self._connected, "link_state": "up" if self._connected else "closed",
                "link_reason": reason, "down_cause": self._down_cause if not self._connected else "",
                "down_for_s": 0.0 if self._connected else now - self._down_since,
                "rendering_mode": p.MODE_VELOCITY_PID, "flywheel_speed": d["speed"],
                "flywheel_speed_target": d["speed_target"], "phase_voltage": d["voltage_q"],
                "torque_command": d["torque_command"], "torque_estimate": float("nan"),
                "battery_voltage": float("nan"), "faults": 0, "watchdog_trips": self.driver.stats.stale,
                "frames_received": dec.frames + self.driver.parser.stats.lines,
                "frames_corrupt": dec.dropped + self.driver.parser.stats.unparsed,
                "commands_sent": self.commands_sent, "commands_rejected": self.commands_rejected,
                "reconnects": self.reconnects, "imu_samples": self.imu_samples, "torque_samples": 0,
                "bytes_skipped": 0, "config_error": self.config_error, "authenticated": False,
                "rtt_s": float("nan"),
                "orientation_source": est.source if est is not None else "none",
                "gyro_calibrated": bool(est is not None and est.calibrated),
                "gy95t_bad_checksum": dec.bad_checksum, "gy95t_inconsistent": dec.inconsistent,
                "gy95t_resyncs": dec.resyncs, "gy95t_echoes": dec.echoes,
                "simplefoc_unparsed": self.driver.parser.stats.unparsed,
                "simplefoc_errors": self.driver.parser.stats.errors, "simplefoc_stale": self.driver.state.stale,
                "watchdog_time_s": self.driver.config.watchdog_time,
                "watchdog_reaction_s": self._watchdog_reaction(),
                "vibration_dropped": self.vibration_dropped,
            }
