"""Yaw <-> quaternion and angle wrapping for the nodes (pure Python: no rclpy, no numpy).

Conventions (REP-103): angles in rad, yaw about +z, counter-clockwise positive seen from
above; quaternions in ROS order (x, y, z, w). The in-process simulation and device cores keep
their own (numpy) rotation code so that their results stay bit-identical; these functions are
for the ROS side: turning a message's quaternion into a yaw and back.
"""

from __future__ import annotations

import math

__all__ = ["is_finite", "yaw_from_quaternion", "yaw_to_quaternion", "tilt_from_quaternion", "wrap_angle", "unwrap"]

_TWO_PI = 2.0 * math.pi


def is_finite(*values: float) -> bool:
    """True when every value is a finite real number (no NaN, no +-Inf, no non-number)."""
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def yaw_from_quaternion(x: float, y: float, z: float, w: float, *, min_norm_sq: float = 1e-12) -> float:
    """Yaw (rad, in [-pi, pi]) of a quaternion in ROS order (x, y, z, w).

    The z angle of the intrinsic z-y'-x'' (yaw-pitch-roll) decomposition,
    ``atan2(2(wz + xy), w^2 + x^2 - y^2 - z^2)``. The expression is homogeneous of degree 2
    in q, so a non-unit quaternion gives the yaw of its normalised rotation without
    normalising it. NaN (reject it) when a component is non-finite, when the squared norm
    is below ``min_norm_sq`` (default 1e-12, i.e. a norm below 1e-6) or when the squares
    overflow (e.g. (0, 0, 1e200, 1e200)).
    """
    if not is_finite(x, y, z, w):
        return math.nan
    norm_sq = x * x + y * y + z * z + w * w
    if not norm_sq >= min_norm_sq or norm_sq == 0.0:
        return math.nan
    siny = 2.0 * (w * z + x * y)
    cosy = w * w + x * x - y * y - z * z
    return math.atan2(siny, cosy)


def tilt_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Tilt (rad, in [0, pi]) of a quaternion in ROS order (x, y, z, w): the angle between the
    body's +z axis and the world's +z, ``acos(1 - 2(x^2 + y^2) / |q|^2)``. 0 for a pure yaw; pi/2
    for a cube lying on a side face. NaN for a non-finite or zero quaternion."""
    if not is_finite(x, y, z, w):
        return math.nan
    norm_sq = x * x + y * y + z * z + w * w
    if not norm_sq > 0.0 or not math.isfinite(norm_sq):
        return math.nan
    return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y) / norm_sq)))


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation by ``yaw`` rad about +z."""
    half = 0.5 * float(yaw)
    return (0.0, 0.0, math.sin(half), math.cos(half))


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


def unwrap(reference: float, angle: float) -> float:
    """The angle (rad) equal to ``angle`` modulo 2*pi that is nearest ``reference`` (rad).

    ``reference + wrap_angle(angle - reference)``: the result is within [-pi, pi) of
    ``reference``; NaN when either is non-finite.
    """
    return reference + wrap_angle(angle - reference)
