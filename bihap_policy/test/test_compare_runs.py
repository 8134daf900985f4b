"""scripts/compare_runs.py: one CSV row per periodic evaluation, with the learner named from the
run's config.json and a Wilson 95 % interval on each success rate."""
from __future__ import annotations

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def compare(load_script):
    return load_script("compare_runs")


def _run(tmp_path: Path, name: str, config: dict) -> Path:
    run = tmp_path / name
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"eval_episodes": 100, **config}))
    (run / "metrics.csv").write_text("env_steps,wall_time_s,success_rate_0.1,success_rate_0.05\n"
                                     "50000,100.0,0.3,0.1\n100000,200.0,0.5,0.25\n")
    return run


def test_rows_name_the_learner_and_carry_wilson_intervals(compare, tmp_path) -> None:
    from bihap_policy.evaluation import rate_interval

    ours = compare.curve_rows(_run(tmp_path, "ours", {"next_share": 0.0}))
    nf = compare.curve_rows(_run(tmp_path, "nf", {"next_share": 0.25}))
    tqc = compare.curve_rows(_run(tmp_path, "tqc", {"learner": "sb3-contrib TQC + HerReplayBuffer"}))
    rel = compare.curve_rows(_run(tmp_path, "rel", {"next_share": 0.0, "relative_quat": True}))
    assert rel[0]["learner"] == "bihap_policy DDPG+HER + goal-relative quaternion"
    drop = compare.curve_rows(_run(tmp_path, "drop", {"relative_quat": True, "drop_penalty": 1.0}))
    assert drop[0]["learner"] == "bihap_policy DDPG+HER + goal-relative quaternion + drop penalty 1"
    assert ours[0]["learner"] == "bihap_policy DDPG+HER"
    assert nf[0]["learner"] == "bihap_policy DDPG+HER + Next-Future 0.25"
    assert tqc[0]["learner"] == "sb3-contrib TQC + HerReplayBuffer"
    assert [r["env_steps"] for r in nf] == [50000, 100000]
    lo, hi = rate_interval(25, 100)
    assert nf[1]["success_0.05_lo"] == pytest.approx(lo, abs=1e-4) and nf[1]["success_0.05_hi"] == pytest.approx(hi, abs=1e-4)
    assert nf[1]["success_0.05_lo"] < 0.25 < nf[1]["success_0.05_hi"]


def test_a_warm_started_run_continues_its_sources_axes(compare, tmp_path) -> None:
    ws = compare.curve_rows(_run(tmp_path, "ws", {
        "relative_quat": True, "reward_type": "tiered",
        "extra": {"init_from": {"path": "nowhere.pt", "env_steps": 694800, "wall_time_s": 8369.0}}}))
    assert ws[0]["learner"] == ("bihap_policy DDPG+HER + goal-relative quaternion + tiered reward"
                                " + warm start at 694,800")
    assert [r["env_steps"] for r in ws] == [744800, 794800]
    bonus = compare.curve_rows(_run(tmp_path, "bonus", {"relative_quat": True, "reward_type": "sparse_bonus"}))
    assert bonus[0]["learner"] == "bihap_policy DDPG+HER + goal-relative quaternion + precision bonus"
    assert [r["wall_time_s"] for r in ws] == [8469.0, 8569.0]
    # a run started before wall_time_s was recorded: read from the source checkpoint, else 0
    old = _run(tmp_path, "old", {"extra": {"init_from": {"path": str(tmp_path / "missing.pt"), "env_steps": 10}}})
    assert [r["wall_time_s"] for r in compare.curve_rows(old)] == [100.0, 200.0]
    import hashlib

    import torch

    torch.save({"counters": {"env_steps": 10, "wall_time_s": 50.0}}, tmp_path / "src.pt")
    digest = hashlib.sha256((tmp_path / "src.pt").read_bytes()).hexdigest()
    src = _run(tmp_path, "src", {"extra": {"init_from": {"path": str(tmp_path / "src.pt"), "env_steps": 10,
                                                         "sha256": digest}}})
    assert [(r["env_steps"], r["wall_time_s"]) for r in compare.curve_rows(src)] == [(50010, 150.0), (100010, 250.0)]
    # another file at the recorded path (sha256 differs): its counters are not used
    wrong = _run(tmp_path, "wrong", {"extra": {"init_from": {"path": str(tmp_path / "src.pt"), "env_steps": 10,
                                                             "sha256": "0" * 64}}})
    assert [r["wall_time_s"] for r in compare.curve_rows(wrong)] == [100.0, 200.0]
    # a warm start from another task is a new curve, not a continuation
    other = _run(tmp_path, "other", {"env_id": "HandManipulateBlockRotateZ-v1", "extra": {"init_from": {
        "path": "x.pt", "env_steps": 1460000, "wall_time_s": 3480.0, "source_env_id": "BiHap/RotateZ-v0"}}})
    assert [r["env_steps"] for r in compare.curve_rows(other)] == [50000, 100000]


def test_the_figure_names_each_run_once_by_its_learner_and_seed(compare, tmp_path) -> None:
    from bihap_policy.plots import plot_runs

    runs = [_run(tmp_path, "a", {"seed": 11, "relative_quat": True}),
            _run(tmp_path, "b", {"seed": 11, "learner": "sb3-contrib TQC + HerReplayBuffer"})]
    assert [compare.legend_name(r) for r in runs] == ["ours (DDPG+HER) + goal-relative quaternion, seed 11",
                                                      "sb3-contrib TQC + HerReplayBuffer, seed 11"]
    plot_runs(runs, tmp_path / "fig.png", names=[compare.legend_name(r) for r in runs])
    assert (tmp_path / "fig.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="1 names for 2 runs"):
        plot_runs(runs, tmp_path / "x.png", names=["one"])


def test_last_slope_fits_the_last_evaluations_and_prices_005(compare) -> None:
    rows = [{"env_steps": s, "success_0.05": v} for s, v in
            [(100_000, 0.9), (200_000, 0.10), (300_000, 0.12), (400_000, 0.14), (500_000, 0.16)]]
    sl = compare.last_slope(rows, 4)  # the first, outlying row is outside the window
    assert sl["n"] == 4 and sl["slope_per_m"] == pytest.approx(0.2) and sl["se_per_m"] == pytest.approx(0, abs=1e-9)
    assert sl["steps_per_005"] == pytest.approx(250_000)
    falling = compare.last_slope([{"env_steps": s, "success_0.05": 0.3 - s / 1e7} for s in (1e5, 2e5, 3e5)], 6)
    assert falling["slope_per_m"] == pytest.approx(-0.1) and falling["steps_per_005"] == float("inf")
    assert compare.last_slope(rows[:1], 4)["steps_per_005"] == float("inf")


def test_a_chained_warm_start_continues_from_the_first_sources_axes(compare, tmp_path) -> None:
    """A run warm-started from a checkpoint that was itself warm-started (the shipped recipe's
    continuation): its axes start after both, from ``source_offset`` when recorded, else from the
    source file's own config (there with the recorded sha256)."""
    import hashlib

    import torch

    from bihap_policy.config import TrainConfig
    from bihap_policy.train import describe_init_source

    first = {"path": "nowhere.pt", "env_steps": 694800, "wall_time_s": 8585.0}
    cfg = TrainConfig(env_id="HandManipulateBlockRotateZ-v1").to_dict()
    cfg["extra"] = {"init_from": first}
    torch.save({"counters": {"env_steps": 305200, "wall_time_s": 3000.0}, "config": cfg}, tmp_path / "mid.pt")
    digest = hashlib.sha256((tmp_path / "mid.pt").read_bytes()).hexdigest()
    old = {"path": str(tmp_path / "mid.pt"), "env_steps": 305200, "wall_time_s": 3000.0, "sha256": digest,
           "source_env_id": "HandManipulateBlockRotateZ-v1"}
    env = {"env_id": "HandManipulateBlockRotateZ-v1"}
    run = _run(tmp_path, "chained", {**env, "extra": {"init_from": old}})  # recorded before source_offset
    assert [(r["env_steps"], r["wall_time_s"]) for r in compare.curve_rows(run)] == [
        (1_050_000, 11_685.0), (1_100_000, 11_785.0)]
    assert compare.curve_rows(run)[0]["learner"].endswith("warm start at 1,000,000")
    new = describe_init_source(tmp_path / "mid.pt")  # what a warm start records now
    assert new["source_offset"] == {"env_steps": 694800, "wall_time_s": 8585.0}
    (tmp_path / "mid.pt").unlink()  # the record alone is enough
    recorded = _run(tmp_path, "recorded", {**env, "extra": {"init_from": new}})
    assert [r["env_steps"] for r in compare.curve_rows(recorded)] == [1_050_000, 1_100_000]
    # the file gone and no record: the source's own counters only (the old behaviour)
    gone = _run(tmp_path, "gone", {**env, "extra": {"init_from": old}})
    assert [r["env_steps"] for r in compare.curve_rows(gone)] == [355_200, 405_200]
