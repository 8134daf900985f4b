"""The paper's reward (Eq. 4), one batch-ready function for env, HER relabelling and evaluation.

``compute_reward`` is the single source of truth: ``BiHapRotateZEnv.compute_reward``,
the trainer's hindsight relabelling and the offline evaluation all call it, so the three
can never disagree.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bihap_sim.rotations import angular_distance, signed_rotation_distance

#: The paper's success threshold on the angular distance (rad).
PAPER_SUCCESS_THRESHOLD = 0.05
#: Gymnasium-Robotics' default rotation threshold (rad).
GYM_SUCCESS_THRESHOLD = 0.1

REWARD_TYPES = ("paper", "sparse", "tiered", "sparse_bonus")
#: rad: the bands of the ``tiered`` reward (Gymnasium-Robotics' 0.1, the paper's 0.05, the game's 1.6 deg).
TIERS = (0.1, 0.05, 0.028)
#: The ``sparse_bonus`` reward's precision pay: what a step within every band below the threshold
#: earns over one just inside the threshold.
PRECISION_BONUS = 0.5
#: ``upstream``: Gymnasium-Robotics' sign-sensitive ``d_rot`` (the standard task's success test);
#: ``paper``: the sign-invariant 2*arccos(|<q_a, q_b>|) of Eq. 4.
DISTANCES = ("upstream", "paper")


@dataclass(frozen=True)
class RewardSpec:
    """How a goal distance becomes a reward.

    Attributes:
        reward_type: ``"paper"``: r = -d + r_b with r_b = 1 when d < threshold (Eq. 4);
            ``"sparse"``: r = 0 when d < threshold else -1 (baselines HER);
            ``"tiered"``: r = -1 + (number of the :data:`TIERS` bands d lies in) / 3, in
            [-1, 0]: sparse at every precision level at once (0.1, 0.05 and 0.028 rad), so a
            policy that already reaches 0.1 rad keeps a signal to get and stay closer.
            ``success_threshold`` still defines success.
            ``"sparse_bonus"``: the sparse reward at ``success_threshold``, minus
            :data:`PRECISION_BONUS`, plus :data:`PRECISION_BONUS` x (the share of the :data:`TIERS`
            bands below the threshold that d lies in), in [-1.5, 0]: full pay (1) for reaching the
            threshold, as ``sparse``, and a smaller one for getting closer (at 0.1 rad: -1.5
            outside, -0.5 within 0.1, -0.25 within 0.05, 0 within 0.028 rad). Where ``tiered``
            pays a third for the 0.1 rad band, a policy trained with it gave up the long rotations
            for precision on the short ones (session 19); this one keeps the sparse reward's
            incentive to reach the threshold at all. Non-positive, like every HER reward here: the
            first definition (revision 32240ac, up to +0.5) let relabelled transitions pay and the
            critic's Q drifted upward until the policy collapsed (``runs/cmp_relquat_bonus_ws``).
        success_threshold: success when the angular distance d < this (rad).
        distance: ``"upstream"`` (sign-sensitive, as ``HandManipulateBlockRotateZ-v1`` tests
            success) or ``"paper"`` (sign-invariant); see :func:`goal_distance`.
    """

    reward_type: str = "paper"
    success_threshold: float = PAPER_SUCCESS_THRESHOLD
    distance: str = "upstream"

    def __post_init__(self) -> None:
        if self.reward_type not in REWARD_TYPES:
            raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {self.reward_type!r}")
        if not 0.0 < self.success_threshold < np.pi:
            raise ValueError(f"success_threshold must be in (0, pi) rad, got {self.success_threshold}")
        if self.distance not in DISTANCES:
            raise ValueError(f"distance must be one of {DISTANCES}, got {self.distance!r}")

    @property
    def reward_range(self) -> tuple[float, float]:
        """(min, max) of one step's reward, for target-Q clipping."""
        if self.reward_type == "paper":
            return (-np.pi if self.distance == "paper" else -2.0 * np.pi, 1.0)
        if self.reward_type == "sparse_bonus" and self.bonus_tiers:
            return (-1.0 - PRECISION_BONUS, 0.0)
        return (-1.0, 0.0)

    @property
    def bonus_tiers(self) -> tuple[float, ...]:
        """The :data:`TIERS` bands (rad) below the success threshold (``sparse_bonus`` pays for them)."""
        return tuple(t for t in TIERS if t < self.success_threshold)


def goal_distance(achieved_goal: np.ndarray, desired_goal: np.ndarray, distance: str = "upstream") -> np.ndarray:
    """Angular distance (rad) between (..., 7) goals [pos 3, quat (w, x, y, z) 4]; position ignored.

    ``distance="upstream"``: Gymnasium-Robotics' sign-sensitive ``d_rot`` in [0, 2*pi]
    (:func:`bihap_sim.rotations.signed_rotation_distance`), the standard task's success test;
    ``"paper"``: the sign-invariant angle in [0, pi] (:func:`bihap_sim.rotations.angular_distance`).
    """
    a = np.asarray(achieved_goal, dtype=np.float64)
    b = np.asarray(desired_goal, dtype=np.float64)
    if distance == "upstream":
        return signed_rotation_distance(a[..., 3:7], b[..., 3:7])
    if distance == "paper":
        return angular_distance(a[..., 3:7], b[..., 3:7])
    raise ValueError(f"distance must be one of {DISTANCES}, got {distance!r}")


def is_success(achieved_goal: np.ndarray, desired_goal: np.ndarray, threshold: float,
               distance: str = "upstream") -> np.ndarray:
    """1.0 where the angular distance is below ``threshold`` (rad), else 0.0 (batch-ready)."""
    return (goal_distance(achieved_goal, desired_goal, distance) < threshold).astype(np.float64)


def compute_reward(
    achieved_goal: np.ndarray, desired_goal: np.ndarray, spec: RewardSpec = RewardSpec()
) -> np.ndarray:
    """Reward for (..., 7) goal arrays under ``spec`` (see :class:`RewardSpec`)."""
    d = goal_distance(achieved_goal, desired_goal, spec.distance)
    if spec.reward_type == "tiered":
        return sum((d < t).astype(np.float64) for t in TIERS) / len(TIERS) - 1.0
    success = (d < spec.success_threshold).astype(np.float64)
    if spec.reward_type == "paper":
        return -d + success
    if spec.reward_type == "sparse_bonus" and spec.bonus_tiers:
        bonus = sum((d < t).astype(np.float64) for t in spec.bonus_tiers) / len(spec.bonus_tiers)
        return success - 1.0 - PRECISION_BONUS * (1.0 - bonus)
    return success - 1.0
