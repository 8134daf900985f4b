"""Rebuild the trainer's raw inputs from a HandObservation and a goal yaw (rclpy-free).

The 61 observation values are the message's fields in Gymnasium-Robotics order with the
quaternion converted once from ROS (x, y, z, w) to MuJoCo (w, x, y, z); the goal is the
sim's goal position (the object's position at the reset, as in training and upstream) + the
goal yaw quaternion, built by the sim's own :func:`bihap_sim.hand_sim.make_goal`.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bihap_common.angles import yaw_from_quaternion
from bihap_policy.features import OBS_QUAT
from bihap_sim.hand_sim import make_goal


class ObservationError(ValueError):
    """A HandObservation's fields are malformed (wrong size or non-finite)."""


def build_observation(joint_position: Sequence[float], joint_velocity: Sequence[float],
                      object_linear_velocity: Sequence[float], object_angular_velocity: Sequence[float],
                      object_position: Sequence[float], object_orientation_xyzw: Sequence[float]) -> np.ndarray:
    """The 61-value observation (see bihap_sim.hand_sim), validated."""
    parts = [(joint_position, 24, "joint_position"), (joint_velocity, 24, "joint_velocity"),
             (object_linear_velocity, 3, "object_linear_velocity"),
             (object_angular_velocity, 3, "object_angular_velocity"),
             (object_position, 3, "object_position"), (object_orientation_xyzw, 4, "object_orientation")]
    arrays = []
    for values, n, name in parts:
        a = np.asarray(values, dtype=np.float64)
        if a.shape != (n,):
            raise ObservationError(f"{name} must have {n} values, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ObservationError(f"{name} contains NaN or Inf")
        arrays.append(a)
    q = arrays[5]
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise ObservationError(f"object_orientation is not a unit quaternion (norm {np.linalg.norm(q):.4f})")
    arrays[5] = np.array([q[3], q[0], q[1], q[2]])
    return np.concatenate(arrays)


def build_goal(goal_position: Sequence[float], goal_yaw: float, observation: np.ndarray | None = None) -> np.ndarray:
    """7-value goal: ``goal_position`` (m; HandObservation.goal_position) + quaternion
    (w, x, y, z) of ``goal_yaw`` rad about z, exactly as the sim and the trainer build it.
    ``observation``: the 61-value observation the goal goes with (:func:`build_observation`): the
    goal's quaternion takes the sign nearer the cube's, as the sim node's goal does
    (:func:`make_goal` ``near``: an operator's target, the short way); None: upstream's (w >= 0)."""
    p = np.asarray(goal_position, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ObservationError(f"goal_position must be 3 finite values, got {p.tolist()}")
    try:
        return make_goal(p, goal_yaw, None if observation is None else observation[OBS_QUAT])
    except ValueError as exc:
        raise ObservationError(str(exc)) from exc


def yaw_from_xyzw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad) of a ROS-order quaternion; NaN when non-finite or of (near) zero norm (< 1e-9).

    :func:`bihap_common.angles.yaw_from_quaternion` (normalisation-free, same yaw)."""
    return yaw_from_quaternion(x, y, z, w, min_norm_sq=1e-18)
