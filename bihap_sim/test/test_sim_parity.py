"""Task parity: ``BiHap/RotateZ-v0`` (uniform goals, sparse 0.1 rad, upstream distance) *is*
Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1``: same reset, goal, dynamics, reward and
success test, bit for bit, for the same seeds and actions."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import bihap_sim  # noqa: F401  (registers BiHap/RotateZ-v0)
from bihap_sim.reward import RewardSpec, compute_reward, goal_distance
from bihap_sim.rotations import quat_from_yaw

gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
gym.register_envs(gymnasium_robotics)


def _pair():
    upstream = gym.make("HandManipulateBlockRotateZ-v1")
    ours = gym.make("BiHap/RotateZ-v0", goal_mode="uniform", reward_type="sparse", success_threshold=0.1,
                    distance="upstream")
    return upstream, ours


def _assert_same(a: dict, b: dict) -> None:
    for key in ("observation", "achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_same_seeds_and_actions_give_the_same_episodes_bit_for_bit() -> None:
    upstream, ours = _pair()
    rng = np.random.default_rng(5)
    n_success = 0
    for seed in (11, None, 12):  # None: the next reset continues both generators
        ou, _ = upstream.reset(seed=seed)
        oo, _ = ours.reset(seed=seed)
        _assert_same(ou, oo)
        goal0 = oo["desired_goal"].copy()
        # small actions keep the cube on the palm long enough to matter
        for _ in range(40):
            a = np.clip(0.3 * rng.standard_normal(20), -1, 1)
            ou, ru, tu, _, iu = upstream.step(a)
            oo, ro, to, _, io = ours.step(a)
            _assert_same(ou, oo)
            assert ru == ro and tu == to and iu["is_success"] == io["is_success"]
            n_success += int(io["is_success"])
        # the goal (position part included) is fixed for the episode, as upstream
        np.testing.assert_array_equal(oo["desired_goal"], goal0)
    upstream.close()
    ours.close()


def test_upstream_distance_is_sign_sensitive_like_gymnasium_robotics() -> None:
    upstream, _ = _pair()
    env = upstream.unwrapped
    goal = np.concatenate([[1.0, 0.9, 0.2], quat_from_yaw(3.1)])
    for yaw in (3.05, 3.1 + 2 * np.pi - 0.02, -3.0, 0.5):  # w > 0, w < 0 (same rotation), ...
        ag = np.concatenate([[1.0, 0.9, 0.2], quat_from_yaw(yaw)])
        _, d_rot = env._goal_distance(ag, goal)
        assert goal_distance(ag, goal, "upstream") == pytest.approx(d_rot, abs=1e-12)
        assert compute_reward(ag, goal, RewardSpec("sparse", 0.1, "upstream")) == env.compute_reward(ag, goal, {})
    # the same rotation with the other quaternion sign: 2*pi - 0.02 upstream, 0.02 for the paper
    ag = np.concatenate([[1.0, 0.9, 0.2], quat_from_yaw(3.1 + 2 * np.pi - 0.02)])
    assert goal_distance(ag, goal, "upstream") == pytest.approx(2 * np.pi - 0.02, abs=1e-9)
    assert goal_distance(ag, goal, "paper") == pytest.approx(0.02, abs=1e-9)
    upstream.close()
