"""Small quaternion helpers in ROS order (x, y, z, w), Hamilton convention (rclpy-free).

A quaternion q maps body-frame vectors to world-frame vectors: v_w = q v_b q*.
Plain tuples of floats keep the per-sample cost low at 200-1000 Hz.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


def multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def conjugate(q: Quat) -> Quat:
    """Conjugate (the inverse of a unit quaternion)."""
    return (-q[0], -q[1], -q[2], q[3])


def normalize(q: Quat) -> Quat:
    """Unit quaternion along ``q`` (identity when ``q`` is zero or not finite)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 1e-12 and math.isfinite(n)):
        return IDENTITY
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def normalized_or_none(q: Quat) -> Quat | None:
    """Unit quaternion along ``q``, or None when its norm is not finite (a NaN/Inf component,
    or squares that overflow: (0, 0, 1e200, 1e200)) or below 1e-9: such input is rejected,
    never read as the identity or as yaw 0."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (math.isfinite(n) and n > 1e-9):
        return None
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def from_euler(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> Quat:
    """Quaternion of intrinsic z-y'-x'' rotations (yaw, pitch, roll), rad (REP-103)."""
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def yaw(q: Quat) -> float:
    """Yaw (rotation about world z) of ``q`` in (-pi, pi], rad."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def from_rotvec(rx: float, ry: float, rz: float) -> Quat:
    """Quaternion of the rotation vector (axis * angle, rad)."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return normalize((0.5 * rx, 0.5 * ry, 0.5 * rz, 1.0))
    s = math.sin(0.5 * angle) / angle
    return (rx * s, ry * s, rz * s, math.cos(0.5 * angle))


def to_rotvec(q: Quat) -> tuple[float, float, float]:
    """Rotation vector (axis * angle, rad, angle in [0, pi]) of unit quaternion ``q``."""
    x, y, z, w = q
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


def rotate(q: Quat, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Rotate vector ``v`` by ``q`` (body -> world for an orientation quaternion)."""
    p = multiply(multiply(q, (v[0], v[1], v[2], 0.0)), conjugate(q))
    return (p[0], p[1], p[2])


def unwrap(previous: float, angle: float) -> float:
    """Continue the unwrapped angle ``previous`` with the wrapped ``angle`` (rad)."""
    return previous + math.remainder(angle - previous, 2.0 * math.pi)
