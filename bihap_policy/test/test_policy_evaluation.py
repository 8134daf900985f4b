"""Held-out evaluation, seed blocks, selection and warm starts."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from bihap_policy.config import TrainConfig
from bihap_policy.evaluation import HOLD_TOLERANCE, evaluate_standard_task, hold_fraction, summarize
from bihap_policy.features import InputPipeline
from bihap_policy.seeds import REPORT_BASE, SELECTION_BASE, block_of
from bihap_policy.ship import selection_score, tracking_score
from bihap_policy.train import main as train_main

TINY = ["n_envs=1", "episode_steps=20", "warmup_episodes=2", "eval_every_episodes=4", "eval_episodes=1",
        "batch_size=32", "hidden=[32,32,32]", "buffer_episodes=50", "checkpoint_minutes=100"]


def test_hold_fraction_counts_steps_after_first_entry_within_the_game_tolerance() -> None:
    d = np.array([0.5, 0.2, 0.04, 0.02, 0.03, 0.01, 0.2])  # enters at index 2 (0.04 < 0.05)
    # remaining steps: 0.02 (in), 0.03 (out: > 0.028), 0.01 (in), 0.2 (out)
    assert hold_fraction(d) == pytest.approx(2 / 4)
    assert hold_fraction(np.array([0.3, 0.2, 0.1])) is None          # never entered
    assert hold_fraction(np.array([0.3, 0.2, 0.01])) is None         # entered at the last step
    assert HOLD_TOLERANCE == pytest.approx(np.deg2rad(1.6), abs=2e-4)


def test_summary_has_counts_and_intervals_that_contain_the_rates() -> None:
    final = np.array([0.01, 0.07, 0.2, 3.0, 0.04])
    s = summarize(final, np.array([False, False, False, True, False]), [1.0, 0.5, None, None, 0.0])
    assert s["success_rate_0.1_count"] == 3 and s["success_rate_0.05_count"] == 2 and s["drop_rate_count"] == 1
    for k in ("success_rate_0.1", "success_rate_0.05", "drop_rate", "final_distance_mean", "hold_fraction"):
        lo, hi = s[k + "_ci95"]
        assert lo <= s[k] <= hi
    assert s["hold_episodes"] == 3 and s["hold_fraction"] == pytest.approx(0.5)
    lo, hi = summarize(np.zeros(50), np.zeros(50, bool), [])["success_rate_0.1_ci95"]
    assert hi == 1.0 and 0.9 < lo < 1.0  # 50 of 50: Wilson, not the degenerate [1, 1]


def test_rates_by_required_rotation_bin_the_initial_distance() -> None:
    from bihap_policy.evaluation import ROTATION_BINS, by_required_rotation

    initial = np.array([0.3, 1.0, 2.0, 3.5, 6.0, 2.0 * np.pi])  # 2π itself falls in the last bin
    final = np.array([0.01, 0.07, 0.5, 3.0, 0.02, 4.0])
    dropped = np.array([False, False, True, True, False, False])
    bins = by_required_rotation(initial, final, dropped)
    assert [b["episodes"] for b in bins] == [2, 1, 1, 2] and len(bins) == len(ROTATION_BINS) - 1
    assert bins[0]["success_rate_0.1_count"] == 2 and bins[0]["success_rate_0.05_count"] == 1
    assert bins[1]["drop_rate"] == 1.0 and bins[3]["success_rate_0.1"] == 0.5
    for b in bins:
        lo, hi = b["success_rate_0.1_ci95"]
        assert lo <= b["success_rate_0.1"] <= hi
    empty = by_required_rotation(np.array([0.1]), np.array([0.0]), np.array([False]))
    assert empty[2]["episodes"] == 0 and np.isnan(empty[2]["success_rate_0.1"])


def test_seed_blocks_are_disjoint_and_named() -> None:
    assert block_of(5) == "training" and block_of(1_000_000 + 10_000) == "periodic"
    assert block_of(SELECTION_BASE + 199) == "selection" and block_of(REPORT_BASE) == "report"
    assert len({block_of(b) for b in (0, 1_000_000, SELECTION_BASE, REPORT_BASE)}) == 4


def test_upstream_and_bihap_evaluations_give_the_same_episodes() -> None:
    w = np.random.default_rng(3).normal(scale=0.05, size=(68, 20))

    def policy(obs, goal):  # a fixed, deterministic, goal-dependent controller
        return np.tanh(np.concatenate([obs, goal], axis=-1) @ w)

    up = evaluate_standard_task(policy, "upstream", 4, REPORT_BASE + 500_000, n_envs=2)
    ours = evaluate_standard_task(policy, "bihap", 4, REPORT_BASE + 500_000, n_envs=2)
    for k in ("success_rate_0.1", "success_rate_0.05", "drop_rate", "final_distance_mean", "hold_episodes"):
        assert up[k] == ours[k], k
    assert up["env"] == "HandManipulateBlockRotateZ-v1" and ours["env"] == "BiHap/RotateZ-v0"
    counts = [k for k in up["by_required_rotation"][0] if k == "episodes" or k.endswith("_count")]
    assert [[b[k] for k in counts] for b in up["by_required_rotation"]] == \
        [[b[k] for k in counts] for b in ours["by_required_rotation"]]
    assert sum(b["episodes"] for b in up["by_required_rotation"]) == 4


def test_selection_score_prefers_precision_and_penalises_drops() -> None:
    base = {"success_rate_0.1": 0.8, "success_rate_0.05": 0.5, "hold_fraction": 0.5, "drop_rate": 0.0}
    assert selection_score({**base, "success_rate_0.05": 0.6}) > selection_score(base)
    assert selection_score({**base, "drop_rate": 0.1}) < selection_score(base)
    assert selection_score({**base, "hold_fraction": float("nan")}) < selection_score(base)


def _track_row(ours: float, paper: float, drops: int = 0, tests: int = 10) -> dict:
    return {"ours": {"rmse": ours, "drops": drops}, "paper": {"rmse": paper}, "tests": tests}


def test_tracking_score_caps_each_row_at_the_paper_and_penalises_drops() -> None:
    at_paper = [_track_row(0.05, 0.05), _track_row(0.1, 0.1)]
    assert tracking_score(at_paper) == pytest.approx(1.0)
    assert tracking_score([_track_row(0.01, 0.05), _track_row(0.1, 0.1)]) == pytest.approx(1.0)  # capped
    assert tracking_score([_track_row(0.10, 0.05), _track_row(0.1, 0.1)]) == pytest.approx(0.75)
    # 2 drops in 20 tests: -0.1
    assert tracking_score([_track_row(0.05, 0.05, drops=2), _track_row(0.1, 0.1)]) == pytest.approx(0.9)
    assert tracking_score([_track_row(float("nan"), 0.05), _track_row(0.1, 0.1)]) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        tracking_score([])


def test_select_refuses_tracking_seeds_outside_the_selection_block_or_on_its_episodes(tmp_path) -> None:
    from bihap_policy.ship import select

    fake = tmp_path / "a.pt"
    fake.write_bytes(b"x")  # refused before it is loaded

    def tracking(act):
        raise AssertionError("must not run")

    for seeds in [(2_000_000, 2_005_009), (REPORT_BASE, REPORT_BASE + 10), (SELECTION_BASE + 100, SELECTION_BASE + 5000),
                  None]:
        with pytest.raises(ValueError):
            select([fake], episodes=200, tracking=tracking, tracking_seeds=seeds)


def test_legacy_config_and_normaliser_keep_their_meaning() -> None:
    old = TrainConfig().to_dict()
    del old["goal_distance"], old["canonical_quats"]
    cfg = TrainConfig.from_dict(old)
    assert cfg.goal_distance == "paper" and cfg.canonical_quats is True
    p = InputPipeline()
    state = p.state_dict()
    del state["canonical_quats"]
    p.load_state_dict(state)
    assert p.canonical_quats is True
    obs = np.zeros(61)
    obs[57:61] = [-0.5, 0.0, 0.0, -0.5]
    goal = np.r_[np.zeros(3), 1.0, 0, 0, 0]
    flipped = obs.copy()
    flipped[57:61] *= -1
    assert np.array_equal(p(obs, goal), p(flipped, goal))          # canonical: sign invisible
    raw = InputPipeline(canonical_quats=False)
    assert not np.array_equal(raw(obs, goal), raw(flipped, goal))  # new runs see the sign


def test_warm_start_copies_networks_and_records_provenance(tmp_path) -> None:
    src = tmp_path / "src"
    assert train_main(["--run-dir", str(src), "--total-steps", "100", "--quiet", "--set", *TINY]) == 0
    dst = tmp_path / "dst"
    assert train_main(["--run-dir", str(dst), "--total-steps", "40", "--quiet", "--set", *TINY,
                       f"init_from={src / 'last.pt'}"]) == 0
    cfg = json.loads((dst / "config.json").read_text())
    info = cfg["extra"]["init_from"]
    assert info["env_steps"] >= 100 and len(info["sha256"]) == 64
    src_counters = torch.load(src / "last.pt", weights_only=False)["counters"]
    assert info["wall_time_s"] == pytest.approx(src_counters["wall_time_s"]) and info["wall_time_s"] > 0
    a = torch.load(src / "last.pt", weights_only=False)["agent"]
    b = torch.load(dst / "last.pt", weights_only=False)
    assert b["counters"]["env_steps"] < 100 + 40  # its own counters, not the source's
    # the normaliser's statistics carried over (count grows from the source's)
    assert b["agent"]["inputs"]["obs"]["count"] > a["inputs"]["obs"]["count"]
    sessions = (dst / "sessions.log").read_text().splitlines()
    assert len(sessions) == 1 and "revision" in json.loads(sessions[0])
