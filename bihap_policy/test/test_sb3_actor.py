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
def test_exported_actor_acts_as_the_library_model(models, load_script, name, tmp_path) -> None:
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
    renamed = tmp_path / "model.bin"  # an SB3 archive under another name is still recognised
    renamed.write_bytes((run / "last.zip").read_bytes())
    np.testing.assert_allclose(Policy.load(renamed).act(obs, goal), got, atol=0)
    assert policy.metadata["algo"] == name[:3] and policy.metadata["env_steps"] == 200
    assert policy.metadata["config"]["relative_quat"] == (name == "tqc_rel")
    assert policy.metadata["config"]["hidden"] == [16, 16]


def test_a_library_model_ships_as_a_policy_file(models, tmp_path) -> None:
    from bihap_policy.ship import ship

    run = models["tqc_rel"]
    out = tmp_path / "policy.pt"
    meta = ship(run / "last.zip", episodes=2, seed=7_000_000, out=out, note="test")
    assert torch.load(out, weights_only=False)["format"] == SB3_ACTOR_FORMAT
    assert meta["algorithm"] == "sb3-contrib TQC + HerReplayBuffer + goal-relative quaternion"
    state = json.loads((run / "state.json").read_text())
    assert (meta["env_steps"], meta["episodes"], meta["training_wall_time_s"]) == (
        200, state["episodes"], round(state["wall_time_s"], 1))
    assert meta["train_config"]["algo"] == "tqc"
    assert meta["evaluation"]["standard_rotate_z"]["episodes"] == 2
    obs, goal = _inputs()
    np.testing.assert_allclose(Policy.load(out).act(obs, goal), Policy.load(run / "last.zip").act(obs, goal),
                               atol=1e-7)
    # the model alone, or beside another run's config: refused
    lone = tmp_path / "lone"
    lone.mkdir()
    (lone / "m.zip").write_bytes((run / "last.zip").read_bytes())
    with pytest.raises(ValueError, match="no config.json"):
        ship(lone / "m.zip", episodes=2, out=tmp_path / "x.pt")
    (lone / "config.json").write_text((models["td3"] / "config.json").read_text())
    with pytest.raises(ValueError, match="describes td3"):
        ship(lone / "m.zip", episodes=2, out=tmp_path / "x.pt")


def test_select_scores_library_models_beside_ours(models, tmp_path) -> None:
    from bihap_policy.ship import select

    result = select([models["tqc"] / "last.zip", models["td3"] / "last.zip"], episodes=2)
    assert [c["env_steps"] for c in result["candidates"]] == [200, 200]
    assert result["winner"]["checkpoint"] in {str(models["tqc"] / "last.zip"), str(models["td3"] / "last.zip")}


def test_select_in_worker_processes_scores_as_one_process(models) -> None:
    from bihap_policy.ship import select

    paths = [models["tqc"] / "last.zip", models["td3"] / "last.zip", models["tqc_rel"] / "last.zip"]
    one, two = (select(paths, episodes=2, workers=w) for w in (1, 2))
    assert [c["checkpoint"] for c in two["candidates"]] == [str(p) for p in paths]  # the order given
    # as JSON, so that a NaN hold fraction (no episode reached 0.05 rad) compares equal to itself
    assert json.dumps([c["scores"] for c in two["candidates"]]) == json.dumps([c["scores"] for c in one["candidates"]])
    assert two["winner"] == one["winner"]


def test_select_refuses_a_missing_candidate_before_evaluating_any(models, tmp_path, capsys) -> None:
    from bihap_policy.cli import main
    from bihap_policy.ship import select

    with pytest.raises(FileNotFoundError, match="gone.zip"):
        select([models["tqc"] / "last.zip", tmp_path / "gone.zip"], episodes=2)
    assert main(["select", "--candidates", str(tmp_path / "gone.zip"), "--out", str(tmp_path / "s.json")]) == 2
    assert "not found" in capsys.readouterr().err and not (tmp_path / "s.json").exists()
    with pytest.raises(ValueError, match="workers"):
        select([models["tqc"] / "last.zip"], episodes=2, workers=0)


def _rewrite(src, dst, *, data=None, policy=None) -> None:
    """Copy the zip ``src`` to ``dst`` with its ``data`` JSON edited by ``data(d)`` or ``policy.pth``
    replaced by the bytes ``policy``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            blob = zin.read(item)
            if item == "data" and data is not None:
                d = json.loads(blob)
                data(d)
                blob = json.dumps(d).encode()
            if item == "policy.pth" and policy is not None:
                blob = policy
            zout.writestr(item, blob)


def test_unreadable_or_unsupported_models_are_refused_with_the_reason(models, tmp_path) -> None:
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyLoadError, match="not a readable SB3 model zip"):
        Policy.load(bad)
    empty = tmp_path / "empty.zip"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("data", "{}")
    with pytest.raises(PolicyLoadError, match="policy.pth"):
        Policy.load(empty)
    src = models["tqc"] / "last.zip"
    cases = [
        (dict(policy=b"garbage"), "not a readable SB3 model zip"),
        (dict(data=lambda d: d["policy_kwargs"].update(features_extractor_class="<class 'somewhere.Else'>")),
         "unsupported features extractor"),
        (dict(data=lambda d: d["policy_kwargs"].update(
            activation_fn="<class 'torch.nn.modules.activation.LeakyReLU'>")), "only ReLU actors"),
        (dict(data=lambda d: d.update(use_sde=True)), "gSDE"),
        (dict(data=lambda d: d["action_space"].update(low=str(-2 * np.ones(20)))), r"not \[-1, 1\]\^20"),
        (dict(data=lambda d: d["policy_class"].update(__module__="stable_baselines3.td3.policies")),
         "'td3' with a squashed-gaussian actor"),
    ]
    for i, (edit, message) in enumerate(cases):
        path = tmp_path / f"edited{i}.zip"
        _rewrite(src, path, **edit)
        with pytest.raises(PolicyLoadError, match=message):
            Policy.load(path)
    # the default extractor named explicitly is the default
    _rewrite(src, tmp_path / "named.zip", data=lambda d: d["policy_kwargs"].update(
        features_extractor_class="<class 'stable_baselines3.common.torch_layers.CombinedExtractor'>"))
    assert read_sb3_zip(tmp_path / "named.zip")[1]["relative_quat"] is False
    with pytest.raises(SB3ActorError, match="no SB3 actor"):
        actor_from_state_dict({"critic.qf0.0.weight": torch.zeros(2, 2)})
    with pytest.raises(SB3ActorError, match="gSDE"):
        actor_from_state_dict({"actor.latent_pi.0.weight": torch.zeros(2, 2), "actor.mu.0.weight": torch.zeros(2, 2),
                               "actor.log_std": torch.zeros(2, 2)})
