"""Angles and quaternions for the feedback strategy (no ROS imports).

Conventions (REP-103): angles in rad, yaw about +z, counter-clockwise positive seen
from above; quaternions in ROS order (x, y, z, w).
"""

from __future__ import annotations

import math

# One implementation for the workspace (the same formulas as before, moved there).
from bihap_common.angles import is_finite, wrap_angle, yaw_from_quaternion

__all__ = ["wrap_angle", "yaw_from_quaternion", "YawUnwrapper", "is_finite"]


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
