"""Unit tests of the experiment plumbing: JSON shapes, the mixed model, tables, report (no ROS graph)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bihap_eval import report
from bihap_eval.experiments import cli as experiments
from bihap_eval.experiments import policy_tracking as exp_policy_tracking
from bihap_eval.experiments.game import experiment as exp_game
from bihap_eval.graph.runner import Progress, write_params_file


def _synthetic_game(effect: float, seed: int = 1, trials: int = 5) -> list[dict]:
    """Fit counts with a known feedback effect, a scene effect and subject intercepts."""
    rng = np.random.default_rng(seed)
    rows = []
    for s, base in zip("ABCDE", rng.normal(500.0, 40.0, 5)):
        for scene in ("discrete", "continuous"):
            for fb in ("on", "off"):
                for _ in range(trials):
                    score = base + (60.0 if scene == "discrete" else 0.0) + (effect if fb == "on" else 0.0) \
                        + rng.normal(0.0, 20.0)
                    rows.append({"subject": s, "scene": scene, "feedback": fb, "fit_count": score})
    return rows


def test_mixed_model_recovers_a_known_feedback_effect():
    m = exp_game.mixed_model(_synthetic_game(30.0))
    f = m["feedback"]
    assert m["n"] == 100
    assert abs(f["beta"] - 30.0) < 3.0 * f["se"]
    assert f["p"] < 0.01
    assert abs(m["scene"]["beta"] - 60.0) < 3.0 * m["scene"]["se"]
    assert m["subject_variance"] > 0.0


def test_mixed_model_without_an_effect_is_not_significant():
    m = exp_game.mixed_model(_synthetic_game(0.0, seed=3))
    assert abs(m["feedback"]["beta"]) < 3.0 * m["feedback"]["se"]
    assert m["feedback"]["p"] > 0.01


def test_table_iii_means_and_ratios():
    rows = exp_game.table_iii(_synthetic_game(30.0))
    assert [(r["scene"], r["feedback"]) for r in rows] == [
        ("discrete", "on"), ("discrete", "off"), ("continuous", "on"), ("continuous", "off")]
    for r in rows:
        assert set(r["ours"]) == set("ABCDE")
        assert r["ratio_mean"] == pytest.approx(r["ours_mean"] / r["paper_mean"])
    assert rows[0]["paper_mean"] == pytest.approx(586.8)


def test_policy_tracking_seeds_are_the_in_process_convention():
    assert exp_policy_tracking.test_seed(2_000_000, 2, 3) == 2_002_003
    c = exp_policy_tracking.test_centre(5)
    assert -math.pi <= c <= math.pi and c == exp_policy_tracking.test_centre(5)
    assert c == float(np.random.default_rng(5).uniform(-np.pi, np.pi))


def _fake_tracking_result() -> dict:
    rows = []
    for r in exp_policy_tracking.paper_rows():
        ours = {k: v * 1.5 for k, v in r["paper"].items()} | {"drops": 0}
        rows.append({"table": "I" if r["waveform"] == "sine" else "II", "waveform": r["waveform"],
                     "amplitude": r["amplitude"], "omega": r["omega"], "tests": 2, "ours": ours,
                     "paper": r["paper"], "ratio": {k: 1.5 for k in r["paper"]},
                     "plot": {"t": [0.0, 0.04, 0.08], "goal": [0.0, 0.1, 0.2], "yaw": [0.0, 0.05, 0.15]}})
    return {"experiment": "policy-tracking", "rows": rows, "over_ros_graph": True, "bag": "/x/bag",
            "time_base": "per control step", "seed": 1, "quick": True,
            "provenance": {"command": "./bihap experiment policy-tracking --quick", "git_revision": "abc"}}


def test_tracking_table_lines_show_ours_paper_and_ratio():
    text = "\n".join(exp_policy_tracking.table_lines(_fake_tracking_result()))
    assert "Table I" in text and "Table II" in text
    assert "| 0.25 | 0.1 | 0.0975 | 0.0650 | 1.50 |" in text


def test_is_tipped_past_45_degrees_of_roll_or_pitch_never_for_yaw():
    from bihap_eval.metrics import is_tipped

    def roll(deg):
        h = math.radians(deg) / 2
        return (math.sin(h), 0.0, 0.0, math.cos(h))

    assert not is_tipped(*roll(44.0)) and is_tipped(*roll(46.0)) and is_tipped(0.0, math.sin(0.8), 0.0, math.cos(0.8))
    assert not is_tipped(0.0, 0.0, math.sin(1.5), math.cos(1.5))  # a turn of 3 rad about z
    assert not is_tipped(math.nan, 0.0, 0.0, 1.0)  # unknown is not tipped


def test_a_row_counts_tipped_tests_apart_from_dropped_ones():
    t = np.arange(51) * 0.04
    goal = 0.25 * np.sin(0.1 * np.arange(51))
    runs = [exp_policy_tracking.TrackRun(t, goal, goal + 0.01, dropped=False),
            exp_policy_tracking.TrackRun(t, goal, goal + 2.0, dropped=False, tipped=True),
            exp_policy_tracking.TrackRun(t, goal, goal + 1.0, dropped=True, tipped=True)]  # fell: a drop
    ours = exp_policy_tracking.row_metrics(runs, "sine", 0.25)
    assert (ours["drops"], ours["tipped"]) == (1, 1)
    text = "\n".join(exp_policy_tracking.table_lines(_fake_tracking_result()))
    assert "| tests | drops | tipped |" in text and "tipped: tests in which the cube tilted past 45°" in text


def test_jsonable_turns_nan_and_numpy_into_json():
    out = experiments.jsonable({"a": float("nan"), "b": np.float64(2.5), "c": [np.int64(3), math.inf],
                                "d": Path("/x")})
    assert out == {"a": None, "b": 2.5, "c": [3, None], "d": "/x"}
    json.dumps(out, allow_nan=False)


def test_experiment_cli_rejects_bad_options(capsys):
    with pytest.raises(SystemExit):
        experiments.main(["no-such-experiment"])
    assert experiments.main(["policy-tracking", "--tests", "0"]) == 2
    assert experiments.main(["policy-tracking", "--checkpoint", "/nonexistent.pt"]) == 2


def test_progress_line_has_rate_and_eta():
    p = Progress("x", 100, period=0.0, enabled=False)
    p.t0 -= 10.0
    p.update(50)
    line = p.line()
    assert "50/100 steps" in line and "5.0 steps/s" in line and "ETA    10 s" in line


def test_game_table_says_how_often_the_cube_fell_and_tipped():
    trials = _synthetic_game(10.0)
    for i, t in enumerate(trials):
        t.update(dropped=i % 10 == 0, tipped=i % 10 == 1)  # 10 and 10 of 100
    result = {"rows": exp_game.table_iii(trials), "model": exp_game.mixed_model(trials), "over_ros_graph": True,
              "trial_duration_s": 30.0, "trials": trials}
    text = "\n".join(exp_game.table_lines(result))
    assert "The cube fell in 10 of 100 trials; it tipped past 45° without falling in 10." in text
    for t in trials:
        del t["tipped"]  # a result from before tipped trials were counted
    assert "The cube fell in 10 of 100 trials." in "\n".join(exp_game.table_lines(result))


def test_params_file_keeps_types(tmp_path: Path):
    import yaml

    f = write_params_file(tmp_path / "p.yaml", {"a": 1.0, "b": 2, "c": "s", "d": [1.0, 2.0], "e": True})
    doc = yaml.safe_load(f.read_text())["/**"]["ros__parameters"]
    assert doc == {"a": 1.0, "b": 2, "c": "s", "d": [1.0, 2.0], "e": True}
    assert isinstance(doc["a"], float) and isinstance(doc["b"], int)


def test_report_puts_tables_plots_and_provenance(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(report, "render_hand", lambda out: "(no rendered frame: test)")
    (tmp_path / "policy_tracking.json").write_text(json.dumps(_fake_tracking_result()))
    game = {"experiment": "game", "source": exp_game.SOURCE_NOTE, "rows": exp_game.table_iii(
        _synthetic_game(10.0)), "model": exp_game.mixed_model(_synthetic_game(10.0)), "over_ros_graph": False,
        "trial_duration_s": 60.0, "seed": 0, "quick": False, "provenance": {"command": "./bihap experiment game"}}
    (tmp_path / "game.json").write_text(json.dumps(game))
    text = report.build_report(tmp_path).read_text()
    assert "Table I" in text and "Table III" in text and "MixedLM" in text
    game_section = text.split("## Telemanipulation game")[1]
    assert game_section.count("simulated operators") == 1  # said once, not garbled (issue 13)
    assert "`./bihap experiment policy-tracking --quick`" in text and "/x/bag" in text
    assert (tmp_path / "tracking_sine.png").stat().st_size > 1000
    assert (tmp_path / "tracking_square.png").is_file()


def test_game_graph_plans_pair_on_off_and_share_seeds_with_the_in_process_version():
    from bihap_eval.experiments.game import over_graph as exp_game_graph

    plans = exp_game_graph.make_plans("AB", ("discrete", "continuous"), 2, seed=5)
    assert len(plans) == 2 * 2 * 2 * 2 and [p.index for p in plans] == list(range(16))
    assert {(p.seed, p.rep) for p in plans} == {(5, 0), (6, 1)}
    on = {(p.scene, p.subject, p.rep): p.seed for p in plans if p.feedback}
    off = {(p.scene, p.subject, p.rep): p.seed for p in plans if not p.feedback}
    assert on == off   # feedback on/off trials share the target schedule
    assert exp_game_graph.WARM_UP_TRIAL not in {p.index for p in plans}


def test_game_in_process_flag(monkeypatch):
    from types import SimpleNamespace

    monkeypatch.delenv(exp_game.IN_PROCESS_ENV, raising=False)
    assert not exp_game.in_process_requested(SimpleNamespace())
    assert exp_game.in_process_requested(SimpleNamespace(in_process=True))
    monkeypatch.setenv(exp_game.IN_PROCESS_ENV, "1")
    assert exp_game.in_process_requested(SimpleNamespace())


def test_align_branch_removes_a_whole_turn_only() -> None:
    from bihap_eval.experiments.policy_tracking import align_branch

    goal = np.array([3.1, 3.14, -3.1])  # wraps across π
    yaw = np.array([-3.18, -3.12, -3.05])  # the same orientations, read one turn lower
    g = align_branch(goal, yaw)
    assert np.allclose(g, [3.1 - 2 * np.pi, 3.14 - 2 * np.pi, -3.1])
    assert np.max(np.abs(g - yaw)) < 0.1
    # a real tracking error is kept
    assert np.allclose(align_branch(np.zeros(3), np.full(3, 0.5)), 0.0)


def test_table_cells_and_yaw_poses_shared_by_the_experiments() -> None:
    from types import SimpleNamespace

    from bihap_eval.experiments.tables import fill_yaw_pose, fmt_cell

    assert fmt_cell(0.123456) == "0.1235" and fmt_cell(2.5, 2) == "2.50"
    assert fmt_cell(None) == fmt_cell(float("nan")) == "–"
    msg = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id=""),
                          pose=SimpleNamespace(orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0)))
    out = fill_yaw_pose(msg, 3_000_000_123, np.pi / 2, "world")
    assert out is msg and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 123)
    assert msg.header.frame_id == "world"
    o = msg.pose.orientation
    assert (o.x, o.y) == (0.0, 0.0) and np.isclose(o.z, np.sqrt(0.5)) and np.isclose(o.w, np.sqrt(0.5))


def test_a_dirty_tree_is_refused_unless_allowed_and_paths_become_relative(monkeypatch, capsys, tmp_path) -> None:
    from bihap_eval.experiments import cli as experiments_cli

    monkeypatch.setattr(experiments_cli, "code_state",
                        lambda root: {"revision": "abc", "dirty": True, "diff_sha256": "d1"})
    assert experiments_cli.main(["device-torque", "--in-process", "--out", str(tmp_path)]) == 2
    assert "--allow-dirty" in capsys.readouterr().err
    root = experiments_cli.workspace_root()
    assert experiments_cli.relative_paths({"bag": f"{root}/out/x/bag", "n": [f"in {root}/a.pt"], "o": "/tmp/y"},
                                          root) == {"bag": "out/x/bag", "n": ["in a.pt"], "o": "/tmp/y"}
