"""Device bridge core (rclpy-free): link, handshake, decoding, orientation, command limits, keep-alive.

Threads: the link's reader thread decodes frames and calls the ``on_*`` hooks; a
supervisor thread (``supervisor_rate`` Hz) slews the command towards its target, sends
keep-alive pings, zeroes stale commands and declares the link lost when the device is
silent for ``link_timeout``. All public methods are thread-safe; nothing here raises
because of the link or of bad input.

Link state (:attr:`BridgeCore.state`, with a reason for every change):

* ``closed``: the port is not open (reason: why it went down, and the last open error).
* ``listening``: the port is open; the bridge sends nothing until a valid protocol-v2
  device frame arrives (whatever else sits behind a reused pty never receives a byte).
* ``handshaking``: Hello sent; waiting for the HelloAck (and, keyed, the AuthResult). A
  wrong device id, a failed key proof, a keyless device while ``key`` is set, or no
  answer within ``handshake_timeout`` closes the port and retries with backoff.
* ``up``: the session is established and frames keep arriving; :attr:`connected` is
  True only here. No command, Config or Ping is ever sent in another state. Device
  silence for ``link_timeout`` -> ``closed`` however often the port reopens: only a
  new handshake answered by the device brings the link back.

Command path: :meth:`BridgeCore.set_command` -> :class:`~bihap_device.limits.CommandLimiter`
(NaN/Inf rejected and counted, torque clamped and slew-limited) -> TorqueCommand frame,
sent at once and re-sent by the supervisor while slewing. A command older than
``command_timeout`` is replaced by zero torque (the feedback node went quiet). On link
loss the target is zeroed too, so a reconnect never resumes a stale torque.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from . import protocol as p
from .firmware import FirmwareConfig
from .limits import CommandLimiter, LimitedCommand
from .link import SerialLink
from .orientation import Estimate, OrientationEstimator
from .session import HostHandshake, Session

_log = logging.getLogger(__name__)

CLOSED, LISTENING, HANDSHAKING, UP = "closed", "listening", "handshaking", "up"
"""Link states of :class:`BridgeCore` (see the module docstring)."""

DEVICE_BYTES_PER_S = 28_000
"""The device's telemetry at its nominal rates (IMU 200 Hz, torque sensor 500 Hz, motor state
100 Hz, status 10 Hz: 27.6 kB/s on the wire)."""


def max_backlog_bytes(link_timeout: float) -> int:
    """Unread input beyond which the bridge skips to the newest data: ``link_timeout`` worth of
    telemetry (at least 4 KiB). Data that old is no live link: a starved host serves fresh
    samples rather than falling further behind, and a hung device is noticed within about
    2 x ``link_timeout`` even when a TCP buffer held seconds of its frames."""
    return max(4096, int(link_timeout * DEVICE_BYTES_PER_S))


@dataclass(frozen=True)
class BridgeConfig:
    """Bridge settings (the node's parameters; units SI).

    url: serial_for_url target (port, pty path/symlink, socket://host:port, loop://).
    baudrate: serial baud rate. torque_limit N*m, torque_rate_limit N*m/s,
    max_vibration_frequency Hz: host-side limits. keepalive_period: ping period, s.
    link_timeout: device silence that counts as link loss, s. command_timeout: age after
    which the last feedback command is replaced by zero, s. supervisor_rate: how often the
    supervisor checks the timeouts and the keep-alives, Hz (50: the 0.5 s timeouts to 20 ms, a
    keep-alive at most 60 ms after the last frame, under the device's 200 ms watchdog; a partial
    slew step wakes it at its own deadline, so the rate is not the command's resolution; 200 Hz
    cost the bridge ~1 % of a core more).
    backoff_initial / backoff_max: reconnect delays, s. send_config: send ``device_config``
    on every (re)connection. device_config: firmware configuration to send.
    calibration_time: gyro-bias calibration at rest, s. device_id: the device to talk to
    ('' = any Bi-Hap device). key: the shared key (None: only devices that need none).
    handshake_timeout: longest wait for the device's announce and handshake answers, s.
    """

    url: str = "/tmp/bihap_device"
    baudrate: int = 921600
    torque_limit: float = 0.05
    torque_rate_limit: float = 100.0
    max_vibration_frequency: float = 400.0
    keepalive_period: float = 0.05
    link_timeout: float = 0.5
    command_timeout: float = 0.5
    supervisor_rate: float = 50.0
    backoff_initial: float = 0.05
    backoff_max: float = 1.0
    send_config: bool = True
    device_config: FirmwareConfig = field(default_factory=FirmwareConfig)
    calibration_time: float = 1.0
    device_id: str = ""
    key: bytes | None = field(default=None, repr=False)
    handshake_timeout: float = 1.0

    def validate(self) -> None:
        """Raise ValueError on a value out of range (the message names it, its value and the range)."""
        positive = ("torque_limit", "torque_rate_limit", "max_vibration_frequency", "keepalive_period",
                    "link_timeout", "command_timeout", "supervisor_rate", "backoff_initial",
                    "backoff_max", "calibration_time", "handshake_timeout")
        for name in positive:
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"{name} = {value}: must be finite and > 0")
        if self.backoff_max < self.backoff_initial:
            raise ValueError(f"backoff_max = {self.backoff_max}: must be >= backoff_initial ({self.backoff_initial})")
        if self.keepalive_period >= 0.2:
            raise ValueError(f"keepalive_period = {self.keepalive_period}: must be < the device watchdog (0.2 s)")
        if not self.url:
            raise ValueError("url = '': must name a port, a pty path or socket://HOST:PORT")
        try:
            p.encode_device_id(self.device_id)
        except p.ProtocolError as exc:
            raise ValueError(f"device_id = {self.device_id!r}: {exc}") from None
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
    handshakes: int = 0
    handshake_failures: int = 0
    auth_failures: int = 0
    writes_refused: int = 0
    config_rejected: int = 0
    device_restarts: int = 0
    imu_samples: int = 0
    torque_samples: int = 0
    rtt_s: float = float("nan")


_NO_TYPES: frozenset[int] = frozenset()
_TORQUE_TYPES = frozenset({p.TorqueSensorSample.TYPE})


class BridgeCore:
    """Everything the ``device_bridge`` node does, without ROS.

    Hooks (called from the link or supervisor thread): ``on_imu(estimate, sample, host_time)``,
    ``on_torque(sample, host_time)``, ``on_motor_state(msg, host_time)``,
    ``on_status(msg, host_time)``, ``on_link(connected: bool, reason: str)`` (when
    :attr:`connected` changes; never during :meth:`stop`), ``on_config_result(msg)``.
    ``torque_wanted()`` (asked once per read burst; None: always): False while nobody reads the
    torque sensor; its frames are then only checked and counted (``StreamDecoder.skip_types``),
    not decoded nor passed to ``on_torque``.
    ``host_time`` is the frame's device stamp mapped onto ``clock`` (the host's monotonic
    time, s) by a :class:`ClockMapper`, so samples keep their device spacing however the
    bytes were chunked.
    """

    def __init__(self, config: BridgeConfig, *, clock: Callable[[], float] = time.monotonic,
                 on_imu: Callable[[Estimate, p.ImuSample, float], None] | None = None,
                 on_torque: Callable[[p.TorqueSensorSample, float], None] | None = None,
                 torque_wanted: Callable[[], bool] | None = None,
                 on_motor_state: Callable[[p.MotorState, float], None] | None = None,
                 on_status: Callable[[p.Status, float], None] | None = None,
                 on_link: Callable[[bool, str], None] | None = None,
                 on_config_result: Callable[[p.ConfigResult], None] | None = None) -> None:
        config.validate()
        self.config = config
        self.clock = clock
        self.on_imu, self.on_torque = on_imu, on_torque
        self.torque_wanted = torque_wanted
        self.on_motor_state, self.on_status, self.on_link = on_motor_state, on_status, on_link
        self.on_config_result = on_config_result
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
        self._last_command_tx = 0.0
        self._last_ping = 0.0
        self._last_device_stamp: int | None = None
        self._ping_nonce = 0
        self._ping_sent: dict[int, float] = {}
        self._state = CLOSED
        self._detail = "not started"
        self._state_since = self._down_since = clock()
        self._down_cause = "not connected yet"
        self._drop_reason = ""
        self._refused_delay = 0.0
        self._handshake = HostHandshake(config.device_id, config.key)
        self.session: Session | None = None
        self.config_error = ""
        """Why the device refused the last Config ('' when it applied it)."""
        self._stopping = False
        self._stop = threading.Event()
        # set to wake the supervisor early: a partial slew step finishes at _slew_deadline
        self._wake = threading.Event()
        self._slew_deadline: float | None = None
        self._thread: threading.Thread | None = None
        self.link = SerialLink(config.url, on_bytes=self._on_bytes, on_state=self._on_state,
                               baudrate=config.baudrate, backoff_initial=config.backoff_initial,
                               backoff_max=config.backoff_max,
                               max_backlog=max_backlog_bytes(config.link_timeout),
                               on_skip=lambda n: self.decoder.resync())

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the link and the supervisor."""
        self.link.start()
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._wake.clear()
            self._thread = threading.Thread(target=self._supervise, name="bihap-bridge", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Send a last zero command, stop the threads and close the link (no ``on_link`` call)."""
        with self._lock:
            self._stopping = True
            self._target = None
            if self._state == UP:
                self._send(p.TorqueCommand(torque=0.0))
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.link.stop()

    @property
    def connected(self) -> bool:
        """Link up: a handshake answered by the device, and a device frame within ``link_timeout``."""
        return self._state == UP

    @property
    def state(self) -> str:
        """CLOSED, LISTENING, HANDSHAKING or UP."""
        return self._state

    def link_report(self) -> tuple[str, str, str, float]:
        """(state, present detail, why the link is down ('' while up), seconds since it went down)."""
        with self._lock:
            state, detail, cause = self._state, self._detail, self._down_cause
            if state == CLOSED and self.link.last_error and self.link.last_error_time > self._state_since:
                detail = f"reconnecting: {self.link.last_error}"
            down_for = 0.0 if state == UP else self.clock() - self._down_since
        return state, detail, ("" if state == UP else cause), down_for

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
            if self._slew_deadline is not None:
                self._wake.set()  # the supervisor re-plans its next wake
            return True

    def recentre(self) -> None:
        """Make the present heading the zero of the end-effect target yaw (host side)."""
        self.estimator.recentre()

    def send_config(self, config: FirmwareConfig) -> bool:
        """Validate and send a firmware configuration now (and at every new session). False
        when no session is up (it is sent when one is)."""
        config.validate()
        with self._lock:
            self.config = dataclasses.replace(self.config, device_config=config)
            return self._state == UP and self._send(config.to_message())

    # ------------------------------------------------------------------ internals

    def _send(self, msg: p.Message) -> bool:
        """Send a command frame of the session (sealed with its MAC when keyed); refused
        (False, counted) when no session is up."""
        session = self.session
        if session is None or self._state != UP:
            self.stats.writes_refused += 1
            return False
        return self.link.write(session.seal(self._sequencer.stamp(msg, self.clock() * 1e6)))

    def _send_handshake(self, msg: p.Hello | p.Auth) -> bool:
        return self.link.write(p.encode(self._sequencer.stamp(msg, self.clock() * 1e6)))

    def _set_state(self, state: str, detail: str) -> None:
        """Change state and detail (caller holds the lock); reports ``connected`` changes."""
        was_up = self._state == UP
        if state != self._state:
            self._state_since = self.clock()
        self._state, self._detail = state, detail
        up = state == UP
        if was_up and not up:
            self._down_since = self.clock()
        if up:
            self._down_cause = ""
        if up != was_up and self.on_link is not None and not self._stopping:
            try:
                self.on_link(up, detail if up else self._down_cause)
            except Exception:  # a consumer bug must not stop the link supervision
                _log.exception("on_link callback failed")

    def _drop(self, cause: str, refused: bool = False) -> None:
        """Close the port for ``cause`` (caller holds the lock); the link thread reconnects,
        after a delay doubling up to ``backoff_max`` while handshakes keep being ``refused``."""
        self._drop_reason = cause
        if refused:
            self._refused_delay = min(max(2.0 * self._refused_delay, self.config.backoff_initial),
                                      self.config.backoff_max)
            self.link.drop(self._refused_delay)
        else:
            self.link.drop()

    def _start_session(self, session: Session) -> None:
        """The handshake succeeded (caller holds the lock): configure, zero, go up."""
        self.session = session
        self.stats.handshakes += 1
        self._refused_delay = 0.0
        self.decoder.reset_sequence()
        self.decoder.count_lost = True
        self._last_rx = self.clock()
        kind = "HMAC-SHA256 authenticated" if session.authenticated else "unauthenticated (no key)"
        self._set_state(UP, f"connected to {session.device_id!r} on {self.link.resolved} "
                            f"(protocol {p.PROTOCOL_VERSION}, {kind})")
        if self.config.send_config:
            self._send(self.config.device_config.to_message())
        self._send(p.TorqueCommand())
        self.last_command = LimitedCommand(0.0, 0.0, 0.0)

    def _forward(self, now: float, force: bool = False) -> None:
        """Send the slewed command if it changed, if ``force``, or if it was last sent a keep-alive
        period ago: the device's watchdog zeroes its torque after 200 ms without a host frame (a
        stalled host, a lossy link), and a command that is only sent when it changes would then
        stay zeroed on the device while the host believes it applied."""
        target = self._target
        if target is None or now - self._target_time > self.config.command_timeout:
            target = LimitedCommand(0.0, 0.0, 0.0)
        cmd = self.limiter.slew(target, now)
        # a partial slew step (the rate limit): the supervisor sends the rest when it is due, not
        # on its next period, so a reversal's sign reaches the device within the slew time
        self._slew_deadline = None if cmd.torque == target.torque else \
            now + self.limiter.seconds_to_target(target)
        if force or cmd != self.last_command or now - self._last_command_tx >= self.config.keepalive_period:
            if self._send(p.TorqueCommand(torque=cmd.torque, vibration_amplitude=cmd.vibration_amplitude,
                                          vibration_frequency=cmd.vibration_frequency)):
                self.stats.commands_sent += 1
                self.last_command = cmd
                self._last_command_tx = now

    def _on_state(self, port_open: bool) -> None:
        """The link thread opened or closed the port."""
        with self._lock:
            self.session = None
            self._target = None  # resume from zero after any loss, never a stale torque
            self.limiter.reset()
            self.last_command = LimitedCommand(0.0, 0.0, 0.0)
            if port_open:
                self.decoder.reset()
                self.decoder.count_lost = False  # before a session the device sends only what is addressed to us
                self.motor_state = self.status = None  # nothing stale from an earlier session
                self._set_state(LISTENING, f"port {self.link.resolved} open; waiting for a Bi-Hap device "
                                           "to announce itself (sending nothing until then)")
                return
            if self._state == UP:
                self.stats.link_losses += 1
            cause = self._drop_reason or self.link.last_error or "port closed"
            self._drop_reason = ""
            if self._state == UP or self._down_cause in ("", "not connected yet") or \
                    not cause.startswith("no Bi-Hap device announced"):
                self._down_cause = cause  # keep the first cause over "nobody answered" repeats
            self._set_state(CLOSED, cause)

    def _on_bytes(self, data: bytes) -> None:
        now = self.clock()
        decoder = self.decoder
        if self.torque_wanted is not None:
            decoder.skip_types = _NO_TYPES if self.torque_wanted() else _TORQUE_TYPES
        skipped = decoder.stats.skipped
        messages = decoder.feed(data)
        skipped = decoder.stats.skipped - skipped
        if not messages:  # most reads: torque-sensor frames nobody subscribes to (500 of ~600 a second)
            if skipped and self._state == UP:
                self._last_rx = now
                self.stats.torque_samples += skipped
            return
        with self._lock:
            state = self._state
            if state != UP:
                self._handshake_frames(messages)
                return
            if any(isinstance(m, p.Announce) for m in messages):
                # the device announces itself to peers without a session: it lost ours (it
                # restarted, or timed us out); its frames prove nothing, commands would be refused
                self.stats.link_losses += 1
                self._drop("the device dropped our session (it announces itself again: restarted or timed out)")
                self._down_cause = self._drop_reason
                self._set_state(CLOSED, self._drop_reason)
                return
        self._last_rx = now
        self.stats.torque_samples += skipped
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
            elif isinstance(msg, p.ConfigResult):
                self._on_config_result(msg)

    def _on_config_result(self, msg: p.ConfigResult) -> None:
        if msg.ok:
            self.config_error = ""
        else:
            self.stats.config_rejected += 1
            name = msg.field_name
            value = getattr(self.config.device_config, name, None) if name else None
            self.config_error = (f"device refused the configuration: {name or '?'}"
                                 + (f" = {value:.6g}" if isinstance(value, float) else "")
                                 + f": {p.CONFIG_REASONS.get(msg.reason, msg.reason)}")
        if self.on_config_result is not None:
            self.on_config_result(msg)

    def _handshake_frames(self, messages: list[p.Message]) -> None:
        """Frames while the session is not up (caller holds the lock)."""
        for msg in messages:
            if self._state == LISTENING:
                # a valid v2 device frame: a Bi-Hap device is behind this port; now speak
                self._set_state(HANDSHAKING, f"device heard on {self.link.resolved}; handshake sent")
                self._send_handshake(self._handshake.hello())
                continue
            if self._state != HANDSHAKING:
                return
            step = self._handshake.on_message(msg)
            if step is None:
                continue
            if step.error:
                self.stats.handshake_failures += 1
                if "key" in step.error or "refused" in step.error:
                    self.stats.auth_failures += 1
                self._down_cause = step.error
                self._set_state(HANDSHAKING, step.error)
                self._drop(step.error, refused=True)
                return
            if step.send is not None:
                self._send_handshake(step.send)
                self._set_state(HANDSHAKING, f"device {p.decode_device_id(msg.device_id)!r} proved the key; "
                                             "host proof sent")
            if step.session is not None:
                self._start_session(step.session)
                return

    def _supervise(self) -> None:
        """Every supervisor period: handshake and silence timeouts, the slewed command, keep-alive
        pings. Between periods it wakes when a partial slew step is due (``_slew_deadline``,
        in ``clock`` time; the waits themselves are on the monotonic clock)."""
        period = 1.0 / self.config.supervisor_rate
        next_tick = time.monotonic() + period
        while True:
            with self._lock:
                slew_in = None if self._slew_deadline is None else self._slew_deadline - self.clock()
            wait = next_tick - time.monotonic()
            slew_due = slew_in is not None and slew_in < wait
            if slew_due:
                wait = max(slew_in, 1e-4)
            woken = self._wake.wait(max(0.0, wait))
            if self._stop.is_set():
                return
            if woken:  # a new command with a partial slew: plan again
                self._wake.clear()
                continue
            if slew_due:
                with self._lock:
                    if self._state == UP:
                        self._forward(self.clock())
                    else:
                        self._slew_deadline = None  # nothing to slew without a session
                continue
            next_tick += period
            if next_tick < time.monotonic():  # fell behind (a stalled host): no catch-up burst
                next_tick = time.monotonic() + period
            now = self.clock()
            with self._lock:
                if self._state in (LISTENING, HANDSHAKING) and not self._drop_reason and \
                        now - self._state_since > self.config.handshake_timeout:
                    self.stats.handshake_failures += self._state == HANDSHAKING
                    other = self.decoder.stats.dropped
                    self._drop(f"no Bi-Hap device announced itself on {self.link.resolved} within "
                               f"{self.config.handshake_timeout:g} s"
                               + (f" ({other} unusable frames received)" if other else "")
                               if self._state == LISTENING else
                               f"device on {self.link.resolved} did not complete the handshake within "
                               f"{self.config.handshake_timeout:g} s")
                    continue
                if self._state != UP:
                    continue
                if now - self._last_rx > self.config.link_timeout:
                    self.stats.silent_losses += 1
                    self.stats.link_losses += 1
                    self._drop(f"device silent for {now - self._last_rx:.2f} s "
                               f"(link_timeout {self.config.link_timeout:g} s)")
                    self._down_cause = self._drop_reason
                    self._set_state(CLOSED, self._drop_reason)  # down now; the port closes next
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
        state, detail, cause, down_for = self.link_report()
        session = self.session
        return {
            "connected": state == UP,
            "link_state": state,
            "link_reason": detail,
            "down_cause": cause,
            "down_for_s": round(down_for, 3),
            "port": self.link.resolved,
            "device_id": session.device_id if session else "",
            "authenticated": bool(session and session.authenticated),
            "handshakes": self.stats.handshakes,
            "handshake_failures": self.stats.handshake_failures,
            "auth_failures": self.stats.auth_failures,
            "config_error": self.config_error,
            "device_auth_failures": st.auth_failures if st else 0,
            "device_rx_unauthenticated": st.rx_unauthenticated if st else 0,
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
            "reconnects": max(0, self.stats.handshakes - 1),  # sessions re-established, not port reopens
            "bytes_skipped": self.link.stats.bytes_skipped,
            "port_opens": self.link.stats.connects,
            "link_losses": self.stats.link_losses,
            "rtt_s": self.stats.rtt_s,
            "imu_samples": self.stats.imu_samples,
            "torque_samples": self.stats.torque_samples,
            "orientation_source": self.last_estimate.source if self.last_estimate else "none",
            "gyro_calibrated": self.last_estimate.calibrated if self.last_estimate else False,
            "yaw_drifting": self.last_estimate.drifting if self.last_estimate else False,
        }
