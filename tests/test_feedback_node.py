"""feedback_node over real topics: scripted object pose + goal -> expected commands.

Each test starts the node as a process in its own ROS domain (fixtures in
tests/conftest.py) and drives it from a probe node. Inputs are re-published at
25 Hz by a probe timer (the stimulus, like the sim would); every check waits on
the messages it expects.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest
from harness import stamp_to_seconds

TORQUE_LIMIT = 0.03
INPUT_TIMEOUT = 0.2
RATE_HZ = 25.0
#: bound on a wait for an expected message: only a hang takes this long (a loaded 2-core CI
#: machine may take seconds where an idle one takes a control period)
WAIT = 30.0
FAR, REACHED, UNKNOWN, FAILURE = 3, 1, 0, 5  # bihap_msgs/TaskState
OK, WARN = b"\x00", b"\x01"  # diagnostic_msgs/DiagnosticStatus levels (a byte)

# Deterministic torques: no washout (a constant command stays), no stall alerts.
BASE_PARAMS = {
    "rate_hz": RATE_HZ,
    "input_timeout": INPUT_TIMEOUT,
    "torque_limit": TORQUE_LIMIT,
    "washout_time_constant": 0.0,
    "stall_hold_time": 600.0,
}


def _msgs():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from bihap_msgs.msg import DeviceState, FeedbackCommand, FeedbackState, HandObservation

    return DeviceState, FeedbackCommand, FeedbackState, HandObservation, DiagnosticArray, PoseStamped


def _pose(yaw: float, nan: bool = False) -> Any:
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "world"
    m.pose.orientation.z = math.sin(yaw / 2.0)
    m.pose.orientation.w = math.nan if nan else math.cos(yaw / 2.0)
    return m


class Stimulus:
    """Re-publishes the scripted inputs at 25 Hz from the probe's executor thread."""

    def __init__(self, probe, topics: dict[str, Any], unsubscribed: frozenset[str] = frozenset()) -> None:
        self.values: dict[str, Any] = {}
        #: per topic, wall time (ns, the nodes' clock) just before the latest publish, and
        #: before the first publish of the value set last
        self.last_sent_ns: dict[str, int] = {}
        self.first_sent_ns: dict[str, int] = {}
        self._fresh: set[str] = set()
        self._lock = threading.Lock()
        self._pubs = {}
        for topic, msg_type in topics.items():
            self._pubs[topic] = probe.publisher(topic, msg_type,
                                                wait_for_subscribers=0 if topic in unsubscribed else 1)
        self._timer = probe.node.create_timer(1.0 / 25.0, self._tick)

    def set(self, topic: str, msg: Any | None) -> None:
        """Publish ``msg`` on ``topic`` from now on (None: stop publishing it)."""
        with self._lock:  # a tick publishes the old value or the new one, never half of a change
            if msg is None:
                self.values.pop(topic, None)
            else:
                self.values[topic] = msg
                self._fresh.add(topic)

    def _tick(self) -> None:
        with self._lock:
            for topic, msg in list(self.values.items()):
                sent_ns = time.time_ns()
                if topic in self._fresh:
                    self._fresh.discard(topic)
                    self.first_sent_ns[topic] = sent_ns
                self._pubs[topic].publish(msg)
                self.last_sent_ns[topic] = sent_ns


def _start(launch_node, probe, params=None):
    DeviceState, FeedbackCommand, FeedbackState, HandObservation, DiagnosticArray, PoseStamped = _msgs()
    node = launch_node("bihap_feedback", "feedback_node", params={**BASE_PARAMS, **(params or {})})
    cmds = probe.subscribe("/bihap/feedback/command", FeedbackCommand)
    states = probe.subscribe("/bihap/feedback/state", FeedbackState)
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    stim = Stimulus(probe, {
        "/bihap/object/pose": PoseStamped,
        "/bihap/task/goal": PoseStamped,
        "/bihap/end_effect_target": PoseStamped,
        "/bihap/device/state": DeviceState,
        "/bihap/hand/observation": HandObservation,
    }, unsubscribed=frozenset({"/bihap/end_effect_target"}) if (params or {}).get("goal_fallback_to_target") is False
       else frozenset())
    return node, cmds, states, diags, stim


def _wait_new(log, start: int, predicate, timeout: float):
    """The first message after index ``start`` that matches ``predicate``."""
    deadline = time.monotonic() + timeout
    while True:
        msgs = log.snapshot()
        for m in msgs[start:]:
            if predicate(m):
                return m
        left = deadline - time.monotonic()
        if left <= 0:
            tail = [(round(m.torque, 5), m.task_state.state) for m in msgs[-5:]] if msgs and \
                hasattr(msgs[-1], "torque") else msgs[-1:]
            raise AssertionError(f"no matching message within {timeout} s; last: {tail}")
        log.wait_for(len(msgs) + 1, left)


def test_scripted_pose_and_goal_produce_the_expected_commands(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe)
    cmds.wait_for(1, WAIT)  # the node is up and publishing
    first = cmds.snapshot()[0]
    assert first.torque == 0.0 and first.task_state.state == UNKNOWN  # no inputs yet

    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    m = _wait_new(cmds, 0, lambda m: m.task_state.state == FAR, WAIT)
    assert m.torque == pytest.approx(TORQUE_LIMIT)     # e = +0.5 rad: saturated, sign of e
    assert m.vibration_amplitude == 0.0 and m.vibration_frequency == 0.0
    st = _wait_new(states, 0, lambda s: s.task_state.state == FAR, WAIT)
    assert st.inputs_valid and st.error == pytest.approx(0.5, abs=1e-9)
    assert st.theta_s < st.theta_n and 0.0 < st.workload < 1.0
    assert st.torque == pytest.approx(TORQUE_LIMIT) and st.torque_unlimited > st.torque

    n = len(cmds)
    stim.set("/bihap/task/goal", _pose(0.01))           # within theta_s: target reached
    m = _wait_new(cmds, n, lambda m: m.task_state.state == REACHED, WAIT)
    assert m.torque == 0.0 and m.vibration_amplitude == 0.0

    n = len(cmds)
    stim.set("/bihap/task/goal", _pose(-0.5))           # e = -0.5 rad: torque flips sign
    m = _wait_new(cmds, n, lambda m: m.task_state.state == FAR, WAIT)
    assert m.torque == pytest.approx(-TORQUE_LIMIT)

    # Every command is bounded.
    assert all(abs(c.torque) <= TORQUE_LIMIT and 0.0 <= c.vibration_amplitude <= 1.0
               for c in cmds.snapshot())
    # Diagnostics: OK once a whole 1 s period had fresh inputs.
    d = _wait_new(diags, len(diags), lambda a: a.status[0].level == OK, WAIT)
    assert "task" in d.status[0].message


def test_stale_object_pose_drives_torque_to_zero_within_the_timeout(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe)
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    _wait_new(cmds, 0, lambda m: m.torque == pytest.approx(TORQUE_LIMIT), WAIT)

    stim.set("/bihap/object/pose", None)                # the sim stops
    n0 = len(cmds)
    zero = _wait_new(cmds, n0, lambda m: m.torque == 0.0 and m.task_state.state == UNKNOWN, WAIT)
    n = len(cmds)
    later = cmds.wait_for(n + 5, WAIT)[n:n + 5]
    assert all(c.torque == 0.0 for c in later)          # and it stays zero
    st = _wait_new(states, 0, lambda s: s.header.stamp == zero.header.stamp, WAIT)
    assert not st.inputs_valid                          # the state published with the zero command
    # (a diagnostic in flight from before the stop may still arrive: wait for the one saying so)
    d = _wait_new(diags, len(diags), lambda a: a.status[0].level == WARN and "stale" in a.status[0].message,
                  WAIT)
    # The timeout on the node's clock (its stamps; wall time, the probe's clock too), not on when
    # the probe got to see a command: the last pose was sent at `sent` and the last one to reach
    # the node did so at `received` (its diagnostics: stamp - pose age, to 1 ms). That is the
    # last one sent, received after its send, unless the best-effort depth-1 pose topic lost it:
    # then an earlier one (a period before, or two). Every command more than input_timeout after
    # the receipt is zero; every one after the receipt and within input_timeout of it and of the
    # send still has the full torque.
    values = {kv.key: kv.value for kv in d.status[0].values}
    received = stamp_to_seconds(d.header.stamp) - float(values["object_pose_age_s"])
    sent = stim.last_sent_ns["/bihap/object/pose"] * 1e-9
    assert sent - 2.0 / RATE_HZ - 0.001 <= received, (sent, received)
    assert stamp_to_seconds(zero.header.stamp) - received > INPUT_TIMEOUT - 0.001  # not before the timeout
    for c in cmds.snapshot()[n0:]:
        t = stamp_to_seconds(c.header.stamp)
        if t - received > INPUT_TIMEOUT + 0.001:
            assert c.torque == 0.0 and c.task_state.state == UNKNOWN, (t - received, c)
        elif t > received + 0.001 and t - sent <= INPUT_TIMEOUT:
            assert c.torque == pytest.approx(TORQUE_LIMIT), (t - received, c)

    n = len(cmds)
    stim.set("/bihap/object/pose", _pose(0.0))          # back: feedback resumes
    _wait_new(cmds, n, lambda m: m.task_state.state == FAR and m.torque > 0.0, WAIT)


def test_non_finite_pose_is_rejected_at_once(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe, {"input_timeout": 5.0})
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    _wait_new(cmds, 0, lambda m: m.torque > 0.0, WAIT)
    n = len(cmds)
    stim.set("/bihap/object/pose", _pose(0.0, nan=True))
    zero = _wait_new(cmds, n, lambda m: m.torque == 0.0 and m.task_state.state == UNKNOWN, WAIT)
    # far less than the 5 s timeout after the first NaN pose was sent (on the node's clock)
    sent = stim.first_sent_ns["/bihap/object/pose"] * 1e-9
    assert stamp_to_seconds(zero.header.stamp) - sent < 2.0
    d = _wait_new(diags, len(diags),
                  lambda a: a.status[0].level == WARN and "non-finite" in a.status[0].message, WAIT)
    values = {kv.key: kv.value for kv in d.status[0].values}
    assert int(values["rejected_messages"]) >= 1


def test_goal_falls_back_to_the_end_effect_target(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe)
    stim.set("/bihap/object/pose", _pose(0.2))
    stim.set("/bihap/end_effect_target", _pose(-0.3))    # no task goal: the operator's target
    m = _wait_new(cmds, 0, lambda m: m.task_state.state == FAR, WAIT)
    assert m.torque == pytest.approx(-TORQUE_LIMIT)
    # A task goal takes over from the target.
    n = len(cmds)
    stim.set("/bihap/task/goal", _pose(0.2))
    _wait_new(cmds, n, lambda m: m.task_state.state == REACHED and m.torque == 0.0, WAIT)


def test_no_fallback_means_no_goal(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe, {"goal_fallback_to_target": False})
    stim.set("/bihap/object/pose", _pose(0.2))
    stim.set("/bihap/end_effect_target", _pose(-0.3))
    cmds.wait_for(20, WAIT)
    assert probe.node.count_subscribers("/bihap/end_effect_target") == 0  # not even subscribed
    n = len(cmds)
    later = cmds.wait_for(n + 10, WAIT)[n:]
    assert all(c.torque == 0.0 and c.task_state.state == UNKNOWN for c in later)
    # (the first period's diagnostic may predate the first pose: wait for the one saying so)
    _wait_new(diags, len(diags), lambda a: a.status[0].level == WARN and "fallback off" in a.status[0].message,
              WAIT)


def test_momentum_taper_and_drop_flag(launch_node, probe):
    DeviceState, _, _, HandObservation, _, _ = _msgs()
    node, cmds, states, diags, stim = _start(launch_node, probe)
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    _wait_new(cmds, 0, lambda m: m.torque == pytest.approx(TORQUE_LIMIT), WAIT)
    # tau > 0 drives the wheel toward -omega_max: at -299 rad/s no torque is left.
    dev = DeviceState(connected=True, flywheel_speed=-299.0)
    stim.set("/bihap/device/state", dev)
    n = len(cmds)
    m = _wait_new(cmds, n, lambda m: m.torque == 0.0, WAIT)
    assert m.task_state.state == FAR
    # The same speed the other way: desaturating torque is never reduced.
    stim.set("/bihap/device/state", DeviceState(connected=True, flywheel_speed=299.0))
    n = len(cmds)
    _wait_new(cmds, n, lambda m: m.torque == pytest.approx(TORQUE_LIMIT), WAIT)
    # The sim reports the cube dropped: FAILURE, vibration, no torque.
    obs = HandObservation(object_dropped=True)
    stim.set("/bihap/hand/observation", obs)
    n = len(cmds)
    m = _wait_new(cmds, n, lambda m: m.task_state.state == FAILURE, WAIT)
    assert m.torque == 0.0 and m.vibration_amplitude > 0.0
    assert 150.0 <= m.vibration_frequency <= 250.0


def test_parameter_changes_are_validated(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe)
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    _wait_new(cmds, 0, lambda m: m.torque == pytest.approx(TORQUE_LIMIT), WAIT)
    bad = probe.set_parameters("feedback_node", {"theta_s": 0.1})   # > theta_n
    assert not bad[0].successful and "theta_n" in bad[0].reason
    out_of_range = probe.set_parameters("feedback_node", {"torque_limit": 5.0})
    assert not out_of_range[0].successful
    assert probe.get_parameters("feedback_node", ["theta_s", "torque_limit"]) == {
        "theta_s": 0.028, "torque_limit": TORQUE_LIMIT}
    ok = probe.set_parameters("feedback_node", {"torque_limit": 0.02})
    assert ok[0].successful
    n = len(cmds)
    _wait_new(cmds, n, lambda m: m.torque == pytest.approx(0.02), WAIT)


def test_runs_on_sim_time(launch_node, probe):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    node, cmds, states, diags, stim = _start(launch_node, probe, {"use_sim_time": True})
    clock_pub = probe.publisher("/clock", Clock, QoSProfile(depth=1,
                                reliability=ReliabilityPolicy.BEST_EFFORT))
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    sim = {"t": 100.0}

    def tick():  # sim time runs at 1x from 100 s
        sim["t"] += 0.04
        msg = Clock()
        msg.clock.sec = int(sim["t"])
        msg.clock.nanosec = int(round((sim["t"] - int(sim["t"])) * 1e9)) % 1_000_000_000
        clock_pub.publish(msg)

    probe.node.create_timer(0.04, tick)
    m = _wait_new(cmds, 0, lambda m: m.task_state.state == FAR, WAIT)
    t = stamp_to_seconds(m.header.stamp)
    assert 100.0 < t < 1000.0                             # stamped on sim time, not wall time
    assert m.torque == pytest.approx(TORQUE_LIMIT)


def test_invalid_parameters_at_start_up_exit_with_a_clear_error(launch_node):
    node = launch_node("bihap_feedback", "feedback_node", params={"theta_s": 0.07},
                       expected_exit={2})
    assert node.wait(timeout=20.0) == 2
    assert "invalid parameters: theta_n" in node.output()


def test_end_effect_target_is_subscribed_only_while_it_can_be_the_goal(launch_node, probe):
    node, cmds, states, diags, stim = _start(launch_node, probe)  # waits for the EF_t subscriber
    stim.set("/bihap/object/pose", _pose(0.0))
    stim.set("/bihap/task/goal", _pose(0.5))
    _wait_new(cmds, 0, lambda m: m.task_state.state == FAR, WAIT)
    probe._poll(lambda: probe.node.count_subscribers("/bihap/end_effect_target") == 0, WAIT,
                "the end-effect target subscription to go once a task goal is set")
