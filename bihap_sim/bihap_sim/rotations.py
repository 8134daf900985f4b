"""Quaternion and yaw helpers (numpy, batch-ready).

Conventions: MuJoCo quaternions are (w, x, y, z); ROS messages carry (x, y, z, w).
Convert once at the edge with :func:`wxyz_to_xyzw` / :func:`xyzw_to_wxyz`.
Angles are in rad; yaw is the rotation about the world z axis, CCW positive.
"""
from __future__ import annotations

import math

import numpy as np


def quat_from_yaw(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` rad about +z."""
    half = 0.5 * float(yaw)
    return np.array([math.cos(half), 0.0, 0.0, math.sin(half)])


def yaw_from_quat(quat_wxyz: np.ndarray) -> np.ndarray | float:
    """Yaw (rad, in [-pi, pi]) of quaternion(s) (w, x, y, z), ZYX Euler convention."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return float(yaw) if yaw.ndim == 0 else yaw


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angle(s) (rad) to [-pi, pi)."""
    wrapped = (np.asarray(angle, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def unwrap_to(previous: float, wrapped: float) -> float:
    """Return the angle equal to ``wrapped`` modulo 2*pi that is nearest ``previous`` (rad)."""
    return previous + float(wrap_angle(wrapped - previous))


def angular_distance(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """Sign-invariant angular distance 2*arccos(|<q_a, q_b>|) (rad, in [0, pi]).

    Works on (..., 4) arrays in either quaternion order as long as both use the same one.
    This is the paper's distance (Eq. 4), unlike Gymnasium-Robotics' ``d_rot``, which is
    sign-sensitive.
    """
    a = np.asarray(quat_a, dtype=np.float64)
    b = np.asarray(quat_b, dtype=np.float64)
    dot = np.abs(np.sum(a * b, axis=-1))
    norms = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    cos_half = np.clip(dot / np.maximum(norms, 1e-12), 0.0, 1.0)
    return 2.0 * np.arccos(cos_half)


def signed_rotation_distance(quat_a: np.ndarray, quat_b: np.ndarray) -> np.ndarray:
    """Gymnasium-Robotics' rotation distance ``d_rot`` (rad, in [0, 2*pi]): sign-sensitive.

    ``2 * arccos(clip(w(q_a * conj(q_b)), -1, 1))`` exactly as ``ManipulateEnv._goal_distance``
    computes it (no normalisation); w of ``q_a * conj(q_b)`` is the dot product <q_a, q_b>. q and
    -q are the same rotation but 2*pi apart here, so a cube that reaches its goal yaw across
    +-pi (its quaternion's w turned negative) is *not* at the goal: this is the upstream
    ``HandManipulateBlockRotateZ`` task's success test. Batch-ready over (..., 4).
    """
    a = np.asarray(quat_a, dtype=np.float64)
    b = np.asarray(quat_b, dtype=np.float64)
    return 2.0 * np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))


def canonical_quat_wxyz(quat_wxyz: np.ndarray) -> np.ndarray:
    """Return q or -q (same rotation) so that w >= 0 (batch-ready, copies)."""
    q = np.array(quat_wxyz, dtype=np.float64, copy=True)
    flip = q[..., 0] < 0.0
    q[flip] *= -1.0
    return q


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Reorder a quaternion (w, x, y, z) -> (x, y, z, w)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Reorder a quaternion (x, y, z, w) -> (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)
