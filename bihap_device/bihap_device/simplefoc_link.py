"""Host side of a stock SimpleFOC board (rclpy-free): torque -> velocity targets over its
Commander, the board's monitoring parsed, a host-side watchdog.

The Bi-Hap firmware turns a torque command into a wheel speed target itself
(:mod:`bihap_device.firmware`, steps 2-3). A stock SimpleFOC board knows only velocity
targets, so that path runs here, with the same function
(:func:`~bihap_device.firmware.speed_target_step`): the body torque asks for wheel
acceleration -torque/J, the speed beyond the dead band is bled off, the target clamped; the
target is sent as ``M<rad/s>`` every ``command_period``. The board's monitoring lines give the
wheel speed and the q-axis voltage (``MMS0100010``: Vq and velocity).

Watchdog (host side): a torque older than ``command_timeout`` (the ROS side went stale) is
replaced by a ramp of the speed target to zero, ending in ``M0``, re-sent while stale. The ramp
runs at ``stale_decel`` (default ``torque_limit / J``: the wheel is stopped as fast as the
device may push on the hand, never harder), so ``M0`` goes out at most
:attr:`SimpleFocConfig.watchdog_time` after the last fresh torque (command_timeout +
speed_limit / stale_decel + one command period; 0.64 s with the defaults). An ``M0`` at once
would be worse for the hand: the board's velocity loop would brake the wheel at its voltage
limit, a reaction torque several times the torque limit. A stock board has no
watchdog of its own: when the *host* dies the wheel keeps its last target (see README "With
real parts" for the sketch lines that add one). A clean :meth:`SimpleFocDriver.stop` sends
``M0`` and ``ME0`` (motor disabled: the wheel coasts).

A reply that does not parse is logged and counted (``CommanderParser.stats.unparsed``); an
``err`` reply is counted too (``errors``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from . import commander as cmd
from .firmware import speed_target_step
from .link import SerialLink
from .physics import MotorParams

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimpleFocConfig:
    """Settings of the host side of a stock SimpleFOC board (units SI).

    url / baudrate: the board's serial port (SimpleFOC examples use 115200). inertia: wheel
    inertia J, kg*m^2. torque_limit N*m, speed_limit rad/s, washout_tau s, washout_deadband rad/s:
    the torque -> speed path (firmware defaults). command_period: target re-send period, s.
    command_timeout: age after which the torque command is stale, s. stale_decel: rad/s^2 of the
    stale ramp to zero (0: ``torque_limit / inertia``, the fastest stop within the torque limit;
    see :attr:`stop_decel`). vel_p / vel_i / vel_d / output_ramp / lpf_tf / voltage_limit: sent to the
    board's velocity loop on every connection. monitor_downsample: board loops per monitoring line.
    """

    url: str = "/dev/ttyACM0"
    baudrate: int = 115200
    inertia: float = MotorParams().inertia
    torque_limit: float = 0.05
    speed_limit: float = 120.0
    washout_tau: float = 0.5
    washout_deadband: float = 50.0
    command_period: float = 0.02
    command_timeout: float = 0.5
    stale_decel: float = 0.0
    vel_p: float = 0.2
    vel_i: float = 20.0
    vel_d: float = 0.0
    output_ramp: float = 1000.0
    lpf_tf: float = 0.01
    voltage_limit: float = 6.0
    monitor_downsample: int = 10
    backoff_initial: float = 0.05
    backoff_max: float = 1.0

    def validate(self) -> None:
        """ValueError naming the first bad value."""
        for name in ("inertia", "torque_limit", "speed_limit", "washout_tau", "command_period", "command_timeout",
                     "lpf_tf", "voltage_limit", "backoff_initial", "backoff_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} = {v}: must be finite and > 0")
        for name in ("stale_decel", "washout_deadband", "vel_p", "vel_i", "vel_d", "output_ramp"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} = {v}: must be finite and >= 0")
        if not 1 <= self.monitor_downsample <= 10000:
            raise ValueError(f"monitor_downsample = {self.monitor_downsample}: must be 1..10000")
        if self.command_period >= 0.2:
            raise ValueError(f"command_period = {self.command_period}: must be < 0.2 s (a sketch watchdog)")

    @property
    def stop_decel(self) -> float:
        """Deceleration of the stale ramp, rad/s^2 (``stale_decel``, or ``torque_limit / inertia``)."""
        return self.stale_decel if self.stale_decel > 0.0 else self.torque_limit / self.inertia

    @property
    def watchdog_time(self) -> float:
        """Longest time from the last fresh torque to ``M0`` on the link, s: command_timeout, the
        ramp from speed_limit at :attr:`stop_decel`, and one command period (the loop's tick)."""
        return self.command_timeout + self.speed_limit / self.stop_decel + self.command_period

    def setup_lines(self) -> list[str]:
        """Commands sent on every connection: velocity mode with voltage torque control, the loop's
        gains and limits, monitoring of Vq and velocity, motor enabled, target 0."""
        n = cmd.format_number
        return ["MC1", "MT0", f"MVP{n(self.vel_p)}", f"MVI{n(self.vel_i)}", f"MVD{n(self.vel_d, 4)}",
                f"MVR{n(self.output_ramp)}", f"MVF{n(self.lpf_tf, 4)}", f"MLU{n(self.voltage_limit)}",
                f"MMS{cmd.monitor_bits(cmd.MON_VOLT_Q | cmd.MON_VEL)}", f"MMD{self.monitor_downsample}",
                "M0", "ME1"]


@dataclass
class DriverStats:
    """lines_sent, targets_sent, monitor (monitoring lines), replies, stale (times the ROS side
    went stale), connects, write_failures; stale_since (driver clock, s: the last torque that was
    fresh when the ramp began) and zero_sent_at (driver clock of the first ``M0`` of that stale
    period; None before it), so ``zero_sent_at - stale_since`` is the watchdog's reaction time."""

    lines_sent: int = 0
    targets_sent: int = 0
    monitor: int = 0
    replies: int = 0
    stale: int = 0
    connects: int = 0
    write_failures: int = 0
    stale_since: float | None = None
    zero_sent_at: float | None = None


@dataclass
class BoardState:
    """What the host knows of the board: speed (rad/s, monitored shaft velocity), voltage_q (V),
    speed_target (rad/s, what the host last sent), torque_command (N*m, what the target renders),
    stale (the watchdog is ramping), monitor_time (host clock of the last monitoring line)."""

    speed: float = float("nan")
    voltage_q: float = float("nan")
    speed_target: float = 0.0
    torque_command: float = 0.0
    stale: bool = True
    monitor_time: float = float("-inf")
    enabled: bool | None = None


class SimpleFocDriver:
    """Torque commands in, velocity targets out to a stock SimpleFOC board; monitoring in.

    Args:
        config: settings. clock: monotonic seconds. on_reply: called with every parsed
            :class:`~bihap_device.commander.Reply` (from the link's thread).
    """

    def __init__(self, config: SimpleFocConfig, *, clock: Callable[[], float] = time.monotonic,
                 on_reply: Callable[[cmd.Reply], None] | None = None) -> None:
        config.validate()
        self.config = config
        self.clock = clock
        self.on_reply = on_reply
        self.parser = cmd.CommanderParser(monitor_variables=cmd.MON_VOLT_Q | cmd.MON_VEL)
        self.stats = DriverStats()
        self.state = BoardState()
        self._lock = threading.RLock()
        self._torque = 0.0
        self._torque_time = float("-inf")
        self._last_step = None
        self._last_sent = float("-inf")
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.link = SerialLink(config.url, on_bytes=self._on_bytes, on_state=self._on_state,
                               on_connect=self._on_connect, baudrate=config.baudrate,
                               backoff_initial=config.backoff_initial, backoff_max=config.backoff_max)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Open the link (reconnecting with backoff) and start the command loop."""
        self.link.start()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="bihap-simplefoc", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Send ``M0`` and ``ME0`` (the wheel coasts), stop the loop, close the link."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.link.connected:
            self._write_lines(["M0", "ME0"])
        self.link.stop()

    @property
    def connected(self) -> bool:
        return self.link.connected

    # ------------------------------------------------------------------ commands

    def set_torque(self, torque: float) -> bool:
        """The body torque to render (N*m, CCW +); False (ignored) when not finite."""
        if not math.isfinite(torque):
            return False
        with self._lock:
            self._torque = torque
            self._torque_time = self.clock()
        return True

    def tick(self, now: float | None = None) -> None:
        """One command step: torque (or the stale ramp) -> speed target -> ``M<target>``."""
        now = self.clock() if now is None else now
        c = self.config
        with self._lock:
            dt = 0.0 if self._last_step is None else min(max(now - self._last_step, 0.0), 0.1)
            self._last_step = now
            stale = now - self._torque_time > c.command_timeout
            if stale and not self.state.stale:
                self.stats.stale += 1
                self.stats.stale_since = self._torque_time
                self.stats.zero_sent_at = None
                _log.warning("SimpleFOC: torque command stale (%.2f s old): ramping the wheel to zero",
                             now - self._torque_time)
            self.state.stale = stale
            target0 = self.state.speed_target
            if stale:
                # straight to zero at stop_decel (no washout on top: the hand feels at most J*stop_decel)
                target = target0 - math.copysign(min(abs(target0), c.stop_decel * dt), target0)
                accel = (target - target0) / dt if dt > 0.0 else 0.0
            else:
                step = speed_target_step(target0, self._torque, dt, inertia=c.inertia, torque_limit=c.torque_limit,
                                         speed_limit=c.speed_limit, washout_tau=c.washout_tau,
                                         washout_deadband=c.washout_deadband)
                target, accel = step.target, step.accel
            self.state.speed_target = target
            self.state.torque_command = -c.inertia * accel
            if self.link.connected:
                line = f"M{cmd.format_number(target)}"
                if self._write_lines([line]):
                    self.stats.targets_sent += 1
                    if stale and line == "M0" and self.stats.zero_sent_at is None:
                        self.stats.zero_sent_at = now
            self._last_sent = now

    def send(self, line: str) -> bool:
        """Send one Commander line (e.g. ``MVP0.25``); the reply comes through ``on_reply``."""
        return self._write_lines([line])

    # ------------------------------------------------------------------ internals

    def _write_lines(self, lines: list[str]) -> bool:
        data = b"".join(cmd.command_line(line) for line in lines)
        for line in lines:
            self.parser.expect_echo(line)
        ok = self.link.write(data)
        if ok:
            self.stats.lines_sent += len(lines)
        else:
            self.stats.write_failures += 1
        return ok

    def _on_connect(self) -> bytes:
        self.stats.connects += 1
        lines = self.config.setup_lines()
        for line in lines:
            self.parser.expect_echo(line)
        self.stats.lines_sent += len(lines)
        with self._lock:
            self.state.speed_target = 0.0
        return b"".join(cmd.command_line(line) for line in lines)

    def _on_state(self, up: bool) -> None:
        if not up:
            with self._lock:
                self.state.speed = float("nan")
                self.state.voltage_q = float("nan")

    def _on_bytes(self, data: bytes) -> None:
        now = self.clock()
        for reply in self.parser.feed(data):
            with self._lock:
                if reply.kind == "monitor":
                    self.stats.monitor += 1
                    self.state.speed = reply.values.get("velocity", self.state.speed)
                    self.state.voltage_q = reply.values.get("voltage_q", self.state.voltage_q)
                    self.state.monitor_time = now
                elif reply.kind not in ("echo", "unparsed"):
                    self.stats.replies += 1
                    if reply.kind == "status":
                        self.state.enabled = reply.groups[0] == "1"
            if self.on_reply is not None:
                try:
                    self.on_reply(reply)
                except Exception:  # a hook must not kill the link thread
                    _log.exception("SimpleFOC on_reply hook failed")

    def _run(self) -> None:
        period = self.config.command_period
        while not self._stop.wait(period):
            try:
                self.tick()
            except Exception:
                _log.exception("SimpleFOC command step failed")

    def snapshot(self) -> dict:
        """State and counters, for diagnostics."""
        with self._lock:
            s = self.state
            return {"connected": self.connected, "speed": s.speed, "voltage_q": s.voltage_q,
                    "speed_target": s.speed_target, "torque_command": s.torque_command, "stale": s.stale,
                    "enabled": s.enabled, "unparsed": self.parser.stats.unparsed,
                    "errors": self.parser.stats.errors, **{f"stats_{k}": v for k, v in vars(self.stats).items()}}

