"""Task states of the error-adaptive feedback rules (paper section III-B), no ROS imports.

The integer values equal the constants of ``bihap_msgs/msg/TaskState.msg``.

Rules (e = wrapped goal - object yaw, rad; de/dt its filtered rate, rad/s; w the
filtered object yaw rate, rad/s; h = ``hysteresis``):

* band, from |e| with hysteresis on the way out: REACHED while |e| < theta_s (kept
  up to theta_s*(1+h) once in), FAR while |e| >= theta_n (entered only at
  theta_n*(1+h) from NEAR or REACHED), NEAR in between;
* OVERSHOOT: the error changed sign (a true zero crossing, not a wrap at ±pi and
  not a goal jump) at most ``overshoot_window`` ago, the band is not REACHED, and
  the error grows because the object moves away from the goal: e*de/dt > 0 and
  -e*w > 0, both rates >= ``overshoot_rate_threshold``. Once in, it lasts while the
  band is not REACHED and both rates stay >= threshold*(1-h) in the growing sense;
* FAILURE: the sim reports the object dropped, or the object has been stalled
  (|w| < ``stall_rate_threshold``) with the band not REACHED for ``stall_hold_time``.
  A stall ends when the band is REACHED or |w| >= threshold*(1+h).

Priority: FAILURE (drop) > FAILURE (stall) > OVERSHOOT > band.

The paper's stall test is de/dt = 0; we test the object's own rate instead, which
is the same for a fixed goal and also catches a jammed cube while the goal moves.
"""

from __future__ import annotations

import enum
import math

__all__ = ["TaskState", "BandClassifier", "OvershootDetector", "StallDetector"]


class TaskState(enum.IntEnum):
    """Task state; values equal ``bihap_msgs/msg/TaskState`` constants."""

    UNKNOWN = 0
    REACHED = 1
    NEAR = 2
    FAR = 3
    OVERSHOOT = 4
    FAILURE = 5


class BandClassifier:
    """REACHED / NEAR / FAR from |e| with outward hysteresis."""

    def __init__(self) -> None:
        self.band: TaskState | None = None

    def reset(self) -> None:
        """Forget the previous band."""
        self.band = None

    def update(self, abs_error: float, theta_s: float, theta_n: float, hysteresis: float) -> TaskState:
        """Classify ``abs_error`` (rad) against the thresholds in force (rad)."""
        up = 1.0 + hysteresis
        prev = self.band
        if prev is TaskState.REACHED:
            s_edge, n_edge = theta_s * up, theta_n * up
        elif prev is TaskState.NEAR:
            s_edge, n_edge = theta_s, theta_n * up
        else:  # FAR, or no previous band: the plain thresholds
            s_edge, n_edge = theta_s, theta_n
        if abs_error < s_edge:
            band = TaskState.REACHED
        elif abs_error < n_edge:
            band = TaskState.NEAR
        else:
            band = TaskState.FAR
        self.band = band
        return band


class OvershootDetector:
    """Error crossed zero recently and the object now moves away from the goal."""

    def __init__(self) -> None:
        self.active = False
        self._last_sign = 0
        self._last_abs = 0.0
        self._t_cross: float | None = None

    def reset(self) -> None:
        """Forget crossings and leave OVERSHOOT."""
        self.active = False
        self._last_sign = 0
        self._last_abs = 0.0
        self._t_cross = None

    def new_target(self, error: float) -> None:
        """The goal jumped: a sign change caused by the jump is not a crossing."""
        self.active = False
        self._t_cross = None
        self._last_sign = _sign(error)
        self._last_abs = abs(error)

    @property
    def last_crossing(self) -> float | None:
        """Time (s) of the last zero crossing, or None."""
        return self._t_cross

    def update(
        self,
        t: float,
        error: float,
        error_rate: float,
        object_rate: float,
        reached: bool,
        window: float,
        rate_threshold: float,
        hysteresis: float,
    ) -> bool:
        """Advance with the sample at time ``t`` (s); return True while in OVERSHOOT."""
        sign = _sign(error)
        if sign != 0:
            if (
                self._last_sign != 0
                and sign != self._last_sign
                and abs(error) + self._last_abs < math.pi  # through 0, not through ±pi
            ):
                self._t_cross = t
            self._last_sign = sign
            self._last_abs = abs(error)
        threshold = rate_threshold * (1.0 - hysteresis) if self.active else rate_threshold
        growing = error * error_rate > 0.0 and abs(error_rate) >= threshold
        moving_away = -error * object_rate > 0.0 and abs(object_rate) >= threshold
        if self.active:
            self.active = (not reached) and growing and moving_away
        else:
            recent = self._t_cross is not None and 0.0 <= t - self._t_cross <= window
            self.active = recent and (not reached) and growing and moving_away
        return self.active


class StallDetector:
    """Object at rest away from the target for a hold time."""

    def __init__(self) -> None:
        self.stalled = False
        self.stall_time = 0.0

    def reset(self) -> None:
        """Restart the hold timer."""
        self.stalled = False
        self.stall_time = 0.0

    def update(
        self,
        dt: float,
        object_rate: float,
        reached: bool,
        rate_threshold: float,
        hold_time: float,
        hysteresis: float,
    ) -> bool:
        """Advance by ``dt`` (s); return True while stalled (FAILURE)."""
        threshold = rate_threshold * (1.0 + hysteresis) if self.stalled else rate_threshold
        at_rest = abs(object_rate) < threshold
        if reached or not at_rest:
            self.reset()
            return False
        self.stall_time += max(dt, 0.0)
        self.stalled = self.stall_time >= hold_time
        return self.stalled


def _sign(x: float) -> int:
    return 1 if x > 0.0 else (-1 if x < 0.0 else 0)
