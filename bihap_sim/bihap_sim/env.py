"""Gymnasium environment ``BiHap/RotateZ-v0`` for training and evaluation.

A ``GoalEnv`` over :class:`bihap_sim.hand_sim.HandSim`: 20 actions in [-1, 1], observation
dict with ``observation`` (61), ``achieved_goal`` (7) and ``desired_goal`` (7), 100 steps per
episode (TimeLimit from the registration). Rewards come from :func:`bihap_sim.reward.compute_reward`
through :meth:`BiHapRotateZEnv.compute_reward`, the one function the trainer's hindsight
relabelling and the evaluation call too.

Options (constructor keywords, or ``reset(options={...})`` for one episode):
``goal_mode`` (see :mod:`bihap_sim.goals`), ``reward_type`` (``paper`` | ``sparse``),
``success_threshold`` (rad), ``distance`` (``upstream`` | ``paper``, see
:func:`bihap_sim.reward.goal_distance`), ``terminate_on_drop`` (bool), and per-reset
``initial_yaw`` (rad) and ``schedule`` (a :class:`bihap_sim.goals.GoalSchedule`).

With ``goal_mode="uniform"``, ``reward_type="sparse"``, ``success_threshold=0.1`` and
``distance="upstream"`` this is Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1``: the same
reset, the same goal (position fixed at the reset pose, uniform yaw quaternion), the same
sign-sensitive success test (``bihap_sim/test/test_sim_parity.py`` steps both side by side).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bihap_sim.goals import GOAL_MODES, GoalSchedule, sample_schedule
from bihap_sim.hand_sim import GOAL_SIZE, N_ACTIONS, OBS_SIZE, HandSim, SimState
from bihap_sim.reward import RewardSpec, compute_reward, goal_distance


class BiHapRotateZEnv(gym.Env):
    """Rotate the cube in the Shadow hand to a goal yaw (see module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, goal_mode: str = "uniform", reward_type: str = "paper",
                 success_threshold: float = 0.05, distance: str = "upstream", terminate_on_drop: bool = False,
                 render_mode: str | None = None, width: int = 480, height: int = 480) -> None:
        if goal_mode not in GOAL_MODES:
            raise ValueError(f"goal_mode must be one of {GOAL_MODES}, got {goal_mode!r}")
        self.goal_mode = goal_mode
        self.reward_spec = RewardSpec(reward_type, success_threshold, distance)
        self.terminate_on_drop = terminate_on_drop
        self.render_mode = render_mode
        self.sim = HandSim(render_mode=render_mode, width=width, height=height)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_ACTIONS,), dtype=np.float32)
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict(
            {"observation": box(OBS_SIZE), "achieved_goal": box(GOAL_SIZE), "desired_goal": box(GOAL_SIZE)}
        )
        self._schedule = GoalSchedule("constant", 0.0)
        self._state: SimState | None = None
        self._seeded = False

    # GoalEnv API -------------------------------------------------------------
    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Batch-ready reward (Eq. 4 or sparse, per ``reward_type``); ``info`` is unused."""
        return compute_reward(achieved_goal, desired_goal, self.reward_spec)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> bool:
        """Terminated only when ``terminate_on_drop`` and the cube fell."""
        return bool(self.terminate_on_drop and info.get("dropped", False))

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> bool:
        """Truncation is the TimeLimit wrapper's job."""
        return False

    # gym.Env API ---------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        if "reward_type" in options or "success_threshold" in options:
            self.reward_spec = RewardSpec(options.get("reward_type", self.reward_spec.reward_type),
                                          options.get("success_threshold", self.reward_spec.success_threshold),
                                          self.reward_spec.distance)
        mode = options.get("goal_mode", self.goal_mode)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(2**31 - 1))  # unseeded first reset: gym's random seed
        self._seeded = True
        # One generator, drawn in Gymnasium-Robotics' order: the reset's seed seeds the sim's
        # generator (initial yaw, position noise), the goal is the next draw of the same one, so
        # reset(seed=s) gives upstream's initial state and goal for seed s (uniform goals).
        state = self.sim.reset(seed=seed, initial_yaw=options.get("initial_yaw"))
        schedule = options.get("schedule")
        if schedule is None:
            schedule = sample_schedule(mode, self.sim.rng, state.object_yaw)
        self._schedule = schedule
        # a constant goal is upstream's (w >= 0, the parity with HandManipulateBlockRotateZ-v1); a
        # moving one is a target trajectory, on the cube's side of ±pi as the sim node sets EF_t
        self.sim.set_goal_yaw(schedule.yaw(0), near_object=schedule.kind != "constant")
        self._state = self.sim.state()
        return self._obs(self._state), self._info(self._state)

    def step(self, action: np.ndarray):
        if self._schedule.kind != "constant":
            self.sim.set_goal_yaw(self._schedule.yaw(self.sim.step_index + 1), near_object=True)
        state = self.sim.step(np.asarray(action, dtype=np.float64))
        self._state = state
        obs, info = self._obs(state), self._info(state)
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        terminated = self.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info)
        return obs, reward, terminated, False, info

    def set_goal_yaw(self, yaw: float) -> None:
        """Set a constant goal yaw (rad) from outside, e.g. the operator's EF_t."""
        self._schedule = GoalSchedule("constant", float(yaw))
        self.sim.set_goal_yaw(yaw)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()

    # helpers -------------------------------------------------------------------
    @staticmethod
    def _obs(state: SimState) -> dict[str, np.ndarray]:
        return {"observation": state.observation, "achieved_goal": state.achieved_goal.copy(),
                "desired_goal": state.goal.copy()}

    def _info(self, state: SimState) -> dict[str, Any]:
        d = float(goal_distance(state.achieved_goal, state.goal, self.reward_spec.distance))
        return {"is_success": float(d < self.reward_spec.success_threshold), "distance": d,
                "dropped": state.dropped, "object_yaw": state.object_yaw, "goal_yaw": state.goal_yaw}
