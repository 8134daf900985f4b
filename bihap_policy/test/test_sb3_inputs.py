"""bihap_policy.sb3_inputs: the library learner's goal-relative quaternion equals our trainer's
(features.relative_quat), follows a relabelled goal, and a tiny TQC run with it trains, saves and
is measured by eval_sb3 (the extractor comes back with the model)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from gymnasium import spaces

from bihap_policy.features import relative_quat
from bihap_policy.sb3_inputs import GoalRelativeExtractor, relative_quat_torch


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _space() -> spaces.Dict:
    box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
    return spaces.Dict({"observation": box(61), "achieved_goal": box(7), "desired_goal": box(7)})


def test_torch_product_equals_the_trainers_feature() -> None:
    rng = np.random.default_rng(0)
    obs, goal = rng.normal(size=(64, 61)), rng.normal(size=(64, 7))
    obs[:, 57:61], goal[:, 3:7] = _unit(rng, 64), _unit(rng, 64)
    got = relative_quat_torch(torch.as_tensor(obs[:, 57:61]), torch.as_tensor(goal[:, 3:7])).numpy()
    np.testing.assert_allclose(got, relative_quat(obs, goal), atol=1e-12)


def test_extractor_appends_the_feature_of_the_goal_it_is_given() -> None:
    ext = GoalRelativeExtractor(_space())
    assert ext.features_dim == 79
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(8, 61))
    obs[:, 57:61] = _unit(rng, 8)
    goals = [rng.normal(size=(8, 7)) for _ in range(2)]
    for g in goals:
        g[:, 3:7] = _unit(rng, 8)
    outs = []
    for g in goals:  # the same observation with another (relabelled) goal
        batch = {"observation": torch.as_tensor(obs), "achieved_goal": torch.as_tensor(obs[:, 54:61]),
                 "desired_goal": torch.as_tensor(g)}
        out = ext(batch).numpy()
        np.testing.assert_allclose(out[:, :75], np.concatenate([obs[:, 54:61], g, obs], axis=1))
        np.testing.assert_allclose(out[:, 75:], relative_quat(obs, g), atol=1e-12)
        outs.append(out[:, 75:])
    assert not np.allclose(outs[0], outs[1])


def test_extractor_refuses_another_space() -> None:
    with pytest.raises(ValueError, match="upstream RotateZ"):
        GoalRelativeExtractor(spaces.Dict({"observation": spaces.Box(-1, 1, (10,))}))


def test_a_tiny_tqc_run_with_the_feature_trains_and_is_measured(load_script, tmp_path, capsys) -> None:
    sb3, ev = load_script("train_sb3"), load_script("eval_sb3")
    run = tmp_path / "tqc_rel"
    assert sb3.main(["--run-dir", str(run), "--algo", "tqc", "--total-steps", "200", "--eval-every-steps", "1000",
                     "--eval-episodes", "2", "--seed", "3", "--quiet", "--set", "learning_starts=100", "batch_size=16",
                     "buffer_size=2000", "net_arch=[16,16]", "n_quantiles=5", "relative_quat=true"]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["hyperparameters"]["relative_quat"] is True
    assert cfg["learner"].endswith("+ goal-relative quaternion")
    capsys.readouterr()
    model, _ = ev.load_model(run / "last.zip")
    assert isinstance(model.actor.features_extractor, GoalRelativeExtractor)
    assert model.actor.latent_pi[0].in_features == 79
    assert ev.main(["--model", str(run / "last.zip"), "--episodes", "2", "--envs", "2", "--seed", "9000000",
                    "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 2
