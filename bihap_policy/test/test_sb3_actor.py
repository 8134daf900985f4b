"""bihap_policy.sb3_actor: a train_sb3.py model (TQC, TD3, TQC with the goal-relative input) loads
as a Policy with torch alone and acts as ``model.predict(deterministic=True)`` does; it ships as a
policy file that loads back to the same actions; files it cannot read are refused clearly."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from bihap_policy.policy import Policy, PolicyLoadError
from bihap_policy.sb3_actor import SB3_ACTOR_FORMAT, SB3ActorError, actor_from_state_dict, read_sb3_zip

TINY = ["learning_starts=100", "batch_size=16", "buffer_size=2000", "net_arch=[16,16]"]


@pytest.fixture(scope="module")
def models(load_script, tmp_path_factory) -> dict:
    """Three tiny runs of train_sb3.py (200 env steps each): {name: run dir}."""
    sb3 = load_script("train_sb3")
    runs = {}
    for name, algo, extra in (("tqc", "tqc", ["n_quantiles=5"]), ("td3", "td3", []),
                              ("tqc_rel", "tqc", ["n_quantiles=5", "relative_quat=true"])):
        run = tmp_path_factory.mktemp(name)
        assert sb3.main(["--run-dir", str(run), "--algo", algo, "--total-steps", "200", "--eval-every-steps",
                         "1000", "--eval-episodes", "1", "--seed", "5", "--quiet", "--set", *TINY, *extra]) == 0
        runs[name] = run
    return runs


def _inputs(n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    obs, goal = rng.normal(size=(n, 61)), rng.normal(size=(n, 7))
    for q in (obs[:, 57:61], goal[:, 3:7]):
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    return obs, goal


@pytest.mark.parametrize("name", ["tqc", "td3", "tqc_rel"])
def test_exported_actor_acts_as_the_library_model(models, load_script, name) -> None:
    run = models[name]
    model, t = load_script("eval_sb3").load_model(run / "last.zip")
    obs, goal = _inputs()
    want = t.policy_fn(model)(obs, goal)
    policy = Policy.load(run / "last.zip")
    got = policy.act(obs, goal)
    assert got.shape == (32, 20)
    assert np.abs(want).max() > 1e-3  # a non-trivial actor, so equality says something
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(policy.act(obs[0], goal[0]), want[0], atol=1e-5)
    assert policy.metadata["algo"] == name[:3] and policy.metadata["env_steps"] == 200
    assert policy.metadata["config"]["relative_quat"] == (name == "tqc_rel")
    assert policy.metadata["config"]["hidden"] == [16, 16]


def test_a_library_model_ships_as_a_policy_file(models, tmp_path) -> None:
    from bihap_policy.ship import ship

    run = models["tqc_rel"]
    out = tmp_path / "policy.pt"
    meta = ship(run / "last.zip", episodes=2, seed=7_000_000, out=out, note="test")
    assert torch.load(out, weights_only=False)["format"] == SB3_ACTOR_FORMAT
    assert meta["algorithm"].startswith("sb3-contrib TQC") and "goal-relative" in meta["algorithm"]
    assert meta["env_steps"] == 200 and meta["train_config"]["algo"] == "tqc"
    assert meta["evaluation"]["standard_rotate_z"]["episodes"] == 2
    obs, goal = _inputs()
    np.testing.assert_allclose(Policy.load(out).act(obs, goal), Policy.load(run / "last.zip").act(obs, goal),
                               atol=1e-7)


def test_unreadable_models_are_refused_with_the_reason(models, tmp_path) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyLoadError, match="not a readable SB3 model zip"):
        Policy.load(bad)
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("data", "{}")
    with pytest.raises(PolicyLoadError, match="policy.pth"):
        Policy.load(empty)
    # a model whose saved policy_kwargs name another features extractor
    src = models["tqc"] / "last.zip"
    other = tmp_path / "other.zip"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(other, "w") as zout:
        for item in zin.namelist():
            blob = zin.read(item)
            if item == "data":
                d = json.loads(blob)
                d["policy_kwargs"]["features_extractor_class"] = {"__module__": "somewhere.else"}
                blob = json.dumps(d).encode()
            zout.writestr(item, blob)
    with pytest.raises(SB3ActorError, match="unsupported features extractor"):
        read_sb3_zip(other)
    with pytest.raises(SB3ActorError, match="no SB3 actor"):
        actor_from_state_dict({"critic.qf0.0.weight": torch.zeros(2, 2)})
