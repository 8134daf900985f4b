"""Trainer smoke tests: a tiny budget trains, checkpoints and resumes with continuing counters."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from bihap_policy.agent import DDPGAgent
from bihap_policy.config import TrainConfig
from bihap_policy.features import INPUT_SIZE, InputPipeline, canonical_goal
from bihap_policy.her import Batch, Episode, HerReplayBuffer
from bihap_policy.policy import Policy, PolicyLoadError
from bihap_policy.train import main as train_main

TINY = ["n_envs=1", "episode_steps=20", "warmup_episodes=2", "eval_every_episodes=4", "eval_episodes=1",
        "batch_size=32", "hidden=[32,32,32]", "buffer_episodes=50", "checkpoint_minutes=100"]


def test_train_then_resume_continues_counters(tmp_path) -> None:
    run = tmp_path / "run"
    assert train_main(["--run-dir", str(run), "--total-steps", "200", "--quiet", "--set", *TINY]) == 0
    first = torch.load(run / "last.pt", weights_only=False)
    assert first["counters"]["env_steps"] >= 200
    assert first["counters"]["updates"] > 0
    assert first["config"]["hidden"] == [32, 32, 32]
    assert train_main(["--run-dir", str(run), "--total-steps", "400", "--quiet"]) == 0
    second = torch.load(run / "last.pt", weights_only=False)
    assert second["counters"]["env_steps"] >= 400
    assert second["counters"]["updates"] > first["counters"]["updates"]
    assert second["counters"]["resumes"] == first["counters"]["resumes"] + 1
    # each start's budget is in sessions.log (what `policy runs` resumes with)
    starts = [json.loads(x) for x in (run / "sessions.log").read_text().splitlines()]
    assert [x["total_steps"] for x in starts] == [200, 400]
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == sorted(steps) and len(rows) >= 2
    # each row's rates are its interval's own averages (since the previous row), across the resume
    prev = {"env_steps": 0, "updates": 0, "wall_time_s": 0.0}
    for r in rows:
        dt = float(r["wall_time_s"]) - float(prev["wall_time_s"])
        if dt <= 0:  # two rows within one rounding step of wall time: no rate
            assert np.isnan(float(r["steps_per_s"]))
            prev = r
            continue
        assert float(r["steps_per_s"]) == pytest.approx((int(r["env_steps"]) - int(prev["env_steps"])) / dt, rel=1e-6)
        assert float(r["updates_per_s"]) == pytest.approx((int(r["updates"]) - int(prev["updates"])) / dt, rel=1e-6)
        prev = r
    # the checkpoint loads as an inference policy
    pol = Policy.load(run / "last.pt")
    a = pol.act(np.zeros(61), np.r_[np.zeros(3), 1.0, 0, 0, 0])
    assert a.shape == (20,) and np.all(np.abs(a) <= 1.0)


def test_her_relabelling_uses_future_achieved_goals() -> None:
    T = 5
    calls = []

    def reward(ag, g):
        calls.append(1)
        return -(np.abs(ag - g).sum(-1) > 1e-9).astype(float)

    buf = HerReplayBuffer(4, T, 61, 7, 20, replay_k=10_000, reward_fn=reward)  # always relabel
    ag = np.arange((T + 1) * 7, dtype=float).reshape(T + 1, 7)
    buf.add(Episode(np.zeros((T + 1, 61)), ag, np.full((T, 7), -1.0), np.zeros((T, 20))))
    b = buf.sample(256, np.random.default_rng(0))
    rows = {tuple(r) for r in b.g}
    assert rows <= {tuple(ag[t].astype(np.float32)) for t in range(1, T + 1)}
    assert (b.r == 0).any()  # relabelled with the next achieved goal: success
    assert calls


def _numbered_episode(T: int) -> Episode:
    """obs[t, 0] = t and ag[t] = (t, t, ...): a sampled transition says its step and its goal's."""
    obs = np.zeros((T + 1, 61))
    obs[:, 0] = np.arange(T + 1)
    ag = np.repeat(np.arange(T + 1, dtype=float)[:, None], 7, axis=1)
    return Episode(obs, ag, np.full((T, 7), -1.0), np.zeros((T, 20)))


def test_next_future_relabels_a_share_with_the_next_achieved_goal() -> None:
    T = 50

    def reward(ag, g):
        return -(np.abs(ag - g).sum(-1) > 1e-9).astype(float)

    everything_next = HerReplayBuffer(2, T, 61, 7, 20, replay_k=10_000, reward_fn=reward, next_share=1.0)
    everything_next.add(_numbered_episode(T))
    b = everything_next.sample(1024, np.random.default_rng(1))
    assert np.array_equal(b.g[:, 0], b.obs[:, 0] + 1) and np.all(b.r == 0.0)  # every one a one-step success

    share = HerReplayBuffer(2, T, 61, 7, 20, replay_k=10_000, reward_fn=reward, next_share=0.25)
    share.add(_numbered_episode(T))
    b = share.sample(4096, np.random.default_rng(2))
    nxt = np.mean(b.g[:, 0] == b.obs[:, 0] + 1)
    # 'future' draws t + 1 itself with probability 1 / (T - t): expected 0.25 + 0.75 H_T / T = 0.318
    expected = 0.25 + 0.75 * np.mean(1.0 / (T - np.arange(T)))
    assert abs(nxt - expected) < 0.04, (nxt, expected)
    assert np.all(b.g[:, 0] > b.obs[:, 0]) and np.all(b.g[:, 0] <= T)  # never a past or present goal
    with pytest.raises(ValueError, match="next_share"):
        HerReplayBuffer(2, T, 61, 7, 20, replay_k=4, reward_fn=reward, next_share=1.5)


def test_plain_future_samples_as_before_next_future_existed() -> None:
    """next_share = 0 draws no extra random numbers: a resumed run keeps its sampling."""
    T = 20
    buf = HerReplayBuffer(3, T, 61, 7, 20, replay_k=4, reward_fn=lambda ag, g: np.zeros(len(g)))
    for _ in range(3):
        buf.add(_numbered_episode(T))
    b = buf.sample(512, np.random.default_rng(7))
    rng = np.random.default_rng(7)  # the sampling of HerReplayBuffer before next_share, written out
    ep, t = rng.integers(0, 3, 512), rng.integers(0, T, 512)
    g = buf.g[ep, t].copy()
    her = rng.uniform(size=512) < buf.future_p
    future = t + 1 + (rng.uniform(size=512) * (T - t)).astype(int)
    g[her] = buf.ag[ep[her], future[her]]
    assert np.array_equal(b.g, g) and np.array_equal(b.obs[:, 0], t)


def test_input_pipeline_canonicalises_quaternions_for_legacy_policies() -> None:
    p = InputPipeline(canonical_quats=True)
    obs = np.zeros(61)
    obs[57:61] = [1.0, 0, 0, 0]
    g = np.r_[np.zeros(3), -1.0, 0, 0, 0]
    assert canonical_goal(g)[3] == 1.0
    x1 = p(obs, g)
    x2 = p(obs, -g)
    assert x1.shape == (INPUT_SIZE,) and np.array_equal(x1, x2)


def test_config_rejects_unknown_fields() -> None:
    with pytest.raises(ValueError):
        TrainConfig().override(["no_such_field=1"])
    assert TrainConfig().override(["batch_size=64"]).batch_size == 64


def test_missing_policy_file_is_clear(tmp_path) -> None:
    with pytest.raises(PolicyLoadError, match="no policy checkpoint"):
        Policy.load(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(PolicyLoadError):
        Policy.load(bad)


def test_resume_with_overrides_is_logged_and_applied(tmp_path) -> None:
    run = tmp_path / "run"
    assert train_main(["--run-dir", str(run), "--total-steps", "100", "--quiet", "--set", *TINY]) == 0
    assert not (run / "overrides.log").exists()
    assert train_main(["--run-dir", str(run), "--total-steps", "200", "--quiet",
                       "--set", "amp_bf16=true", "batch_size=64"]) == 0
    lines = [json.loads(x) for x in (run / "overrides.log").read_text().splitlines()]
    assert len(lines) == 1 and lines[0]["overrides"] == ["amp_bf16=true", "batch_size=64"]
    assert lines[0]["env_steps"] >= 100
    saved = torch.load(run / "last.pt", weights_only=False)
    assert saved["config"]["amp_bf16"] is True and saved["config"]["batch_size"] == 64
    assert json.loads((run / "config.json").read_text())["batch_size"] == 64


def test_bf16_update_matches_float32_update() -> None:
    """One learner step under bfloat16 autocast gives nearly the float32 losses and weights."""
    rng = np.random.default_rng(1)
    n = 256
    batch = Batch(rng.normal(size=(n, 61)).astype(np.float32), rng.normal(size=(n, 7)).astype(np.float32),
                  rng.uniform(-1, 1, (n, 20)).astype(np.float32), -rng.uniform(0, 3, n).astype(np.float32),
                  rng.normal(size=(n, 61)).astype(np.float32))
    results = []
    for amp in (False, True):
        torch.manual_seed(0)
        agent = DDPGAgent(TrainConfig(amp_bf16=amp), (-100.0, 1.0))
        agent.inputs.update(batch.obs, batch.g)
        out = agent.update(batch)
        w = torch.cat([p.detach().flatten() for p in agent.critics[0].parameters()])
        results.append((out, w))
    (o32, w32), (o16, w16) = results
    assert all(np.isfinite(v) for v in o16.values())
    assert o16["critic_loss"] == pytest.approx(o32["critic_loss"], rel=0.05)
    assert o16["q_mean"] == pytest.approx(o32["q_mean"], rel=0.05, abs=1e-3)
    assert w16.dtype == torch.float32
    # one Adam step moves each weight by ~lr; bf16 gradients may flip a few tiny ones
    assert (w16 - w32).abs().max().item() < 2.5e-3


def test_trainer_process_exits_after_repeated_runs(tmp_path) -> None:
    """Two ``Trainer.run`` calls in one process (as the SB3 benchmark does) and the process exits.

    The default 3x256 actor makes a weights message larger than a pipe buffer: an unread one used
    to block the queue's feeder thread, and with it the interpreter's exit.
    """
    script = f"""
from pathlib import Path
from bihap_policy.config import TrainConfig
from bihap_policy.train import Trainer
cfg = TrainConfig().override({TINY[:-3] + ["buffer_episodes=50", "checkpoint_minutes=100", "sync_every_updates=1"]!r})
t = Trainer(Path({str(tmp_path / 'run')!r}), cfg, quiet=True)
t.run(100)
t.run(200)
print("done", t.counters["env_steps"])
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "done" in proc.stdout


def test_ship_writes_policy_and_metadata_with_config_changes(tmp_path) -> None:
    from bihap_policy.ship import ship

    run = tmp_path / "run"
    assert train_main(["--run-dir", str(run), "--total-steps", "100", "--quiet", "--set", *TINY]) == 0
    assert train_main(["--run-dir", str(run), "--total-steps", "140", "--quiet", "--set", "batch_size=16"]) == 0
    out = tmp_path / "shipped" / "policy.pt"
    calls = []

    def tracking(act):  # what ./bihap policy ship passes: the Table I/II rows of the policy
        calls.append(act(np.zeros(61), np.r_[np.zeros(3), 1.0, 0, 0, 0]).shape)
        return [{"waveform": "sine", "ours": {"rmse": 0.1}}]

    meta = ship(run / "last.pt", episodes=2, out=out, tracking=tracking, tracking_command="track")
    assert calls == [(20,)]
    on_disk = json.loads((out.parent / "metadata.json").read_text())
    assert on_disk["env_steps"] == meta["env_steps"] >= 140
    assert [c["overrides"] for c in on_disk["train_config_changes"]] == [["batch_size=16"]]
    assert on_disk["evaluation"]["standard_rotate_z"]["episodes"] == 2
    assert len(on_disk["tracking"]["rows"]) > 0
    assert Policy.load(out).act(np.zeros(61), np.r_[np.zeros(3), 1.0, 0, 0, 0]).shape == (20,)
    assert on_disk["env_steps_in_all"] == on_disk["env_steps"]  # from scratch
    # a warm start from it: the env steps in all add the source's
    warm = tmp_path / "warm"
    assert train_main(["--run-dir", str(warm), "--total-steps", "60", "--quiet", "--set", *TINY,
                       f"init_from={run / 'last.pt'}"]) == 0
    meta2 = ship(warm / "last.pt", episodes=2, out=tmp_path / "shipped2" / "policy.pt")
    assert meta2["env_steps_in_all"] == meta2["env_steps"] + on_disk["env_steps"] > meta2["env_steps"]


def test_rolling_mean_is_trailing() -> None:
    from bihap_policy.plots import rolling_mean

    assert np.allclose(rolling_mean([1.0, 3.0, 5.0, 7.0], 2), [1.0, 2.0, 4.0, 6.0])




def test_bf16_support_is_read_from_the_cpu_flags() -> None:
    from bihap_policy.train import cpu_has_native_bf16

    epyc = "processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\nprocessor\t: 1\nflags\t\t: fpu sse2 avx avx2 fma\n"
    spr = "processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"
    assert cpu_has_native_bf16(epyc) is False  # AVX2 only: the trainer warns about amp_bf16
    assert cpu_has_native_bf16(spr) is True
    assert cpu_has_native_bf16("") is False


def test_drop_penalty_lowers_only_dropped_transitions_and_the_q_floor() -> None:
    from bihap_policy.train import training_reward
    from bihap_sim.hand_sim import DROP_HEIGHT
    from bihap_sim.reward import RewardSpec, compute_reward

    spec = RewardSpec("sparse", 0.1, "upstream")
    rng = np.random.default_rng(3)
    ag = np.zeros((64, 7))
    ag[:, 2] = rng.uniform(0.0, 0.25, size=64)
    ag[:, 3] = 1.0
    g = np.zeros((64, 7))
    g[:, 3:7] = [np.cos(0.02), 0, 0, np.sin(0.02)]  # within 0.1 rad of ag: success unless dropped
    g[::2, 3:7] = [0.0, 0, 0, 1.0]  # pi away: failure either way
    plain, plain_range = training_reward(spec)
    penal, penal_range = training_reward(spec, 1.5)
    dropped = ag[:, 2] < DROP_HEIGHT
    assert dropped.any() and (~dropped).any()
    np.testing.assert_array_equal(plain(ag, g), compute_reward(ag, g, spec))
    np.testing.assert_allclose(penal(ag, g), compute_reward(ag, g, spec) - 1.5 * dropped)
    assert plain_range == (-1.0, 0.0) and penal_range == (-2.5, 0.0)
    with pytest.raises(ValueError, match="drop_penalty"):
        training_reward(spec, -1.0)


def test_a_drop_penalty_run_clips_its_td_target_to_the_wider_range(tmp_path) -> None:
    from bihap_policy.train import Trainer

    cfg = TrainConfig(drop_penalty=2.0, reward_type="sparse", gamma=0.98)
    trainer = Trainer(tmp_path / "run", cfg, quiet=True)
    assert trainer.agent.q_low == pytest.approx(-3.0 / 0.02) and trainer.agent.q_high == 0.0


def test_a_loaded_agent_trains_at_its_own_config_s_learning_rates() -> None:
    """A warm start (or a resume with --set actor_lr=...) takes the optimisers' moments from the
    checkpoint and the learning rates from its own config: torch's Optimizer.load_state_dict would
    restore the saved rates, and a fine-tune at lr 0 moved the actor's weights by 0.24 (session 25)."""
    rng = np.random.default_rng(2)
    n = 64
    batch = Batch(rng.normal(size=(n, 61)).astype(np.float32), rng.normal(size=(n, 7)).astype(np.float32),
                  rng.uniform(-1, 1, (n, 20)).astype(np.float32), -rng.uniform(0, 3, n).astype(np.float32),
                  rng.normal(size=(n, 61)).astype(np.float32))
    torch.manual_seed(0)
    source = DDPGAgent(TrainConfig(), (-100.0, 1.0))  # lr 1e-3, a few steps so the moments are not empty
    source.inputs.update(batch.obs, batch.g)
    for _ in range(3):
        source.update(batch)
    state = source.state_dict()
    frozen = DDPGAgent(TrainConfig(actor_lr=0.0, critic_lr=0.0), (-100.0, 1.0))
    frozen.load_state_dict(state)
    assert [g["lr"] for g in frozen.actor_opt.param_groups] == [0.0]
    assert [g["lr"] for g in frozen.critic_opt.param_groups] == [0.0]
    before = torch.cat([p.detach().flatten().clone() for p in frozen.actor.parameters()])
    for _ in range(4):  # policy_delay 2: the actor steps twice
        frozen.update(batch)
    after = torch.cat([p.detach().flatten() for p in frozen.actor.parameters()])
    assert torch.equal(before, after)
    slow = DDPGAgent(TrainConfig(actor_lr=1e-4, critic_lr=2e-4), (-100.0, 1.0))
    slow.load_state_dict(state)
    assert slow.actor_opt.param_groups[0]["lr"] == 1e-4 and slow.critic_opt.param_groups[0]["lr"] == 2e-4
    # the moments came with the checkpoint
    assert slow.actor_opt.state_dict()["state"][0]["step"] == source.actor_opt.state_dict()["state"][0]["step"]
