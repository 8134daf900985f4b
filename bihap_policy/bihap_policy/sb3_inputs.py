"""The goal-relative quaternion as an input of the library learners (``scripts/train_sb3.py``).

:class:`GoalRelativeExtractor` is a Stable-Baselines3 features extractor for the upstream task's
dict observations: SB3's ``CombinedExtractor`` output (``achieved_goal`` 7, ``desired_goal`` 7,
``observation`` 61, flattened in that key order) followed by ``q_g * conj(q_c)`` (4 values, wxyz),
the feature our trainer adds with ``relative_quat=true`` (:func:`bihap_policy.features.relative_quat`).
It is computed inside the network from the batch's ``desired_goal``, never stored in the
observation: HER relabels ``desired_goal`` when it samples a transition, and a feature written
into the observation at collection time would still describe the original goal.

Imports torch and stable-baselines3; only the library learner's scripts import this module.
"""
from __future__ import annotations

import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from bihap_policy.features import GOAL_SIZE, OBS_QUAT, OBS_SIZE, RELATIVE_SIZE, quat_mul_conj_parts
from bihap_policy.sb3_actor import KEYS

#: The cube's quaternion in the upstream observation (wxyz), and the goal's in a 7-value goal.
GOAL_QUAT = slice(3, 7)


def relative_quat_torch(q_c: th.Tensor, q_g: th.Tensor) -> th.Tensor:
    """``q_g * conj(q_c)`` of (..., 4) wxyz quaternion tensors (signs kept), (..., 4).

    :func:`bihap_policy.features.relative_quat`'s product on torch tensors: its w is
    ``cos(d / 2)`` with ``d`` Gymnasium-Robotics' rotation distance (rad).
    """
    return th.stack(quat_mul_conj_parts(q_g, q_c), dim=-1)


class GoalRelativeExtractor(BaseFeaturesExtractor):
    """Flattened dict observation (75 values) + the goal-relative quaternion (4): 79 features.

    Args:
        observation_space: the upstream task's ``Dict`` space (``observation`` (61,),
            ``achieved_goal`` (7,), ``desired_goal`` (7,)); other shapes are refused.
    """

    def __init__(self, observation_space: spaces.Dict) -> None:
        expected = {"observation": (OBS_SIZE,), "achieved_goal": (GOAL_SIZE,), "desired_goal": (GOAL_SIZE,)}
        got = {k: tuple(s.shape) for k, s in getattr(observation_space, "spaces", {}).items()}
        if got != expected:
            raise ValueError(f"GoalRelativeExtractor needs the upstream RotateZ dict space {expected}, got {got}")
        super().__init__(observation_space, features_dim=OBS_SIZE + 2 * GOAL_SIZE + RELATIVE_SIZE)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        obs, goal = observations["observation"], observations["desired_goal"]
        rel = relative_quat_torch(obs[..., OBS_QUAT], goal[..., GOAL_QUAT])
        return th.cat([*(th.flatten(observations[k], start_dim=1) for k in KEYS), rel], dim=1)
