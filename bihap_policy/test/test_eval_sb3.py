"""scripts/eval_sb3.py: a train_sb3.py model measured by policy eval's code (same keys, the
breakdown by required rotation), and clear errors for a missing model or config."""
from __future__ import annotations

import json

import pytest


def test_a_tiny_tqc_run_is_measured_like_our_policies(load_script, tmp_path, capsys) -> None:
    sb3, ev = load_script("train_sb3"), load_script("eval_sb3")
    run = tmp_path / "tqc"
    assert sb3.main(["--run-dir", str(run), "--algo", "tqc", "--total-steps", "200", "--eval-every-steps", "1000",
                     "--eval-episodes", "2", "--seed", "3", "--quiet", "--set", "learning_starts=100", "batch_size=16",
                     "buffer_size=2000", "net_arch=[16,16]", "n_quantiles=5"]) == 0
    capsys.readouterr()
    assert ev.main(["--model", str(run / "last.zip"), "--episodes", "4", "--envs", "2", "--seed", "9000000",
                    "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["episodes"] == 4 and out["seed_block"] == "other" and out["env_steps"] == 200
    assert sum(b["episodes"] for b in out["by_required_rotation"]) == 4
    for k in ("success_rate_0.1", "success_rate_0.05", "drop_rate"):
        lo, hi = out[k + "_ci95"]
        assert lo <= out[k] <= hi
    assert ev.main(["--model", str(tmp_path / "nothing.zip")]) == 2
    (tmp_path / "lonely").mkdir()
    (tmp_path / "lonely" / "m.zip").write_bytes(b"")
    assert ev.main(["--model", str(tmp_path / "lonely" / "m.zip")]) == 2
    assert "config.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ev.main(["--model", "x.zip", "--episodes", "0"])
