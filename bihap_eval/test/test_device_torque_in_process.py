"""The device-torque experiment's in-process core (the emulator through the wire protocol)."""

import json
import math

import numpy as np
import pytest

from bihap_device import protocol as p
from bihap_eval import metrics as m
from bihap_eval.experiments import device_torque as te


def test_metrics_on_known_signals():
    t = np.arange(0.0, 4 * math.pi / 8.0 * 2, 0.002)
    d = np.sin(8.0 * t)
    assert m.rmse(d, d) == 0.0
    assert m.rmse(d + 0.1, d) == pytest.approx(0.1)
    lagged = np.sin(8.0 * (t - 0.01))
    assert m.latency(t, lagged, d) == pytest.approx(0.01, abs=1e-3)
    assert m.latency(t, np.sin(8.0 * (t + 0.01)), d) == pytest.approx(-0.01, abs=1e-3)
    assert m.overshoot(1.2 * d, 1.0) == pytest.approx(20.0, abs=0.1)
    square = np.where(t < 0.5, 0.0, 1.0)
    ramp = np.clip((t - 0.5) / 0.1, 0.0, 1.0)  # reaches 90 % 0.09 s after the edge
    assert m.rise_time(t, ramp, square) == pytest.approx(0.09, abs=0.003)
    with pytest.raises(ValueError):
        m.rmse([1.0], [1.0, 2.0])


def test_reference_signals():
    assert te.reference("sine", 0.015, 8.0, math.pi / 16) == pytest.approx(0.015)
    assert te.reference("square", 0.01, 5.0, 0.1) == 0.01
    assert te.reference("square", 0.01, 5.0, 0.7) == -0.01
    with pytest.raises(ValueError):
        te.reference("triangle", 1.0, 1.0, 0.0)
    assert te.reference("square", 0.01, 5.0, 0.0) == 0.0  # sgn(0) = 0


def test_analysis_window_is_whole_periods_after_settling():
    start, end = te.analysis_window(8.0, 5.0, 1)
    period = 2 * math.pi / 8.0
    assert start == pytest.approx(period) and (end - start) / period == pytest.approx(5.0)
    with pytest.raises(ValueError):
        te.analysis_window(1.0, 5.0, 1)


def test_run_device_torque_rows_for_both_modes():
    rows = te.run_device_torque(tests=2, seed=3, conditions=[("sine", 0.015, 16.0), ("square", 0.01, 5.0)])
    assert len(rows) == 2 * 2 * 2
    assert {r["mode"] for r in rows} == {"velocity_pid", "feedforward"}
    for r in rows:
        json.dumps(r)
        assert all(math.isfinite(v) for v in r["metrics"].values())
        assert r["samples"] > 500 and r["paper"] is not None
        if r["signal"] == "square":
            assert {"overshoot", "rise_time", "overshoot_filtered"} <= set(r["metrics"])
    # different seeds -> different noise -> different numbers (nothing hard-coded)
    a, b = [r["metrics"]["rmse"] for r in rows[:2]]
    assert a != b


def test_the_same_seed_reproduces_the_same_rows():
    kw = dict(modes=[p.MODE_FEEDFORWARD], tests=1, seed=4, conditions=[("sine", 0.03, 16.0)])
    assert te.run_device_torque(**kw) == te.run_device_torque(**kw)


def test_link_delay_shows_up_as_latency():
    cond = [("sine", 0.015, 8.0)]
    base = te.run_device_torque([p.MODE_FEEDFORWARD], 1, 0, conditions=cond)[0]["metrics"]["latency"]
    late = te.run_device_torque([p.MODE_FEEDFORWARD], 1, 0, conditions=cond,
                                link_delay_s=0.02)[0]["metrics"]["latency"]
    assert late - base == pytest.approx(0.02, abs=0.003)


def test_feedforward_mode_tracks_a_sine_better_than_the_paper_pid():
    pid = te.run_trial("sine", 0.015, 16.0, p.MODE_VELOCITY_PID, seed=1, duration_s=2.0)
    ff = te.run_trial("sine", 0.015, 16.0, p.MODE_FEEDFORWARD, seed=1, duration_s=2.0)

    def rmse(r):
        return float(np.sqrt(np.mean((r.measured - r.desired) ** 2)))

    assert rmse(ff) < rmse(pid)
    assert rmse(ff) < 0.003


def test_a_test_window_the_host_stalled_in_is_named_for_a_repeat():
    plan = te.TorqueTestPlan("velocity_pid", "sine", 0.015, 8.0, 0, 3.0)
    lo, hi = plan.window
    plan.live_samples = int(500 * (hi - lo))
    plan.max_gap_s, plan.max_sensor_lag_s = 0.006, 0.004
    assert plan.stall() == ""  # a clean 200 Hz stream with every sensor sample on time
    plan.max_gap_s = te.STALL_RETRY_S + 0.01
    assert "command gap" in plan.stall()
    plan.max_gap_s, plan.max_sensor_lag_s = 0.006, te.LAG_RETRY_S - 0.01  # read bursts: not a stall
    assert plan.stall() == ""
    plan.max_gap_s, plan.max_sensor_lag_s = 0.006, 0.5  # the link went silent: samples arrive late
    assert "late" in plan.stall()
    plan.max_sensor_lag_s, plan.live_samples = 0.004, 127  # the bridge dropped the link: samples lost
    assert "sensor samples" in plan.stall()
    assert te.MAX_ATTEMPTS >= 2
    # all attempts stalled: the one with enough samples and the shortest stall is analysed
    plan.t0_ns = 1
    plan.reject_attempt(plan.stall())
    plan.t0_ns, plan.live_samples, plan.max_sensor_lag_s = 2, int(500 * (hi - lo)), te.LAG_RETRY_S + 0.03
    plan.reject_attempt(plan.stall())
    plan.t0_ns, plan.live_samples, plan.max_sensor_lag_s = 3, int(500 * (hi - lo)), 0.3
    plan.keep_least_stalled()
    assert plan.t0_ns == 2 and plan.max_sensor_lag_s == te.LAG_RETRY_S + 0.03 and "late" in plan.stall()
    assert sorted(a["t0_ns"] for a in plan.rejected) == [1, 3]


@pytest.mark.parametrize("delay_s", [0.0, 0.00525, 0.0123])
def test_a_link_delay_off_the_firmware_tick_delays_the_rendered_torque(delay_s):
    # a frame acts at the first firmware tick at or after its arrival: any delay ends, and shows as lag
    tr = te.run_trial("sine", 0.015, 8.0, p.MODE_VELOCITY_PID, duration_s=2.0, link_delay_s=delay_s)
    base = te.run_trial("sine", 0.015, 8.0, p.MODE_VELOCITY_PID, duration_s=2.0)
    lag = m.latency(tr.t, tr.measured, tr.desired) - m.latency(base.t, base.measured, base.desired)
    assert lag == pytest.approx(delay_s, abs=0.0015)
