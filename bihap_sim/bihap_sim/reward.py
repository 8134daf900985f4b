"""The paper's reward (Eq. 4), one batch-ready function for env, HER relabelling and evaluation.

``compute_reward`` is the single source of truth: ``BiHapRotateZEnv.compute_reward``,
the trainer's hindsight relabelling and the offline evaluation all call it, so the three
can never disagree.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bihap_sim.rotations import angular_distance

#: The paper's success threshold on the angular distance (rad).
PAPER_SUCCESS_THRESHOLD = 0.05
#: Gymnasium-Robotics' default rotation threshold (rad).
GYM_SUCCESS_THRESHOLD = 0.1

REWARD_TYPES = ("paper", "sparse")


@dataclass(frozen=True)
class RewardSpec:
    """How a goal distance becomes a reward.

    Attributes:
        reward_type: ``"paper"``: r = -d + r_b with r_b = 1 when d < threshold (Eq. 4);
            ``"sparse"``: r = 0 when d < threshold else -1 (baselines HER).
        success_threshold: success when the angular distance d < this (rad).
    """

    reward_type: str = "paper"
    success_threshold: float = PAPER_SUCCESS_THRESHOLD

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {self.reward_type!r}")
        if not 0.0 < self.success_threshold < np.pi:
            raise ValueError(f"success_threshold must be in (0, pi) rad, got {self.success_threshold}")

    @property
    def reward_range(self) -> tuple[float, float]:
        """(min, max) of one step's reward, for target-Q clipping."""
        if self.reward_type == "paper":
            return (-np.pi, 1.0)
        return (-1.0, 0.0)


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
    """Angular distance (rad) between (..., 7) goals [pos 3, quat (w, x, y, z) 4]; position ignored."""
    a = np.asarray(achieved_goal, dtype=np.float64)
    b = np.asarray(desired_goal, dtype=np.float64)
    return angular_distance(a[..., 3:7], b[..., 3:7])


def is_success(achieved_goal: np.ndarray, desired_goal: np.ndarray, threshold: float) -> np.ndarray:
    """1.0 where the angular distance is below ``threshold`` (rad), else 0.0 (batch-ready)."""
    return (goal_distance(achieved_goal, desired_goal) < threshold).astype(np.float64)


def compute_reward(
    achieved_goal: np.ndarray, desired_goal: np.ndarray, spec: RewardSpec = RewardSpec()
) -> np.ndarray:
    """Reward for (..., 7) goal arrays under ``spec`` (see :class:`RewardSpec`)."""
    d = goal_distance(achieved_goal, desired_goal)
    success = (d < spec.success_threshold).astype(np.float64)
    if spec.reward_type == "paper":
        return -d + success
    return success - 1.0
