"""bihap_policy.run_dirs / ``./bihap policy runs``: each run directory's learner, steps (a warm
start's source added), last and best evaluations, STATUS.md state, the process training it and the
command that resumes it."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from bihap_policy import cli, run_dirs

METRICS = ("env_steps,wall_time_s,success_rate_0.1,success_rate_0.05\n"
           "50000,100.0,0.30,0.10\n100000,200.0,0.50,0.25\n150000,300.0,0.45,0.20\n")


def _run(root: Path, name: str, config: dict, *, status: str | None = None, state: dict | None = None,
         sessions: list[dict] | None = None) -> Path:
    run = root / name
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(config))
    (run / "metrics.csv").write_text(METRICS)
    if status is not None:
        (run / "STATUS.md").write_text(f"# {name}\n\n{status}\n")
    if state is not None:
        (run / "state.json").write_text(json.dumps(state))
    if sessions is not None:
        (run / "sessions.log").write_text("".join(json.dumps(x) + "\n" for x in sessions))
    return run


def test_a_library_run_and_a_warm_started_run_are_summarised(tmp_path) -> None:
    tqc = _run(tmp_path, "tqc", {"algo": "tqc", "learner": "sb3-contrib TQC + HerReplayBuffer", "seed": 11},
               status="**State: must continue (issue 12 open). Session 19 resumed it ...** more",
               state={"env_steps": 160123}, sessions=[{"env_steps": 0, "total_steps": 1_000_000}])
    ws = _run(tmp_path, "ws", {"seed": 13, "relative_quat": True, "reward_type": "sparse_bonus",
                               "extra": {"init_from": {"path": "x.pt", "env_steps": 694800, "wall_time_s": 1.0}}},
              status="**State: at its equal-budget point** (1 M env steps in all): stopped")
    s = run_dirs.summarize(tqc, {str(tqc): [4242], "/elsewhere": [1]})
    assert (s.library, s.env_steps, s.total_env_steps, s.seed) == (True, 160123, 160123, 11)
    assert s.state == "must continue" and s.training_now == [4242]
    assert s.last_eval == {"env_steps": 150000, "success_0.1": 0.45, "success_0.05": 0.20}
    assert s.best_005["env_steps"] == 100000 and s.best_005["success_0.05"] == 0.25
    assert s.resume.endswith(f"--run-dir {tqc} --algo tqc --total-steps 1000000")
    w = run_dirs.summarize(ws, {})
    assert not w.library and w.training_now == [] and w.state == "at its equal-budget point"
    assert w.learner.endswith("goal-relative quaternion + precision bonus + warm start at 694,800")
    assert (w.env_steps, w.total_env_steps, w.steps_from) == (150000, 844800, "last evaluation")  # no last.pt
    assert w.best_005["env_steps"] == 794800
    assert w.resume.endswith("--total-steps N")  # its start recorded no budget
    table = run_dirs.table([s, w])
    assert "| tqc | sb3-contrib TQC + HerReplayBuffer, seed 11 | ? | 160,123 |" in table
    assert "≥ 150,000 (≥ 844,800)" in table and "running (pid 4242)" in table


def test_ours_counts_from_last_pt_and_a_reached_budget_asks_for_a_new_one(tmp_path) -> None:
    import torch

    run = _run(tmp_path, "ours", {"seed": 3, "env_id": "BiHap/RotateZ-v0",
                                  "extra": {"init_from": {"path": "x.pt", "env_steps": 1_460_000,
                                                          "source_env_id": "HandManipulateBlockRotateZ-v1"}}},
               sessions=[{"env_steps": 0, "total_steps": 150000}])
    torch.save({"counters": {"env_steps": 150_300}}, run / "last.pt")
    s = run_dirs.summarize(run)
    assert (s.env_steps, s.total_env_steps, s.steps_from) == (150_300, 150_300, "last.pt")
    assert s.learner == "bihap_policy DDPG+HER + warm start from HandManipulateBlockRotateZ-v1 at 1,460,000"
    assert s.resume.endswith("--total-steps N")  # 150,000 reached: the next budget is the user's choice
    assert "| BiHap | 150,300 |" in run_dirs.table([s])


def test_status_phrases_and_missing_files(tmp_path) -> None:
    bare = _run(tmp_path, "bare", {"seed": 1})
    assert run_dirs.status_state(bare) == "no STATUS.md"
    (bare / "STATUS.md").write_text("# bare\n\nnothing to say\n")
    assert run_dirs.status_state(bare) == "STATUS.md without a State line"
    (bare / "STATUS.md").write_text("**State: finished at its\n1,000,000-env-step budget (99,172 updates), more.**")
    assert run_dirs.status_state(bare) == "finished at its 1,000,000-env-step budget"
    with pytest.raises(FileNotFoundError, match="no run directory"):
        run_dirs.list_runs(tmp_path / "nowhere")
    (tmp_path / "not_a_run").mkdir()
    assert run_dirs.list_runs(tmp_path) == [bare]


def test_training_processes_reads_run_dirs_from_proc(tmp_path) -> None:
    proc = tmp_path / "proc"
    for pid, args in {"17": ["python", "train_sb3.py", "--run-dir", "/abs/runs/a/", "--algo", "tqc"],
                      "18": ["bash", "--run-dir"], "19": ["python", "commands.py", "train", "--run-dir", "runs/b"],
                      "21": ["python", "x.py", "--run-dir=/abs/runs/c"]}.items():
        (proc / pid).mkdir(parents=True)
        (proc / pid / "cmdline").write_bytes(b"\0".join(a.encode() for a in args) + b"\0")
    (proc / "19" / "cwd").symlink_to(tmp_path / "work")  # a relative run dir is the process's cwd's
    (proc / "self").mkdir()
    (proc / "20").mkdir()  # a process that exited: no cmdline
    assert run_dirs.training_processes(proc) == {"/abs/runs/a": [17], str(tmp_path / "work" / "runs/b"): [19],
                                                 "/abs/runs/c": [21]}
    assert run_dirs.training_processes(tmp_path / "absent") == {}


def test_the_command_prints_the_table_and_the_runs_to_resume(tmp_path, capsys) -> None:
    _run(tmp_path, "r1", {"seed": 1}, status="**State: must continue** (resume ...)",
         sessions=[{"env_steps": 0, "total_steps": 694800}])
    assert cli.main(["runs", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| r1 |" in out and f"resume r1: ./bihap train --run-dir {tmp_path / 'r1'} --total-steps 694800" in out
    assert cli.main(["runs", "--root", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["state"] == "must continue"
    assert cli.main(["runs", str(tmp_path / "nothing")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    # one unreadable run is reported and the others still listed (exit 1)
    broken = _run(tmp_path, "r2", {"seed": 2})
    (broken / "metrics.csv").write_text("env_steps,success_rate_0.1,success_rate_0.05\n50000,0.1\n")  # half a row
    assert cli.main(["runs", "--root", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "| r1 |" in captured.out and "r2: cannot read it" in captured.err


def test_no_resume_line_while_a_process_runs_it(tmp_path, capsys, monkeypatch) -> None:
    run = _run(tmp_path, "r1", {"seed": 1}, status="**State: must continue**")
    monkeypatch.setattr(run_dirs, "training_processes", lambda: {str(run): [99]})
    assert cli.main(["runs", "--root", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "running (pid 99)" in out and "resume r1" not in out
