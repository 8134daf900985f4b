"""Unit tests of the rclpy-free simulation core and the Gymnasium environment."""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import bihap_sim
from bihap_sim.goals import GoalSchedule, sample_schedule
from bihap_sim.hand_sim import CONTROL_DT, HandSim
from bihap_sim.reward import RewardSpec, compute_reward, goal_distance
from bihap_sim.rotations import angular_distance, quat_from_yaw, unwrap_to, wrap_angle, yaw_from_quat


@pytest.fixture(scope="module")
def sim() -> HandSim:
    s = HandSim()
    yield s
    s.close()


def _actions(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 20))


def test_same_seed_same_commands_bit_identical(sim: HandSim) -> None:
    runs = []
    for _ in range(2):
        sim.reset(seed=42, goal_yaw=0.3)
        runs.append(np.stack([sim.step(a).observation for a in _actions(7, 30)]))
    assert np.array_equal(runs[0], runs[1])


def test_different_seed_differs(sim: HandSim) -> None:
    a = sim.reset(seed=1).observation
    b = sim.reset(seed=2).observation
    assert not np.array_equal(a, b)


def test_initial_yaw_is_honoured(sim: HandSim) -> None:
    st = sim.reset(seed=3, initial_yaw=1.0)
    assert abs(st.object_yaw - 1.0) < 0.2  # the cube settles (turns ~0.1 rad) in 10 zero-action steps
    assert st.step == 0 and not st.dropped


def test_observation_matches_gymnasium_robotics_layout(sim: HandSim) -> None:
    """Our 61 values are Gymnasium-Robotics' observation for the same MuJoCo state."""
    st = sim.reset(seed=5)
    gym_obs = sim._env._get_obs()["observation"]
    assert np.array_equal(st.observation, gym_obs)
    assert st.observation.shape == (61,)


def test_step_rejects_bad_actions(sim: HandSim) -> None:
    sim.reset(seed=0)
    with pytest.raises(ValueError):
        sim.step(np.zeros(19))
    with pytest.raises(ValueError):
        sim.step(np.full(20, np.nan))
    with pytest.raises(ValueError):
        sim.set_goal_yaw(float("inf"))


def test_goal_quaternion_follows_yaw(sim: HandSim) -> None:
    sim.reset(seed=0)
    sim.set_goal_yaw(0.7)
    st = sim.state()
    assert math.isclose(yaw_from_quat(st.goal[3:]), 0.7, abs_tol=1e-12)
    assert st.goal_yaw == 0.7


def test_an_operator_goal_across_pi_is_the_short_way(sim: HandSim) -> None:
    """``near_object``: a target just past yaw pi keeps the cube's quaternion sign, so upstream's
    sign-sensitive distance is the 0.25 rad turn, not 2 pi - 0.25; elsewhere the goal is upstream's."""
    sim.reset(seed=0, initial_yaw=3.0)
    cube = sim.state().observation[54:61]  # achieved goal: position + quaternion (w, x, y, z)
    sim.set_goal_yaw(3.25)  # upstream's goal (w >= 0)
    upstream = sim.state().goal.copy()
    sim.set_goal_yaw(3.25, near_object=True)
    near = sim.state().goal.copy()
    np.testing.assert_array_equal(near[:3], upstream[:3])
    np.testing.assert_allclose(near[3:], -upstream[3:], atol=0)  # the same orientation, the other sign
    turn = abs(wrap_angle(3.25 - sim.state().object_yaw))
    assert float(goal_distance(cube, upstream)) > 2 * math.pi - turn - 0.05
    assert math.isclose(float(goal_distance(cube, near)), turn, abs_tol=0.05)
    sim.set_goal_yaw(2.8, near_object=True)  # on the cube's side already: upstream's goal, bit for bit
    same = sim.state().goal.copy()
    sim.set_goal_yaw(2.8)
    np.testing.assert_array_equal(same, sim.state().goal)


def test_a_moving_env_goal_stays_on_the_cubes_side_of_pi() -> None:
    """A sine goal about yaw 3.0 rad (crossing pi every period) never asks for the long way round:
    the goal quaternion's dot with the cube's stays >= 0 at every step; a constant goal is upstream's."""
    env = gym.make(bihap_sim.ENV_ID, goal_mode="sine", max_episode_steps=40).unwrapped
    try:
        sched = GoalSchedule("sine", 3.0, 0.5, 0.3)
        obs, _ = env.reset(seed=3, options={"initial_yaw": 3.0, "schedule": sched})
        crossed = False
        for k in range(40):
            cube, goal = obs["achieved_goal"][3:], obs["desired_goal"][3:]
            assert float(np.dot(cube, goal)) >= 0.0, k
            crossed |= sched.yaw(k) > math.pi
            obs, *_ = env.step(np.zeros(20))
        assert crossed  # the schedule did cross +pi, where upstream's goal flips its sign
        obs, _ = env.reset(seed=3, options={"initial_yaw": 3.0, "schedule": GoalSchedule("constant", 3.4)})
        assert obs["desired_goal"][3] >= 0.0  # upstream's w >= 0 for a constant goal
    finally:
        env.close()


def test_make_goal_near_picks_the_nearer_sign() -> None:
    from bihap_sim.hand_sim import make_goal

    p = np.array([1.0, 0.9, 0.2])
    for yaw, cube_yaw in ((3.25, 3.0), (-3.2, -3.0), (0.3, 0.1), (3.0, 3.0)):
        cube = quat_from_yaw(cube_yaw)
        for c in (cube, -cube):  # either sign of the cube's quaternion
            g = make_goal(p, yaw, near=c)
            assert float(np.dot(g[3:], c)) >= 0.0
            assert math.isclose(abs(float(np.dot(g[3:], make_goal(p, yaw)[3:]))), 1.0, abs_tol=1e-12)
    np.testing.assert_array_equal(make_goal(p, 3.25)[3:7] * -1, make_goal(p, 3.25, near=quat_from_yaw(3.0))[3:7])


def test_yaw_unwrapping() -> None:
    assert math.isclose(unwrap_to(3.1, -3.1), 2 * math.pi - 3.1, abs_tol=1e-12)
    assert -math.pi <= wrap_angle(7.0) < math.pi


def test_angular_distance_sign_invariant() -> None:
    q = quat_from_yaw(0.4)
    assert math.isclose(float(angular_distance(q, -q)), 0.0, abs_tol=1e-6)
    # 190 deg vs -170 deg is the same orientation (the env's own d_rot says 2*pi)
    a, b = quat_from_yaw(math.radians(190)), quat_from_yaw(math.radians(-170))
    assert float(angular_distance(a, b)) < 1e-6
    assert math.isclose(float(angular_distance(quat_from_yaw(0.0), quat_from_yaw(0.3))), 0.3, abs_tol=1e-9)


def test_paper_reward_values() -> None:
    g = np.zeros((3, 7))
    g[:, 3:] = quat_from_yaw(0.0)
    a = np.zeros((3, 7))
    for i, yaw in enumerate([0.0, 0.04, 0.5]):
        a[i, 3:] = quat_from_yaw(yaw)
    r = compute_reward(a, g, RewardSpec("paper", 0.05))
    assert np.allclose(r, [1.0, 1.0 - 0.04, -0.5])
    r_sparse = compute_reward(a, g, RewardSpec("sparse", 0.05))
    assert np.array_equal(r_sparse, [0.0, 0.0, -1.0])
    with pytest.raises(ValueError):
        RewardSpec("dense")


def test_env_reward_is_the_shared_function() -> None:
    env = gym.make(bihap_sim.ENV_ID, reward_type="paper")
    obs, _ = env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(20))
    ag = np.stack([obs["achieved_goal"], obs["achieved_goal"]])
    dg = np.stack([obs["desired_goal"], obs["achieved_goal"]])
    batch = env.unwrapped.compute_reward(ag, dg, None)
    assert np.allclose(batch, compute_reward(ag, dg, env.unwrapped.reward_spec))
    assert batch[1] == 1.0  # achieved == desired: distance 0, bonus 1
    assert math.isclose(r, float(-info["distance"] + (info["distance"] < 0.05)))
    env.close()


def test_env_episode_length_and_moving_goal() -> None:
    env = gym.make(bihap_sim.ENV_ID, goal_mode="sine")
    sched = GoalSchedule("sine", 0.2, 0.5, 0.1)
    obs, _ = env.reset(seed=1, options={"schedule": sched, "initial_yaw": 0.2})
    steps, yaws = 0, []
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(np.zeros(20))
        steps += 1
        yaws.append(info["goal_yaw"])
        done = term or trunc
    assert steps == 100
    assert np.allclose(yaws, [sched.yaw(k) for k in range(1, 101)])
    env.close()


def test_schedules_are_seeded() -> None:
    a = sample_schedule("mixed", np.random.default_rng(3), 0.0)
    b = sample_schedule("mixed", np.random.default_rng(3), 0.0)
    assert a == b
    sq = GoalSchedule("square", 0.0, 0.25, 0.1)
    assert sq.yaw(1) == 0.25 and sq.yaw(40) == -0.25 and sq.yaw(0) == 0.0
    with pytest.raises(ValueError):
        sample_schedule("nope", np.random.default_rng(0), 0.0)


def test_control_period() -> None:
    assert CONTROL_DT == 0.04


def test_goal_distance_matches_env_success() -> None:
    g = np.zeros(7)
    g[3:] = quat_from_yaw(1.0)
    a = np.zeros(7)
    a[3:] = -quat_from_yaw(1.0 + 0.02)  # opposite sign, same orientation + 0.02 rad
    assert math.isclose(float(goal_distance(a, g, "paper")), 0.02, abs_tol=1e-7)
    # the standard task's (upstream) distance is sign-sensitive: the other sign is 2*pi - 0.02 away
    assert math.isclose(float(goal_distance(a, g)), 2 * math.pi - 0.02, abs_tol=1e-7)


def _yaw_offsets(angles: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(achieved, desired) goal arrays: the cube at each yaw (rad), the goal at yaw 0."""
    g = np.zeros((len(angles), 7))
    g[:, 3:] = quat_from_yaw(0.0)
    a = np.zeros_like(g)
    for i, d in enumerate(angles):
        a[i, 3:] = quat_from_yaw(d)
    return a, g


def test_tiered_reward_counts_the_precision_bands() -> None:
    from bihap_sim.reward import TIERS

    a, g = _yaw_offsets((0.2, 0.07, 0.04, 0.01))
    r = compute_reward(a, g, RewardSpec("tiered", 0.05))
    assert np.allclose(r, [-1.0, -2 / 3, -1 / 3, 0.0])
    assert RewardSpec("tiered").reward_range == (-1.0, 0.0) and TIERS == (0.1, 0.05, 0.028)


def test_sparse_bonus_keeps_full_pay_for_the_threshold_and_adds_precision() -> None:
    a, g = _yaw_offsets((0.2, 0.07, 0.04, 0.01))
    spec = RewardSpec("sparse_bonus", 0.1)
    r = compute_reward(a, g, spec)
    assert np.allclose(r, [-1.5, -0.5, -0.25, 0.0]) and r.max() <= 0.0  # never positive (HER relabels)
    assert np.isclose(r[1] - r[0], 1.0)  # reaching the threshold pays what the sparse reward pays
    assert spec.reward_range == (-1.5, 0.0) and spec.bonus_tiers == (0.05, 0.028)
    # at 0.05 rad only the 0.028 band is below the threshold; at 0.02 it is the sparse reward
    assert np.allclose(compute_reward(a, g, RewardSpec("sparse_bonus", 0.05)), [-1.5, -1.5, -0.5, 0.0])
    tight = RewardSpec("sparse_bonus", 0.02)
    assert np.allclose(compute_reward(a, g, tight), compute_reward(a, g, RewardSpec("sparse", 0.02)))
    assert tight.reward_range == (-1.0, 0.0)
