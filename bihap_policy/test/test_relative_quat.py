"""The goal-relative quaternion input (``TrainConfig.relative_quat``): its algebra, its place in the
policy input, and its round trip through a training checkpoint and the inference policy."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium_robotics.utils import rotations

from bihap_policy.agent import DDPGAgent
from bihap_policy.config import TrainConfig
from bihap_policy.features import INPUT_SIZE, InputPipeline, relative_quat
from bihap_policy.policy import Policy
from bihap_policy.train import main as train_main

TINY = ["n_envs=1", "episode_steps=20", "warmup_episodes=2", "eval_every_episodes=4", "eval_episodes=1",
        "batch_size=32", "hidden=[32,32,32]", "buffer_episodes=50", "checkpoint_minutes=100"]


def _z_quat(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def _inputs(cube_q: np.ndarray, goal_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs = np.zeros(61)
    obs[57:61] = cube_q
    return obs, np.r_[np.zeros(3), goal_q]


def test_relative_quat_is_upstreams_quaternion_difference() -> None:
    rng = np.random.default_rng(0)
    qc = rng.normal(size=(200, 4))
    qg = rng.normal(size=(200, 4))
    qc /= np.linalg.norm(qc, axis=1, keepdims=True)
    qg /= np.linalg.norm(qg, axis=1, keepdims=True)
    obs, goal = np.zeros((200, 61)), np.zeros((200, 7))
    obs[:, 57:61], goal[:, 3:7] = qc, qg
    rel = relative_quat(obs, goal)
    expected = rotations.quat_mul(qg, rotations.quat_conjugate(qc))
    np.testing.assert_allclose(rel, expected, atol=1e-12)
    # its w gives Gymnasium-Robotics' sign-sensitive rotation distance
    upstream = 2 * np.arccos(np.clip(rotations.quat_mul(qc, rotations.quat_conjugate(qg))[:, 0], -1, 1))
    np.testing.assert_allclose(2 * np.arccos(np.clip(rel[:, 0], -1, 1)), upstream, atol=1e-9)


@pytest.mark.parametrize("cube, goal", [(0.3, 1.2), (2.5, -2.8), (-3.0, 3.0), (1.0, 1.0)])
def test_relative_quat_says_which_way_and_how_far_about_z(cube: float, goal: float) -> None:
    """Cube and goal as the upstream reset makes them (angles in [-pi, pi], w >= 0): the signed
    rotation still to make is goal - cube, up to 2*pi, and the feature carries it exactly."""
    rel = relative_quat(*_inputs(_z_quat(cube), _z_quat(goal)))
    assert rel[1] == pytest.approx(0.0, abs=1e-12) and rel[2] == pytest.approx(0.0, abs=1e-12)
    assert 2 * np.arctan2(rel[3], rel[0]) == pytest.approx(goal - cube, abs=1e-9)


def test_pipeline_appends_the_feature_only_when_asked() -> None:
    obs, goal = _inputs(_z_quat(0.5), _z_quat(-2.0))
    plain = InputPipeline()
    rel = InputPipeline(relative_quat=True)
    assert plain.size == INPUT_SIZE and plain(obs, goal).shape == (INPUT_SIZE,)
    x = rel(obs, goal)
    assert rel.size == INPUT_SIZE + 4 and x.shape == (rel.size,)
    np.testing.assert_array_equal(x[:INPUT_SIZE], plain(obs, goal))
    np.testing.assert_allclose(x[INPUT_SIZE:], relative_quat(obs, goal), atol=1e-7)
    # the flag travels with the normaliser state; states from before it load without it
    fresh = InputPipeline()
    fresh.load_state_dict(rel.state_dict())
    assert fresh.relative_quat and fresh.size == INPUT_SIZE + 4
    legacy = rel.state_dict()
    del legacy["relative_quat"]
    fresh.load_state_dict(legacy)
    assert not fresh.relative_quat


def test_agent_refuses_a_checkpoint_with_the_other_inputs() -> None:
    cfg = TrainConfig(hidden=(16, 16, 16))
    plain = DDPGAgent(cfg, (-100.0, 0.0))
    rel = DDPGAgent(TrainConfig(hidden=(16, 16, 16), relative_quat=True), (-100.0, 0.0))
    assert rel.actor.net[0].in_features == INPUT_SIZE + 4
    with pytest.raises(ValueError, match="relative_quat"):
        plain.load_state_dict(rel.state_dict())


def test_a_relative_quat_run_trains_resumes_and_loads_as_a_policy(tmp_path) -> None:
    run = tmp_path / "run"
    assert train_main(["--run-dir", str(run), "--total-steps", "100", "--quiet", "--set", *TINY,
                       "relative_quat=true"]) == 0
    assert train_main(["--run-dir", str(run), "--total-steps", "140", "--quiet"]) == 0
    saved = torch.load(run / "last.pt", weights_only=False)
    assert saved["config"]["relative_quat"] is True and saved["agent"]["inputs"]["relative_quat"] is True
    pol = Policy.load(run / "last.pt")
    assert pol.inputs.relative_quat and pol.actor.net[0].in_features == INPUT_SIZE + 4
    # the feature reaches the network: cutting its four input columns changes the action
    obs, goal = _inputs(_z_quat(0.0), _z_quat(2.0))
    a = pol.act(obs, goal)
    with torch.no_grad():
        pol.actor.net[0].weight[:, INPUT_SIZE:] = 0.0
    assert a.shape == (20,) and not np.allclose(a, pol.act(obs, goal), atol=1e-6)
