"""The tethered stock-parts configuration end to end: the emulated GY-95T and SimpleFOC board
(``python -m bihap_device.stock_emulator``, a real process on two ptys) and ``device_bridge
transport:=stock`` (one bridge, two links), observed through ROS topics.

* /bihap/device/imu at the GY-95T's 200 Hz and /bihap/end_effect_target follow the hand's yaw;
* a feedback torque spins the wheel the other way (DeviceState speed and target);
* the feedback node going quiet: the host watchdog brings the wheel target back to zero.
"""
from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from harness import stamp_to_seconds


@pytest.fixture
def stock_parts(tmp_path):
    imu, foc = tmp_path / "imu", tmp_path / "foc"
    proc = subprocess.Popen([sys.executable, "-m", "bihap_device.stock_emulator", "--gy95t-link", str(imu),
                             "--simplefoc-link", str(foc), "--yaw-rate", "0.4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline().split() for _ in range(2)]
        assert [x[:2] for x in lines] == [["GY95T", "PTY"], ["SIMPLEFOC", "PTY"]], lines
        yield imu, foc
    finally:
        proc.terminate()
        try:
            assert proc.wait(30.0) == 0  # a hang bound
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            proc.stdout.close()
            proc.stderr.close()
    assert not imu.exists() and not foc.exists()  # links removed on SIGTERM


def test_stock_parts_through_one_bridge(launch_node, probe, stock_parts):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Imu

    from bihap_device import quaternion as qt
    from bihap_msgs.msg import DeviceState, FeedbackCommand

    imu_url, foc_url = stock_parts
    launch_node("bihap_device", "device_bridge",
                params={"transport": "stock", "imu_url": str(imu_url), "motor_url": str(foc_url)})
    imu_log = probe.subscribe("/bihap/device/imu", Imu, qos=1000)
    target_log = probe.subscribe("/bihap/end_effect_target", PoseStamped, qos=100)
    state_log = probe.subscribe("/bihap/device/state", DeviceState, qos=100)
    diag_log = probe.subscribe("/diagnostics", DiagnosticArray, qos=100)
    imu_log.wait_for(200, timeout=30.0)
    n0 = len(imu_log)
    imu = imu_log.wait_for(n0 + 200, timeout=10.0)[n0:]
    stamps = [stamp_to_seconds(m.header.stamp) for m in imu]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    print(f"IMU through the stock bridge: {rate:.1f} Hz (header stamps)")
    assert rate == pytest.approx(200.0, rel=0.1)
    assert imu[-1].linear_acceleration.z == pytest.approx(9.81, abs=0.3)
    # EF_t follows the hand's yaw (0.4 rad/s), recentred at the first sample
    t0 = target_log.wait_for(5, timeout=10.0)[-1]
    time.sleep(1.0)
    t1 = target_log.wait_for(len(target_log) + 5, timeout=10.0)[-1]
    dyaw = qt.yaw((t1.pose.orientation.x, t1.pose.orientation.y, t1.pose.orientation.z, t1.pose.orientation.w)) - \
        qt.yaw((t0.pose.orientation.x, t0.pose.orientation.y, t0.pose.orientation.z, t0.pose.orientation.w))
    dt = stamp_to_seconds(t1.header.stamp) - stamp_to_seconds(t0.header.stamp)
    assert dyaw / dt == pytest.approx(0.4, abs=0.1)
    # and follows the emulated hand (0.4 rad/s) within 0.5 deg over that second, against its own stamps
    window = [m for m in target_log.snapshot()
              if stamp_to_seconds(t0.header.stamp) <= stamp_to_seconds(m.header.stamp) <= stamp_to_seconds(t1.header.stamp)]
    ts = np.array([stamp_to_seconds(m.header.stamp) for m in window])
    ys = np.unwrap([qt.yaw((m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w))
                    for m in window])
    spread = float(np.degrees(np.ptp(ys - 0.4 * ts)))
    print(f"EF_t vs the emulated hand: {spread:.3f} deg over {len(window)} targets")
    assert len(window) > 50 and spread < 0.5
    assert state_log.wait_for(1, timeout=10.0)[-1].connected

    # +5 mN*m on the body for ~0.6 s: the wheel target runs negative, the board follows
    pub = probe.publisher("/bihap/feedback/command", FeedbackCommand, wait_for_subscribers=1, timeout=20.0)
    msg = FeedbackCommand()
    msg.torque = 0.005
    timer = probe.node.create_timer(0.02, lambda: pub.publish(msg))
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        s = state_log.wait_for(len(state_log) + 1, timeout=5.0)[-1]
        if s.flywheel_speed < -20.0 and s.flywheel_speed_target < -20.0:
            break
    assert s.flywheel_speed < -20.0 and s.flywheel_speed_target < -20.0, s
    assert s.connected and s.commands_sent > 0
    # the feedback node goes quiet: the host watchdog ramps the target to zero
    probe.node.destroy_timer(timer)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        s = state_log.wait_for(len(state_log) + 1, timeout=5.0)[-1]
        if s.flywheel_speed_target == 0.0 and abs(s.flywheel_speed) < 5.0:
            break
    assert s.flywheel_speed_target == 0.0 and abs(s.flywheel_speed) < 5.0, s
    assert s.watchdog_trips >= 1
    # ... and /diagnostics says how long it took: M0 within the watchdog time of the last fresh
    # torque (bridge clock; 0.75 s of slack for a command loop woken late on a busy machine: a
    # watchdog that never fires fails watchdog_trips above, this bounds one that fires late)
    values = {}
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and not np.isfinite(float(values.get("watchdog_reaction_s", "nan"))):
        msg = diag_log.wait_for(len(diag_log) + 1, timeout=5.0)[-1]
        for status in msg.status:
            if status.name.endswith("bihap_device: link"):
                values = {kv.key: kv.value for kv in status.values}
    reaction, budget = float(values["watchdog_reaction_s"]), float(values["watchdog_time_s"])
    print(f"stock watchdog: M0 {reaction:.3f} s after the last fresh torque (watchdog time {budget:.3f} s)")
    assert 0.0 < reaction <= budget + 0.75


def test_a_bad_transport_or_stock_parameter_stops_the_bridge_with_one_line():
    import os

    from harness import resolve_executable

    exe = str(resolve_executable("bihap_device", "device_bridge"))
    for args, needle in ((["-p", "transport:=carrier"], "transport = 'carrier': allowed 'bihap' or 'stock'"),
                         (["-p", "transport:=stock", "-p", "imu_rate:=75.0"], "imu_rate = 75.0: one of")):
        proc = subprocess.run([exe, "--ros-args", *args], capture_output=True, text=True, timeout=60,
                              env=dict(os.environ))
        lines = [x for x in proc.stderr.splitlines() if x.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0], (proc.returncode, proc.stderr)
