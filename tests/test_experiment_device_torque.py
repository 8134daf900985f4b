"""`./bihap experiment device-torque --quick --json`: Tables IV/V over the ROS graph, from the bags.

Reference publisher -> device_bridge -> pty -> device_emulator (real time) -> torque
sensor -> device_bridge -> recorder, one graph per rendering mode; the metrics must come
from the bags. About a minute (2 x 6 tests of 3 s + start-up).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from cli_runner import run_json

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(420)
def test_device_torque_quick_over_the_graph_from_the_bags(tmp_path: Path):
    # a hang bound only (the experiment's own waits are the real checks); the group is killed on a hang
    r = run_json(["experiment", "device-torque", "--quick", "--quiet", "--out", str(tmp_path), "--json", "--allow-dirty"],
                 timeout=400)
    assert r["over_ros_graph"] is True and r["tests_per_row"] == 1
    assert set(r["exit_codes"].values()) == {0}, r["exit_codes"]
    for mode in ("velocity_pid", "feedforward"):
        assert (Path(r["bags"][mode]) / "metadata.yaml").is_file()
    conds = [("sine", 0.015, 8.0), ("sine", 0.015, 16.0), ("sine", 0.03, 8.0), ("sine", 0.03, 16.0),
             ("square", 0.01, 5.0), ("square", 0.02, 5.0)]
    assert [(x["mode"], x["signal"], x["amplitude"], x["omega"]) for x in r["rows"]] == \
        [(m, *c) for m in ("velocity_pid", "feedforward") for c in conds]
    for t in r["per_test"]:
        # the window holds the 500 Hz sensor samples and the 200 Hz commands made it into the bag
        # (half of them: a loaded machine delays the real-time emulator; a lost stream gives ~0)
        lo, hi = t["window_s"]
        assert t["samples"] >= 0.5 * 500 * (hi - lo), t
        assert t["commands_in_window"] >= 0.3 * 200 * (hi - lo), t
        # a window the host stalled in was repeated (at most 3 attempts), and the rejected ones are kept
        assert 1 <= t["attempts"] <= 3 and len(t["rejected"]) == t["attempts"] - 1, t
        if not t["host_stall"]:
            assert t["max_sensor_lag_s"] <= 0.05 and t["max_command_gap_s"] <= 0.05, t
    for row in r["rows"]:
        o = row["ours"]
        keys = ("rmse", "latency") if row["signal"] == "sine" else ("rmse", "overshoot", "rise_time")
        assert set(keys) == set(row["paper"]) and set(keys) <= set(o)
        # the device renders the command: error below twice the amplitude, and the lag well below half
        # the fastest period (0.2 s at 16 rad/s: an inverted or stale stream would show there); a loaded
        # host delays its commands by some tens of ms
        assert 0.0 < o["rmse"] < 2 * row["amplitude"], row  # the paper-mode square rings past A
        stalled = [t for t in r["per_test"] if t["host_stall"] and (t["mode"], t["signal"], t["amplitude"],
                                                                    t["omega"]) == (row["mode"], row["signal"],
                                                                                    row["amplitude"], row["omega"])]
        if not stalled:  # (a window stalled in all three attempts measures the host, not the device)
            assert abs(o["latency"]) < 0.15, row
        assert row["ratio"]["rmse"] == pytest.approx(o["rmse"] / row["paper"]["rmse"])
        if row["signal"] == "square":
            assert math.isfinite(o["rise_time"]) and 0.0 <= o["rise_time"] < 0.2, row
            # Eq. 9 (p_d = A) on a -A -> +A swing vs the per-step overshoot (relative to 2A)
            assert o["overshoot"] > 0.0 and o["step_overshoot"] == pytest.approx(o["overshoot"] / 2, rel=0.35)
    by = {(x["mode"], x["signal"], x["amplitude"]): x["ours"] for x in r["rows"]}
    # the paper's velocity loop rings on square edges far more than the feed-forward mode
    for a in (0.01, 0.02):
        assert by[("velocity_pid", "square", a)]["overshoot"] > by[("feedforward", "square", a)]["overshoot"]
    assert json.loads((tmp_path / "device_torque.json").read_text())["rows"][0]["ours"] == r["rows"][0]["ours"]
