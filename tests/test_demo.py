"""`./bihap demo` runs the whole closed loop, records a bag and writes the report; Ctrl-C leaves a readable bag."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bihap_eval import demo
from bihap_eval.bags.storage import BagReader

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A snapshot of the shipped policy (committed; a `policy ship` during the run cannot change it)."""
    from bihap_policy.policy import SHIPPED_POLICY

    dst = tmp_path_factory.mktemp("ckpt") / "policy.pt"
    shutil.copy(SHIPPED_POLICY, dst)
    return dst


def test_demo_runs_the_closed_loop_and_reports(tmp_path: Path, checkpoint: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --out, like the default out/demo
    out = tmp_path / "demo"
    rc = demo.main(["--out", "demo", "--duration", "6", "--checkpoint", str(checkpoint)])
    assert rc == 0
    text = (out / "report.md").read_text()
    assert "simulated operator" in text
    assert "fit count" in text and "torque" in text
    assert (out / "demo.png").stat().st_size > 1000
    topics = BagReader(out / "bag").topics()
    for t in ("/bihap/object/pose", "/bihap/task/goal", "/bihap/end_effect_target", "/bihap/feedback/command",
              "/bihap/device/torque_sensor", "/bihap/game/score", "/bihap/operator/hand_yaw"):
        assert topics[t].count > 0, t
    res = json.loads((out / "demo.json").read_text())
    assert res["run"]["full_loop"] is True
    assert set(res["run"]["exit_codes"].values()) == {0}
    assert res["results"]["game"]["finished"] is True


def test_demo_ctrl_c_stops_every_node_and_leaves_a_readable_bag(tmp_path: Path, checkpoint: Path):
    out = tmp_path / "demo"
    # its own process group: if the test fails, no node of the demo outlives it
    proc = subprocess.Popen([sys.executable, str(ROOT / "tools" / "commands.py"), "demo", "--out", str(out),
                             "--duration", "60", "--checkpoint", str(checkpoint)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 120
        for line in proc.stdout:  # progress lines say the loop runs
            lines.append(line)
            if line.startswith("[demo]") or time.monotonic() > deadline:
                break
        proc.send_signal(signal.SIGINT)
        # a hang bound only: stopping eight node processes one by one is slow on a loaded machine
        rest, _ = proc.communicate(timeout=150)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = "".join(lines) + rest
    assert proc.returncode == 130, text[-3000:]
    assert "exit 0" in text and "interrupted" in text
    assert (out / "bag" / "metadata.yaml").is_file()
    assert BagReader(out / "bag").topics()["/bihap/object/pose"].count > 0
    assert "Interrupted" in (out / "report.md").read_text()
