"""reference_generator over real topics: the published EF_t yaw is the formula at the stamp."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from harness import GraphProbe, HarnessError, NodeLauncher, stamp_to_seconds

from bihap_common.angles import yaw_from_quaternion
from bihap_eval.reference.waveforms import ReferenceConfig, reference_yaw

TOPIC = "/bihap/end_effect_target"
ROOT = Path(__file__).resolve().parent.parent


def yaw_of(msg) -> float:
    q = msg.pose.orientation
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def assert_matches_formula(msgs, config: ReferenceConfig, origin_s: float, tol: float = 1e-6):
    """Every message's yaw equals θ(stamp - origin); orientation is a pure unit z rotation."""
    assert msgs, "no messages"
    worst = 0.0
    for m in msgs:
        q = m.pose.orientation
        assert q.x == 0.0 and q.y == 0.0
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, abs_tol=1e-12)
        expected = reference_yaw(stamp_to_seconds(m.header.stamp) - origin_s, config)
        # the quaternion round trip wraps to (-pi, pi]; the amplitudes here stay inside
        worst = max(worst, abs(yaw_of(m) - expected))
    assert worst < tol, f"max |yaw - formula| = {worst}"


def _without_resends(msgs: list) -> list:
    """``msgs`` without the late-reader resends: a resend repeats the message before it exactly."""
    out = []
    for m in msgs:
        if out and m.header.stamp == out[-1].header.stamp:
            assert m.pose == out[-1].pose, "a repeated stamp with another target"
            continue
        out.append(m)
    return out


def test_sine_per_step_on_wall_time(launch_node: NodeLauncher, probe: GraphProbe):
    config = ReferenceConfig(waveform="sine", amplitude=0.5, omega=0.1, time_base="step")
    origin = time.time()
    node = launch_node("bihap_eval", "reference_generator", params={
        "waveform": "sine", "amplitude": 0.5, "omega": 0.1, "time_base": "step",
        "rate": 50.0, "time_origin": origin, "frame_id": "hand"})
    msgs = probe.wait_for_messages(TOPIC, _pose(), n=40, timeout=20.0)
    assert node.is_running()
    assert all(m.header.frame_id == "hand" for m in msgs)
    assert_matches_formula(msgs, config, origin)
    stamps = [stamp_to_seconds(m.header.stamp) for m in msgs]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "stamps must increase"
    # the period on the node's clock: the median interval (a stall of the node on a loaded machine
    # drops ticks, which lengthens the mean, not the median); the 25 Hz default would give 0.04 s
    median_dt = float(np.median(np.diff(stamps)))
    assert 0.75 / 50.0 < median_dt < 1.5 / 50.0, f"median period {median_dt} s at rate 50 Hz"
    # the waveform moves: 40 messages at 50 Hz span 0.8 s = 20 steps = 2 rad of phase
    yaws = [yaw_of(m) for m in msgs]
    assert max(yaws) - min(yaws) > 0.1


def test_square_per_second(launch_node: NodeLauncher, probe: GraphProbe):
    config = ReferenceConfig(waveform="square", amplitude=0.25, omega=2 * math.pi, time_base="second")
    origin = time.time()
    launch_node("bihap_eval", "reference_generator", params={
        "waveform": "square", "amplitude": 0.25, "omega": 2 * math.pi, "time_base": "second",
        "rate": 40.0, "time_origin": origin})
    # 1 Hz square: within 1.2 s of messages both levels appear
    msgs = probe.wait_for_messages(TOPIC, _pose(), n=50, timeout=20.0)
    assert_matches_formula(msgs, config, origin)
    levels = {round(yaw_of(m), 9) for m in msgs}
    assert {0.25, -0.25} <= levels, levels


def test_sim_time_one_target_per_control_step(launch_node: NodeLauncher, probe: GraphProbe):
    """With use_sim_time and /clock advanced by dt = 0.04 s, the message of step k is A sin(ω k).

    Publishing starts at the first clock tick the node receives (the first one may be lost: see
    below); from then on there is exactly one message per control step, never ahead of the clock
    (a message repeated unchanged is the late-reader resend of a stalled stream).
    """
    from rosgraph_msgs.msg import Clock

    log = probe.subscribe(TOPIC, _pose())
    launch_node("bihap_eval", "reference_generator", params={
        "use_sim_time": True, "waveform": "sine", "amplitude": 0.25, "omega": 0.1,
        "time_base": "step", "rate": 25.0, "time_origin": 0.0})
    # the first targets answer the first ticks: match the target reader before the /clock
    # publisher exists (the node's writer matches it independently; this makes it the earlier event)
    probe.wait_for_subscription_match(log, timeout=20.0)
    clock = probe.publisher("/clock", Clock, wait_for_subscribers=1, timeout=20.0)
    for k in range(1, 25):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(k * 40_000_000, 1_000_000_000)
        clock.publish(msg)

        def at_step(m, k=k) -> bool:
            return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == k * 40_000_000

        if k == 1:
            # tick 1 may be lost (a best-effort /clock reader, rclpy's, that our writer counts
            # may not have matched us back yet), so no message to wait for: a service round trip
            # through the node's executor says the tick was taken if it came; tick 2 must not
            # overwrite it in the node's depth-1 /clock queue
            probe.get_parameters("reference_generator", ["rate"], timeout=30.0)
        else:  # from tick 2 on every tick is answered (an answer to tick 1 comes before it)
            log.wait_for(1, 30.0, predicate=at_step)
    msgs = _without_resends(log.snapshot())
    steps = [round(stamp_to_seconds(m.header.stamp) / 0.04) for m in msgs]
    assert steps and steps[0] in (1, 2), steps
    assert steps == list(range(steps[0], 25)), steps
    for k, m in zip(steps, msgs):
        assert yaw_of(m) == pytest.approx(0.25 * math.sin(0.1 * k), abs=1e-9), k


def test_lead_periods_publish_the_next_step_s_target_at_this_step_s_tick(launch_node: NodeLauncher,
                                                                          probe: GraphProbe):
    """lead_periods = 1: at the tick of step k the node publishes θ(k + 1), stamped step k + 1; a
    tick it never saw (step 6 here, then steps 9 and 10 in a row) is caught up at the next one, so no
    step lacks its target."""
    from rosgraph_msgs.msg import Clock

    log = probe.subscribe(TOPIC, _pose())
    launch_node("bihap_eval", "reference_generator", params={
        "use_sim_time": True, "waveform": "sine", "amplitude": 0.25, "omega": 0.1,
        "time_base": "step", "rate": 25.0, "time_origin": 0.0, "lead_periods": 1})
    probe.wait_for_subscription_match(log, timeout=20.0)
    clock = probe.publisher("/clock", Clock, wait_for_subscribers=1, timeout=20.0)
    for k in (1, 2, 3, 4, 5, 7, 8, 11, 12, 13):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(k * 40_000_000, 1_000_000_000)
        clock.publish(msg)
        if k == 1:  # (tick 1 may be lost: see the test above)
            probe.get_parameters("reference_generator", ["rate"], timeout=30.0)
        else:  # the answer to tick k is stamped k + 1 (nothing of step k + 1 exists yet)
            log.wait_for(1, 30.0, predicate=lambda m, k=k: round(stamp_to_seconds(m.header.stamp) / 0.04) == k + 1)
    msgs = _without_resends(log.snapshot())
    steps = [round(stamp_to_seconds(m.header.stamp) / 0.04) for m in msgs]
    assert steps and steps[0] in (2, 3) and steps == list(range(steps[0], 15)), steps
    for k, m in zip(steps, msgs):
        assert yaw_of(m) == pytest.approx(0.25 * math.sin(0.1 * k), abs=1e-9), k


def test_a_reader_that_matches_after_a_stalled_target_still_gets_it(launch_node: NodeLauncher,
                                                                   probe: GraphProbe):
    """A lockstep graph's clock waits for the policy, and the policy for its target: a policy whose
    EF_t reader matched after the first target went out must still get that target (the CI
    failure of the policy+sim loop at c51058a: the sim stepped on without it, another episode)."""
    from rosgraph_msgs.msg import Clock

    launch_node("bihap_eval", "reference_generator", params={
        "use_sim_time": True, "waveform": "constant", "offset": 0.3, "amplitude": 0.0, "time_origin": 0.0})
    first = probe.subscribe(TOPIC, _pose())
    probe.wait_for_subscription_match(first, timeout=20.0)
    clock = probe.publisher("/clock", Clock, wait_for_subscribers=1, timeout=20.0)
    msg = Clock()
    msg.clock.nanosec = 40_000_000
    deadline = time.monotonic() + 30.0
    while not first.snapshot():  # one tick (sent again while it may be lost), then the clock stands still
        assert time.monotonic() < deadline, "no target for the first tick"
        clock.publish(msg)
        try:
            first.wait_for(1, 0.2)
        except HarnessError:  # not yet: send the tick again
            pass
    late = probe.log_type()  # a reader of its own (subscribe() would give `first` again), matched after
    late.subscription = probe.node.create_subscription(_pose(), TOPIC, late.append, 10)
    got = late.wait_for(1, 30.0)[0]
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (0, 40_000_000)
    assert yaw_of(got) == pytest.approx(0.3, abs=1e-9)


def test_parameters_change_and_invalid_values_are_rejected(launch_node: NodeLauncher,
                                                            probe: GraphProbe):
    launch_node("bihap_eval", "reference_generator", params={"rate": 50.0, "time_origin": 0.0})
    probe.wait_for_messages(TOPIC, _pose(), n=1, timeout=20.0)
    bad = probe.set_parameters("reference_generator", {"waveform": "triangle"})
    assert not bad[0].successful and "waveform" in bad[0].reason
    bad = probe.set_parameters("reference_generator", {"rate": -3.0})
    assert not bad[0].successful
    ok = probe.set_parameters("reference_generator", {"waveform": "constant", "amplitude": 0.3})
    assert all(r.successful for r in ok)
    # after the change every new message is the constant 0.3 rad
    msgs = probe.wait_for_messages(TOPIC, _pose(), n=5, timeout=30.0,
                                   predicate=lambda m: abs(yaw_of(m) - 0.3) < 1e-9)
    assert len(msgs) >= 5
    values = probe.get_parameters("reference_generator", ["waveform", "amplitude", "rate"])
    assert values == {"waveform": "constant", "amplitude": 0.3, "rate": 50.0}


def test_invalid_startup_parameter_exits_with_a_clear_error(launch_node: NodeLauncher):
    node = launch_node("bihap_eval", "reference_generator", params={"waveform": "triangle"},
                       expected_exit={2})
    rc = node.wait(timeout=30.0)
    assert rc == 2
    assert "waveform must be one of" in node.output()
    assert "Traceback" not in node.output()


def test_diagnostics_report_ok(launch_node: NodeLauncher, probe: GraphProbe):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    launch_node("bihap_eval", "reference_generator", params={"rate": 20.0})

    def ok_status(arr) -> bool:
        return any(s.name.startswith("reference_generator") and s.level == DiagnosticStatus.OK
                   for s in arr.status)

    # the second OK report: the first may cover the node's start-up (timers created before
    # it spun), which on a loaded machine publishes less than a whole period's worth
    arrays = probe.wait_for_messages("/diagnostics", DiagnosticArray, n=2, timeout=30.0,
                                     predicate=ok_status)
    values = {kv.key: kv.value for kv in arrays[1].status[0].values}
    assert values["topic"] == TOPIC
    assert float(values["rate_measured_hz"]) > 5.0


def test_bihap_run_resolves_and_passes_ros_args(launch_node: NodeLauncher, probe: GraphProbe):
    """`./bihap run PKG EXE --ros-args -p ...` runs the node and SIGINT reaches it (exit 0)."""
    proc = launch_node.command(
        [str(ROOT / "bihap"), "run", "bihap_eval", "reference_generator", "--ros-args",
         "-p", "waveform:=constant", "-p", "amplitude:=-0.2", "-p", "rate:=30.0"],
        label=("bihap", "run"))
    msgs = probe.wait_for_messages(TOPIC, _pose(), n=3, timeout=30.0)
    assert all(abs(yaw_of(m) + 0.2) < 1e-9 for m in msgs)
    assert proc.stop() == 0, proc.output()


def _pose():
    from geometry_msgs.msg import PoseStamped

    return PoseStamped
