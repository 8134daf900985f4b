"""rclpy-free core of the simulation: the Shadow hand + block of Gymnasium-Robotics.

:class:`HandSim` owns the MuJoCo model of ``HandManipulateBlockRotateZ-v1`` (20 substeps of
2 ms, control step dt = 0.04 s), stepping, the 61-value observation in the Gymnasium-Robotics
layout, the goal orientation (set from outside: EF_t), drop detection, seeding and reset.
Both the Gymnasium environment (:mod:`bihap_sim.env`) and the ROS node (:mod:`bihap_sim.sim_node`)
use it, so training and deployment step the very same code.

Observation layout (61 values, float64), as Gymnasium-Robotics builds it::

    [0:24]  hand joint positions (rad)          [24:48] hand joint velocities (rad/s)
    [48:51] object linear velocity (m/s)        [51:54] object angular velocity (rad/s)
    [54:57] object position (m)                 [57:61] object quaternion (w, x, y, z)

Goal (7): goal position (m) + goal quaternion (w, x, y, z), built by :func:`make_goal`. As in
Gymnasium-Robotics (``target_position="ignore"``), the position part is the object's position at
the reset and stays fixed for the episode (the task ignores it; the policy sees it). The policy's
68 inputs are observation + goal.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from bihap_sim.rotations import unwrap_to, yaw_from_quat

#: Control period (s): 20 MuJoCo substeps of 2 ms.
CONTROL_DT = 0.04
N_SUBSTEPS = 20
N_ACTIONS = 20
N_JOINTS = 24
OBS_SIZE = 61
GOAL_SIZE = 7
#: The cube counts as dropped when its centre falls below this height (m); the
#: Gymnasium-Robotics reset accepts a state only above 0.04 m.
DROP_HEIGHT = 0.04
#: Seconds of zero action MuJoCo runs after a reset to let the cube settle (10 steps).
_SETTLE_STEPS = 10


@dataclass
class SimState:
    """One atomic observation of the simulation.

    Attributes:
        step: control steps since the last reset.
        time: simulation time since the last reset (s).
        observation: the 61-value observation (see module docstring).
        goal: the 7-value goal (position m, quaternion w, x, y, z).
        object_yaw: unwrapped cube yaw (rad).
        goal_yaw: unwrapped goal yaw (rad).
        dropped: the cube fell off the palm.
    """

    step: int
    time: float
    observation: np.ndarray
    goal: np.ndarray
    object_yaw: float
    goal_yaw: float
    dropped: bool

    @property
    def achieved_goal(self) -> np.ndarray:
        """The object pose as a goal (position 3 + quaternion w, x, y, z)."""
        return self.observation[54:61]


def _make_block_env(render_mode: str | None, width: int, height: int):
    """Build the Gymnasium-Robotics block env exactly as ``HandManipulateBlockRotateZ-v1`` does."""
    if render_mode is not None and "MUJOCO_GL" not in os.environ:
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    from gymnasium_robotics.envs.shadow_dexterous_hand.manipulate_block import MujocoHandBlockEnv  # noqa: PLC0415 - lazy: gymnasium-robotics loads MuJoCo models

    return MujocoHandBlockEnv(
        target_position="ignore",
        target_rotation="z",
        reward_type="sparse",
        render_mode=render_mode,
        width=width,
        height=height,
    )


def make_goal(position: np.ndarray, yaw: float, near: np.ndarray | None = None) -> np.ndarray:
    """The 7-value goal: ``position`` (m, 3) + quaternion (w, x, y, z) of ``yaw`` rad about +z.

    The yaw is wrapped to [-pi, pi] first, so w >= 0, as Gymnasium-Robotics'
    ``quat_from_angle_and_axis(U(-pi, pi), z)`` gives. The one goal builder of the sim, the
    Gymnasium env, the policy node and evaluation. Raises ``ValueError`` on a non-finite yaw.

    ``near``: a quaternion (w, x, y, z; the cube's): the goal's quaternion takes the sign of the
    two (q and -q, the same orientation) nearer to it, so the upstream sign-sensitive distance
    ``2 arccos(w)`` of their difference is the short rotation, at most pi. An operator's target
    (EF_t) is an orientation: without it a target crossing yaw ±pi flips the goal's sign and a
    policy trained on upstream's sign-sensitive goals is asked for a rotation of almost 2 pi
    (:meth:`HandSim.set_goal_yaw` ``near_object``). ``None``: the upstream goal (w >= 0).
    """
    yaw = float(yaw)
    if not math.isfinite(yaw):
        raise ValueError(f"goal yaw must be finite, got {yaw}")
    quat = upstream_z_quat(math.remainder(yaw, 2.0 * math.pi))
    if near is not None and float(np.dot(quat, np.asarray(near, dtype=np.float64))) < 0.0:
        quat = -quat
    return np.concatenate([np.asarray(position, dtype=np.float64)[:3], quat])


def upstream_z_quat(angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of ``angle`` rad about +z, computed exactly (bit for bit) as
    Gymnasium-Robotics' ``quat_from_angle_and_axis(angle, [0, 0, 1])`` (cos/sin, then normalised)."""
    quat = np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * _Z_AXIS])
    quat /= np.linalg.norm(quat)
    return quat


_Z_AXIS = np.array([0.0, 0.0, 1.0])


class HandSim:
    """The hand + cube simulation with an externally set goal yaw.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` for offscreen frames (needs a GL backend).
        width, height: frame size (pixels) when rendering.
    """

    def __init__(self, render_mode: str | None = None, width: int = 480, height: int = 480) -> None:
        self._env = _make_block_env(render_mode, width, height)
        self._mj = self._env._mujoco
        self._model = self._env.model
        self._data = self._env.data
        names = self._env._model_names
        self.joint_names: list[str] = [n for n in names.joint_names if n.startswith("robot")]
        self._qpos_adr = np.array([self._model.jnt_qposadr[names.joint_name2id[n]] for n in self.joint_names])
        self._qvel_adr = np.array([self._model.jnt_dofadr[names.joint_name2id[n]] for n in self.joint_names])
        obj = names.joint_name2id["object:joint"]
        self._obj_qpos = int(self._model.jnt_qposadr[obj])
        self._obj_qvel = int(self._model.jnt_dofadr[obj])
        self._center_site = names.site_name2id["object:center"]
        ctrlrange = self._model.actuator_ctrlrange
        self._act_centre = (ctrlrange[:, 1] + ctrlrange[:, 0]) / 2.0
        self._act_half = (ctrlrange[:, 1] - ctrlrange[:, 0]) / 2.0
        self._rng = np.random.default_rng()
        self._step = 0
        self._goal_yaw = 0.0
        self._object_yaw = 0.0
        self._goal = np.zeros(GOAL_SIZE)
        self._goal_position = np.zeros(3)
        self.reset(seed=0)

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, initial_yaw: float | None = None,
              goal_yaw: float | None = None) -> SimState:
        """Reset hand and cube; returns the first state.

        Args:
            seed: seeds the RNG for the initial cube yaw and position noise (same seed, same state).
            initial_yaw: initial cube yaw (rad); ``None`` draws it uniformly in [-pi, pi).
            goal_yaw: initial goal yaw (rad); ``None`` keeps the goal at the initial cube yaw.
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        for _attempt in range(100):
            yaw = float(self._rng.uniform(-np.pi, np.pi)) if initial_yaw is None else float(initial_yaw)
            if self._reset_sim(yaw):
                break
        else:  # pragma: no cover - MuJoCo settles the block in practice
            raise RuntimeError("could not place the cube on the palm in 100 attempts")
        self._step = 0
        self._object_yaw = float(yaw_from_quat(self._data.qpos[self._obj_qpos + 3:self._obj_qpos + 7]))
        # upstream _sample_goal (target_position="ignore"): the object's position after the reset
        self._goal_position = self._data.qpos[self._obj_qpos:self._obj_qpos + 3].copy()
        self.set_goal_yaw(self._object_yaw if goal_yaw is None else goal_yaw)
        return self.state()

    def _reset_sim(self, yaw: float) -> bool:
        """Mirror of Gymnasium-Robotics' ``_reset_sim`` for target_rotation='z', with a given yaw."""
        env, m, d = self._env, self._model, self._data
        d.time = env.initial_time
        d.qpos[:] = np.copy(env.initial_qpos)
        d.qvel[:] = np.copy(env.initial_qvel)
        if m.na != 0:
            d.act[:] = None
        self._mj.mj_forward(m, d)
        pos = d.qpos[self._obj_qpos:self._obj_qpos + 3].copy()
        quat = d.qpos[self._obj_qpos + 3:self._obj_qpos + 7].copy()
        from gymnasium_robotics.utils import rotations  # noqa: PLC0415 - lazy: gymnasium-robotics loads MuJoCo models

        quat = rotations.quat_mul(quat, upstream_z_quat(yaw))
        pos = pos + self._rng.normal(size=3, scale=0.005)
        quat /= np.linalg.norm(quat)
        d.qpos[self._obj_qpos:self._obj_qpos + 3] = pos
        d.qpos[self._obj_qpos + 3:self._obj_qpos + 7] = quat
        zero = np.zeros(N_ACTIONS)
        for _ in range(_SETTLE_STEPS):
            self._apply_action(zero)
            try:
                self._mj.mj_step(m, d, nstep=N_SUBSTEPS)
            except Exception:  # pragma: no cover - numerical blow-up: retry
                return False
        self._mj.mj_forward(m, d)
        return bool(d.site_xpos[self._center_site][2] > DROP_HEIGHT)

    # ------------------------------------------------------------------ goal
    def set_goal_yaw(self, yaw: float, *, near_object: bool = False) -> None:
        """Set the goal orientation to ``yaw`` rad about z (EF_t); the goal position stays the
        reset's. ``near_object``: the goal quaternion's sign nearer the cube's quaternion now
        (:func:`make_goal` ``near``; an operator's target, reached the short way); False: the
        upstream goal (w >= 0, what the Gymnasium env samples). Raises ``ValueError`` on
        non-finite input."""
        near = self._data.qpos[self._obj_qpos + 3:self._obj_qpos + 7] if near_object else None
        self._goal = make_goal(self._goal_position, yaw, near)
        self._goal_yaw = float(yaw)
        self._env.goal = self._goal.copy()

    # ------------------------------------------------------------------ step
    def _apply_action(self, action: np.ndarray) -> None:
        """Absolute actuator targets: ctrl = centre + action * half-range (Gymnasium-Robotics)."""
        np.clip(self._act_centre + action * self._act_half, self._model.actuator_ctrlrange[:, 0],
                self._model.actuator_ctrlrange[:, 1], out=self._data.ctrl)

    def step(self, action: np.ndarray) -> SimState:
        """Apply ``action`` (20 values in [-1, 1], clipped) for one control step (0.04 s)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (N_ACTIONS,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {N_ACTIONS} finite values, got shape {a.shape}")
        self._apply_action(np.clip(a, -1.0, 1.0))
        self._mj.mj_step(self._model, self._data, nstep=N_SUBSTEPS)
        self._step += 1
        quat = self._data.qpos[self._obj_qpos + 3:self._obj_qpos + 7]
        self._object_yaw = unwrap_to(self._object_yaw, float(yaw_from_quat(quat)))
        return self.state()

    # ------------------------------------------------------------------ state
    def observation(self) -> np.ndarray:
        """The 61-value observation (see module docstring), a fresh float64 array."""
        d = self._data
        return np.concatenate([
            d.qpos[self._qpos_adr], d.qvel[self._qvel_adr],
            d.qvel[self._obj_qvel:self._obj_qvel + 6], d.qpos[self._obj_qpos:self._obj_qpos + 7],
        ])

    def dropped(self) -> bool:
        """True when the cube centre is below :data:`DROP_HEIGHT` (m)."""
        return bool(self._data.site_xpos[self._center_site][2] < DROP_HEIGHT)

    def state(self) -> SimState:
        """Snapshot of the current state."""
        return SimState(self._step, self._step * CONTROL_DT, self.observation(), self._goal.copy(),
                        self._object_yaw, self._goal_yaw, self.dropped())

    @property
    def rng(self) -> np.random.Generator:
        """The generator of resets (seeded by ``reset(seed=...)``); after a reset, the next
        draws are the goal's, in Gymnasium-Robotics' order (initial yaw, position noise, goal)."""
        return self._rng

    @property
    def step_index(self) -> int:
        """Control steps since the last reset."""
        return self._step

    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) of hand, cube and goal marker; needs ``render_mode='rgb_array'``."""
        self._env._render_callback()
        return self._env.mujoco_renderer.render("rgb_array")

    def close(self) -> None:
        """Release MuJoCo and renderer resources."""
        self._env.close()


def core_rate(steps: int, seed: int = 0) -> float:
    """Steps/s of :meth:`HandSim.step` with a zero action, ``steps`` steps after a reset with
    ``seed`` (one thread, no ROS): the core's speed on this machine now (``bench_sim.py``, and the
    machine speed every experiment records, ``bihap_eval.experiments.machine``). Raises
    ``ValueError`` for ``steps < 1``."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    sim = HandSim()
    try:
        sim.reset(seed=seed)
        action = np.zeros(N_ACTIONS)
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step(action)
        return steps / (time.perf_counter() - t0)
    finally:
        sim.close()
