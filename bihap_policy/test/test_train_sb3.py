"""scripts/train_sb3.py (the issue-12 library learner): a tiny TQC + HER run on the upstream task
writes metrics.csv, checkpoints, resumes from the checkpoint's counters, stops cleanly on request,
and refuses arguments that disagree with the run's config.json."""
from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import pytest

THREADS = min(2, os.cpu_count() or 1)
TINY = ["--eval-every-steps", "200", "--eval-episodes", "2", "--seed", "3", "--quiet", "--set", "learning_starts=100",
        "batch_size=16", "buffer_size=2000", "net_arch=[16,16]", "n_quantiles=5"]


@pytest.fixture(scope="module")
def sb3(load_script):
    return load_script("train_sb3")


def _state(run: Path) -> dict:
    return json.loads((run / "state.json").read_text())


def test_train_resume_stop_and_refusals(sb3, tmp_path, capsys) -> None:
    run = tmp_path / "tqc"
    base = ["--run-dir", str(run), "--algo", "tqc"]
    assert sb3.main([*base, "--total-steps", "300", *TINY]) == 0
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert set(sb3.CSV_FIELDS) <= set(rows[0]) and {"env_steps", "episodes", "updates", "wall_time_s",
                                                    "success_rate_0.1", "success_rate_0.05",
                                                    "final_distance_mean", "steps_per_s"} <= set(rows[0])
    assert [int(r["env_steps"]) for r in rows] == [200]
    assert 0.0 <= float(rows[0]["success_rate_0.05"]) <= float(rows[0]["success_rate_0.1"]) <= 1.0
    first = _state(run)
    assert first["env_steps"] == 300 and first["updates"] > 0
    assert {"last.zip", "best.zip", "replay_buffer.pkl", "config.json", "sessions.log"} <= {p.name for p in run.iterdir()}
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["env_id"] == "HandManipulateBlockRotateZ-v1" and cfg["episode_steps"] == 100 and cfg["seed"] == 3
    assert cfg["hyperparameters"]["batch_size"] == 16 and cfg["hyperparameters"]["gamma"] == 0.95
    assert {"stable-baselines3", "sb3-contrib", "torch", "gymnasium-robotics"} <= set(cfg["versions"])
    assert cfg["revision"]["revision"]

    # the same command with a larger budget resumes: counters continue, the replay buffer comes back;
    # the session's torch threads are compute, not recipe: a resume may change them, and logs them
    assert sb3.main([*base, "--total-steps", "400", "--quiet", "--torch-threads", str(THREADS)]) == 0
    second = _state(run)
    assert second["env_steps"] == 400 and second["updates"] > first["updates"]
    assert second["wall_time_s"] > first["wall_time_s"]
    sessions = [json.loads(x) for x in (run / "sessions.log").read_text().splitlines()]
    assert [s["env_steps"] for s in sessions] == [0, 300]
    assert [s["torch_threads"] for s in sessions] == [1, THREADS] and cfg["torch_threads"] == 1
    assert sessions[1]["replay_buffer"].startswith("restored (300 transitions")
    assert [int(r["env_steps"]) for r in csv.DictReader((run / "metrics.csv").open())] == [200, 400]

    # a stop request (what SIGTERM / SIGINT set) checkpoints mid-episode and exits 130
    assert sb3.train(sb3.parse_args([*base, "--total-steps", "1000", "--quiet"]), stop_at=430) == 130
    assert _state(run)["env_steps"] == 429  # the step whose transition was never stored is not counted
    sb3._handle_signal(signal.SIGTERM, None)
    assert sb3.STOP.is_set()
    sb3.STOP.clear()

    # arguments that disagree with config.json, and bad arguments: one line on stderr, exit 2
    capsys.readouterr()
    for argv in ([*base, "--total-steps", "500", "--seed", "4"],
                 ["--run-dir", str(run), "--algo", "td3", "--total-steps", "500"],
                 [*base, "--total-steps", "500", "--set", "batch_size=32"],
                 [*base, "--total-steps", "500", "--set", "no_such_key=1"],
                 [*base, "--total-steps", "500", "--set", "relative_quat=False"],  # not JSON: refused
                 [*base, "--total-steps", "500", "--set", "relative_quat=true"],   # the run has false
                 ["--run-dir", str(run), "--total-steps", "500"],
                 ["--run-dir", str(run), "--algo", "ppo", "--total-steps", "500"],
                 [*base, "--total-steps", "500", "--seed", "1000000"],
                 [*base, "--total-steps", "500", "--set", "learning_starts=50"],
                 [*base, "--total-steps", "500", "--torch-threads", "0"],
                 [*base, "--total-steps", "500", "--torch-threads", "4096"]):
        assert sb3.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("train_sb3: error:"), err
    assert _state(run)["env_steps"] == 429 and len((run / "sessions.log").read_text().splitlines()) == 3

    # a resume without the buffer file (a fresh checkout) starts it empty; the partial buffer it
    # saves is what the next resume restores
    (run / "replay_buffer.pkl").unlink()
    assert sb3.main([*base, "--total-steps", "500", "--quiet"]) == 0
    assert _state(run)["buffer_since"] == 429
    assert sb3.main([*base, "--total-steps", "550", "--quiet"]) == 0
    sessions = [json.loads(x) for x in (run / "sessions.log").read_text().splitlines()]
    assert sessions[3]["replay_buffer"].startswith("missing: empty buffer")
    assert sessions[4]["replay_buffer"].startswith("restored (71 transitions"), sessions[4]
    assert _state(run)["env_steps"] == 550


def test_a_config_older_than_a_recipe_key_takes_its_default(sb3, tmp_path) -> None:
    """Runs made before ``relative_quat`` existed (the committed TQC arm) resume, and a --set that
    repeats the default is accepted; one that differs is refused."""
    saved = sb3.new_config(sb3.parse_args(["--run-dir", str(tmp_path), "--algo", "tqc", "--total-steps", "10"]))
    del saved["hyperparameters"]["relative_quat"]
    base = ["--run-dir", str(tmp_path), "--algo", "tqc", "--total-steps", "10", "--set"]
    sb3.check_config(saved, sb3.parse_args([*base, "relative_quat=false"]))
    with pytest.raises(sb3.UsageError, match="relative_quat"):
        sb3.check_config(saved, sb3.parse_args([*base, "relative_quat=true"]))
