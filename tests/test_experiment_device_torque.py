"""`./bihap experiment device-torque --quick --json`: Tables IV/V over the ROS graph, from the bags.

Reference publisher -> device_bridge -> pty -> device_emulator (real time, the paper-calibrated
device behind the emulated Wi-Fi link) -> torque sensor -> device_bridge -> recorder, one graph per
rendering mode; the metrics must come from the bags. About a minute (2 x 6 tests of 3 s + start-up).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from cli_runner import run_json

from bihap_device import calibration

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
            assert t["max_sensor_lag_s"] <= 0.15 and t["max_command_gap_s"] <= 0.05, t
    by = {(x["mode"], x["signal"], x["amplitude"], x["omega"]): x["ours"] for x in r["rows"]}
    stalled = {(t["mode"], t["signal"], t["amplitude"], t["omega"]) for t in r["per_test"] if t["host_stall"]}
    assert r["device"]["emulated"] and r["device"]["plant"].startswith("paper")
    for row in r["rows"]:
        key = (row["mode"], row["signal"], row["amplitude"], row["omega"])
        o, a = row["ours"], row["amplitude"]
        keys = ("rmse", "latency") if row["signal"] == "sine" else ("rmse", "overshoot", "rise_time")
        assert set(keys) == set(row["paper"]) and set(keys) <= set(o)
        assert row["ratio"]["rmse"] == pytest.approx(o["rmse"] / row["paper"]["rmse"])
        if row["signal"] == "sine":
            # the device renders the command: better than a motionless wheel (RMSE A/sqrt 2) where it can
            # (our mode; the paper's where the sine's slope A ω stays within its torque slew), and never
            # inverted (RMSE sqrt 2 A) even where the slew flattens the sine
            unslewed = row["mode"] == "feedforward" or a * row["omega"] <= calibration.PAPER_TORQUE_SLEW
            assert 0.0 < o["rmse"] < (a / math.sqrt(2) if unslewed else math.sqrt(2) * a), row
            if key not in stalled:  # (a window stalled in all three attempts measures the host)
                assert 0.0 < o["latency"] < 0.15, row
                if row["mode"] == "feedforward":  # the emulated Wi-Fi link delays every sign change
                    assert calibration.WIFI_DELAY_S <= o["crossing_delay"] < 0.05, row
        else:
            assert 0.0 < o["rmse"] < 2 * a and math.isfinite(o["rise_time"]), row
    # the paper's mode slews its torque (rise time in proportion to the step); ours does not. (Not on
    # the A = 0.02 square for ours: that swing uses the calibrated device's whole 12 V at its extremes,
    # so a few rad/s of re-centring error or command jitter decide whether an edge saturates.)
    sq = [(m, "square", a, 5.0) for m in ("velocity_pid", "feedforward") for a in (0.01, 0.02)]
    if not stalled & set(sq):
        pid = [by[("velocity_pid", "square", a, 5.0)]["rise_time"] for a in (0.01, 0.02)]
        ff = by[("feedforward", "square", 0.01, 5.0)]["rise_time"]
        # (a feed-forward path that slewed like the paper's mode would rise in about pid[0]: 0.8 of the
        # 2 A step at 0.172 N*m/s is 0.093 s, 0.11 s measured; ours is ~0.02 s on an idle machine,
        # 0.06 s seen loaded: 0.75 pid[0] ~ 0.08 s keeps both sides' margins)
        assert pid[1] > 1.5 * pid[0] and ff < 0.75 * pid[0], (pid, ff)
    assert json.loads((tmp_path / "device_torque.json").read_text())["rows"][0]["ours"] == r["rows"][0]["ours"]
