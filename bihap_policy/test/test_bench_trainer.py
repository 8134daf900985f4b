"""scripts/bench_trainer.py (issue 12, where the trainer's time goes): the ceilings follow from the
per-piece costs, and a tiny run measures every piece of a real env step and update."""
from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def bench(load_script):
    return load_script("bench_trainer")


def test_the_slower_side_bounds_the_trainer(bench) -> None:
    costs = {"env_step_ms": 2.0, "act_ms": 0.5, "sample_ms": 1.0, "update_ms": 49.0}
    c = bench.ceilings(costs, 0.1)
    assert c["worker_steps_per_s"] == pytest.approx(400.0)
    assert c["learner_steps_per_s"] == pytest.approx(200.0)  # 1 / (0.1 x 50 ms)
    assert c["trainer_steps_per_s"] == pytest.approx(200.0) and c["bound_by"] == "learner"
    assert c["learner_ms_per_update_for_target"] == pytest.approx(10.0)
    assert c["workers_for_target"] == pytest.approx(2.5)
    fast_learner = bench.ceilings({**costs, "update_ms": 4.0}, 0.1)
    assert fast_learner["bound_by"] == "rollout worker" and fast_learner["trainer_steps_per_s"] == pytest.approx(400.0)


def test_a_tiny_run_measures_every_piece(bench, capsys) -> None:
    assert bench.main(["--steps", "100", "--updates", "5", "--batch", "32", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["env"] == "HandManipulateBlockRotateZ-v1" and out["n_substeps"] == 20
    for k in ("env_step_ms", "mujoco_ms", "act_ms", "sample_ms", "update_ms", "machine_core_steps_per_s"):
        assert out[k] > 0.0, k
    # (MuJoCo's substeps are timed separately from the env step: on a loaded machine either can be
    # the slower, so only their difference is asserted)
    assert out["python_ms"] == pytest.approx(out["env_step_ms"] - out["mujoco_ms"])
    with pytest.raises(SystemExit):
        bench.main(["--steps", "10"])
