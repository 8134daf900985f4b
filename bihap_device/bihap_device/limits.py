"""Host-side limits on haptic commands before they reach the device (rclpy-free).

Every command is checked: NaN/Inf anywhere -> rejected (counted, nothing forwarded);
torque clamped to +-``torque_limit`` (N*m) and then slewed at most ``torque_rate_limit``
(N*m/s) away from the last forwarded torque; vibration amplitude clamped to [0, 1],
frequency to [0, ``max_vibration_frequency``] Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import is_finite


@dataclass(frozen=True)
class LimitedCommand:
    """A command that passed the limits: torque N*m, vibration amplitude 0..1, frequency Hz."""

    torque: float
    vibration_amplitude: float
    vibration_frequency: float


class CommandLimiter:
    """Clamp, slew-limit and sanitise torque/vibration commands.

    Args:
        torque_limit: |torque| bound, N*m (> 0).
        torque_rate_limit: slew bound, N*m/s (> 0; inf disables).
        max_vibration_frequency: Hz (> 0).
    """

    def __init__(self, torque_limit: float = 0.05, torque_rate_limit: float = 100.0,
                 max_vibration_frequency: float = 400.0) -> None:
        for name, value in (("torque_limit", torque_limit), ("torque_rate_limit", torque_rate_limit),
                            ("max_vibration_frequency", max_vibration_frequency)):
            if not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.torque_limit = torque_limit
        self.torque_rate_limit = torque_rate_limit
        self.max_vibration_frequency = max_vibration_frequency
        self.last_torque = 0.0
        self._last_time: float | None = None
        self.rejected = 0
        self.clamped = 0

    def target(self, torque: float, amplitude: float, frequency: float) -> LimitedCommand | None:
        """Validate and clamp one requested command (no slew); None when rejected (counted)."""
        if not is_finite(torque, amplitude, frequency):
            self.rejected += 1
            return None
        t = max(-self.torque_limit, min(self.torque_limit, torque))
        a = max(0.0, min(1.0, amplitude))
        f = max(0.0, min(self.max_vibration_frequency, frequency))
        if (t, a, f) != (torque, amplitude, frequency):
            self.clamped += 1
        return LimitedCommand(t, a, f)

    def slew(self, target: LimitedCommand, now: float) -> LimitedCommand:
        """The command to send at ``now`` (s) towards ``target`` under the rate limit."""
        dt = 0.0 if self._last_time is None else max(0.0, now - self._last_time)
        self._last_time = now
        step = self.torque_rate_limit * dt
        delta = target.torque - self.last_torque
        torque = target.torque if abs(delta) <= step else self.last_torque + (step if delta > 0 else -step)
        self.last_torque = torque
        return LimitedCommand(torque, target.vibration_amplitude, target.vibration_frequency)

    def seconds_to_target(self, target: LimitedCommand) -> float:
        """Seconds until :meth:`slew` reaches ``target`` from the last forwarded torque (0: there)."""
        return abs(target.torque - self.last_torque) / self.torque_rate_limit

    def reset(self) -> None:
        """Start again from zero torque (after a link loss the device is at zero)."""
        self.last_torque = 0.0
        self._last_time = None
