"""`./bihap experiment policy-tracking|game --quick --json` print their tables as JSON.

policy-tracking runs over the ROS graph in lockstep and computes its metrics from the
bag; a one-test run must equal the in-process tracking test with the same seed and
checkpoint (the graph is deterministic). game runs over the lockstep graph (fit counts
replayed from the bag, cross-checked against the game node's score and goals) with
simulated operators; its in-process version (--in-process) is labelled over_ros_graph false.
"""
from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_runner import run_json

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A snapshot of the shipped policy (committed; a `policy ship` during the run cannot change it)."""
    from bihap_policy.policy import SHIPPED_POLICY

    dst = tmp_path_factory.mktemp("ckpt") / "policy.pt"
    shutil.copy(SHIPPED_POLICY, dst)
    return dst


def _experiment(args: list[str], timeout: float) -> dict:
    """``./bihap experiment ARGS --json`` in its own process group (:func:`cli_runner.run_json`)."""
    return run_json(["experiment", *args, "--json", "--allow-dirty"], timeout)


def test_policy_tracking_quick_prints_tables_from_the_bag(tmp_path: Path, checkpoint: Path):
    r = _experiment(["policy-tracking", "--quick", "--out", str(tmp_path), "--checkpoint", str(checkpoint)],
                    timeout=240)
    assert r["over_ros_graph"] is True and r["mode"] == "lockstep"
    assert (Path(r["bag"]) / "metadata.yaml").is_file()
    assert set(r["exit_codes"].values()) == {0}
    assert [(x["waveform"], x["amplitude"], x["omega"]) for x in r["rows"]] == [
        ("sine", 0.25, 0.1), ("sine", 0.25, 0.05), ("sine", 0.5, 0.1), ("sine", 0.5, 0.05),
        ("square", 0.25, 0.1), ("square", 0.5, 0.1)]
    for row in r["rows"]:
        assert row["tests"] == 2 and row["missing_samples"] == 0
        # lockstep makes these numbers deterministic (they equal the in-process test's)
        if row["waveform"] == "sine":  # better than a motionless cube (RMSE A/sqrt(2) about the centre)
            assert 0.0 < row["ours"]["rmse"] < 0.9 * row["amplitude"] / math.sqrt(2), row
        else:  # a motionless cube reaches none of the steps; the shipped policy overshoots the squares
            # (its RMSE is near a motionless cube's A, see bihap_policy/README.md) but reaches most
            assert 0.0 < row["ours"]["rmse"] < 2.0 * row["amplitude"], row
            assert row["ours"]["steps_reached"] >= row["ours"]["steps_total"] // 4 > 0, row
        assert row["ci95"]["rmse"]["n"] == 2 and row["ci95"]["rmse"]["lo"] <= row["ours"]["rmse"]
        keys = ("rmse", "latency") if row["waveform"] == "sine" else ("rmse", "overshoot", "rise_time")
        assert set(keys) <= set(row["ours"]) and set(keys) == set(row["paper"])
        assert row["ratio"]["rmse"] == pytest.approx(row["ours"]["rmse"] / row["paper"]["rmse"])
    assert json.loads((tmp_path / "policy_tracking.json").read_text())["rows"][0]["ours"] == r["rows"][0]["ours"]


def test_policy_tracking_over_the_graph_equals_the_in_process_test(tmp_path: Path, checkpoint: Path):
    from bihap_eval.experiments.policy_tracking import run_tracking_test
    from bihap_eval.paper import POLICY_TRACKING_ROWS as PAPER_ROWS
    from bihap_policy.policy import Policy
    from bihap_sim.hand_sim import HandSim

    steps = 40
    r = _experiment(["policy-tracking", "--tests", "1", "--steps", str(steps), "--seed", "7",
                     "--out", str(tmp_path), "--checkpoint", str(checkpoint), "--quiet"], timeout=180)
    policy = Policy.load(checkpoint)
    sim = HandSim()
    try:
        for i, (row, ours) in enumerate(zip(PAPER_ROWS, r["rows"])):
            run = run_tracking_test(sim, policy.act, row["waveform"], row["amplitude"], row["omega"],
                                    7 + 1000 * i, steps)
            expected = float(np.sqrt(np.mean((run.yaw - run.goal) ** 2)))
            assert ours["missing_samples"] == 0, row  # every step answered with its own target
            assert ours["per_test_rmse"][0] == pytest.approx(expected, rel=1e-9, abs=1e-12), row
    finally:
        sim.close()


@pytest.mark.timeout(600)
def test_game_quick_over_the_graph_prints_table_iii_from_the_bag(tmp_path: Path, checkpoint: Path):
    # --steps 25: 1 s scored trials (after the quick 1 s warm-up) keep the test near a minute on an
    # idle machine; the bounds are hang bounds (a loaded 2-core machine took over 4 minutes)
    r = _experiment(["game", "--quick", "--steps", "25", "--out", str(tmp_path), "--checkpoint", str(checkpoint)],
                    timeout=540)
    assert "simulated operators" in r["source"]
    assert r["over_ros_graph"] is True and r["mode"] == "lockstep"
    assert (Path(r["bag"]) / "metadata.yaml").is_file()
    assert set(r["exit_codes"].values()) == {0}
    assert len(r["trials"]) == 20
    assert {(x["scene"], x["feedback"]) for x in r["rows"]} == {
        ("discrete", "on"), ("discrete", "off"), ("continuous", "on"), ("continuous", "off")}
    for x in r["trials"]:
        # replayed from the bag's poses == the game node's own final score; every step's goal as recorded
        assert x["finished"] and x["scored_steps"] == 25
        assert x["node_matches_bag"] and x["t0_is_reset_observation"], x
        assert x["goal_max_abs_diff"] is not None and x["goal_max_abs_diff"] < 1e-9
        assert 0 <= x["fit_count"] <= x["scored_steps"]
    assert r["steps_per_s"] > 0
    assert r["ef_unreadable"] == 0  # the conductor read every EF_t's bytes
    # neither node waited out a timeout: the policy's target_wait (the warm-up's first step, for
    # which no device sample can exist, used to wait for it and then for the sim's lockstep
    # watchdog, ~60 s), nor the sim's lockstep_timeout (its observation 0 missed a policy whose
    # endpoint had not matched it back, a 30 s wait in about one quick run of four, until the sim
    # re-sent an unanswered observation 0: sim_node.START_RESEND)
    assert r["timeout_warnings"] == {"sim_node": 0, "policy_node": 0}, r["timeout_warnings"]
    assert r["repeated_observations"] is not None
    m = r["model"]
    assert m["n"] == 20 and {"beta", "se", "p"} <= set(m["feedback"])


def test_game_in_process_is_still_available_and_labelled(tmp_path: Path, checkpoint: Path):
    proc = subprocess.run([sys.executable, "-m", "bihap_eval.experiments.game.experiment", "--in-process", "--quick", "--steps", "25",
                           "--out", str(tmp_path), "--checkpoint", str(checkpoint), "--quiet", "--json", "--allow-dirty"],
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-4000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["over_ros_graph"] is False and "simulated operators" in r["source"]
    assert len(r["trials"]) == 20
    for x in r["trials"]:
        assert 0 <= x["fit_count"] <= x["scored_steps"]
