"""Angles and quaternions for the feedback strategy (no ROS imports).

Conventions (REP-103): angles in rad, yaw about +z, counter-clockwise positive seen
from above; quaternions in ROS order (x, y, z, w).
"""

from __future__ import annotations

import math

__all__ = ["wrap_angle", "yaw_from_quaternion", "YawUnwrapper", "is_finite"]

_TWO_PI = 2.0 * math.pi


def is_finite(*values: float) -> bool:
    """True when every value is a finite real number (no NaN, no ±Inf)."""
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def wrap_angle(angle: float) -> float:
    """Wrap an angle (rad) into [-pi, pi).

    Non-finite input is returned unchanged (NaN stays NaN), so callers can check it.
    """
    if not math.isfinite(angle):
        return angle
    wrapped = math.fmod(angle + math.pi, _TWO_PI)
    if wrapped < 0.0:
        wrapped += _TWO_PI
    wrapped -= math.pi
    # fmod can round to exactly +pi for inputs a hair below an odd multiple of pi.
    if wrapped >= math.pi:
        wrapped -= _TWO_PI
    return wrapped


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, in [-pi, pi]) of a quaternion in ROS order (x, y, z, w).

    This is the z angle of the intrinsic z-y'-x'' (yaw-pitch-roll) decomposition,
    ``atan2(2(wz + xy), w^2 + x^2 - y^2 - z^2)``. The expression is homogeneous of
    degree 2 in q, so a non-unit quaternion gives the yaw of its normalised
    rotation. A zero-norm or non-finite quaternion returns NaN (reject it).
    """
    if not is_finite(x, y, z, w):
        return math.nan
    norm_sq = x * x + y * y + z * z + w * w
    if norm_sq < 1e-12:
        return math.nan
    siny = 2.0 * (w * z + x * y)
    cosy = w * w + x * x - y * y - z * z
    return math.atan2(siny, cosy)


class YawUnwrapper:
    """Turns a stream of wrapped yaw readings (rad) into a continuous (unwrapped) one.

    Each new reading is placed within pi of the previous unwrapped value. A
    non-finite reading is ignored (returns NaN, keeps the history).
    """

    def __init__(self) -> None:
        self._last: float | None = None

    def reset(self) -> None:
        """Forget the history; the next reading is taken as is."""
        self._last = None

    def __call__(self, yaw: float) -> float:
        """Return the unwrapped yaw (rad) for the wrapped reading ``yaw`` (rad)."""
        if not math.isfinite(yaw):
            return math.nan
        if self._last is None:
            self._last = yaw
        else:
            self._last = self._last + wrap_angle(yaw - self._last)
        return self._last
