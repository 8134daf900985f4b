"""The ``simulated_operator`` node over real topics (lockstep on /clock, scripted screen and torque).

The probe plays sim, game and device: per /clock tick it publishes the cube pose (and,
in the haptic test, a torque-sensor sample), then waits for the hand yaw answering
the tick before the next one.
"""
from __future__ import annotations

import math
from typing import Any

import pytest

DT = 0.04
QUIET = {"visual_noise": 0.0, "motor_noise": 0.0, "speed_noise": 0.0}
WARN = b"\x01"


def _pose(yaw: float, t: float) -> Any:
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "world"
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    m.pose.orientation.z = math.sin(yaw / 2.0)
    m.pose.orientation.w = math.cos(yaw / 2.0)
    return m


def _clock(t: float) -> Any:
    from rosgraph_msgs.msg import Clock

    m = Clock()
    m.clock.sec, m.clock.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
    return m


def _reliable():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


class Lockstep:
    """Publishes goal, poses, torque and /clock; collects the hand yaw per tick for each operator."""

    def __init__(self, probe, hand_topics: list[str]) -> None:
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64

        self.logs = {topic: probe.subscribe(topic, Float64) for topic in hand_topics}
        # each hand yaw answers a /clock tick and is counted by index: match every hand-yaw reader
        # before the /clock publisher exists (each operator's writer matches it independently)
        for log in self.logs.values():
            probe.wait_for_subscription_match(log, timeout=20.0)
        n = len(hand_topics)
        self.goal = probe.publisher("/bihap/task/goal", PoseStamped, _reliable(), wait_for_subscribers=n,
                                    timeout=20.0)
        self.pose = probe.publisher("/bihap/object/pose", PoseStamped, _reliable(), wait_for_subscribers=n,
                                    timeout=20.0)
        self.torque = probe.publisher("/bihap/device/torque_sensor", WrenchStamped, _reliable(),
                                      wait_for_subscribers=n, timeout=20.0)
        # every operator has two /clock readers (its lockstep subscription and, with use_sim_time,
        # rclpy's time source): wait for both of each, or a first tick reaches only the time source
        self.clock = probe.publisher("/clock", Clock, _reliable(), wait_for_subscribers=2 * n, timeout=20.0)
        self.k = 0
        self.base = {topic: 0 for topic in hand_topics}  # answers to start()'s tick, before tick 1

    def start(self, t0: float = 10.0) -> None:
        """Start every operator's model at ``t0`` (one /clock tick, no frame), re-sent until each has
        answered: the writer side matching the readers (above) does not prove each reader has matched
        the writer yet, so a first tick can be dropped on a loaded machine (DDS discovery is two-sided).
        A re-sent tick at the same time only re-publishes the held hand yaw (the model does not move);
        its answers are counted here and skipped by :meth:`tick`."""
        from harness import HarnessError, resend_until

        def every_operator_answered(timeout: float) -> None:
            for log in self.logs.values():
                log.wait_for(1, timeout)

        _, sent = resend_until(lambda: self.clock.publish(_clock(t0)), every_operator_answered, period=2.0,
                               timeout=30.0, what=f"answer of every operator to the /clock tick at t = {t0} s")
        for topic, log in self.logs.items():
            if sent > 1:  # a dropped tick may still arrive once its reader matches: wait for it, bounded
                try:
                    log.wait_for(sent, 1.0)
                except HarnessError:
                    pass
            self.base[topic] = len(log.messages)

    def tick(self, cube_yaw: float, torque: float | None = None) -> dict[str, float]:
        from geometry_msgs.msg import WrenchStamped

        self.k += 1
        t = 10.0 + self.k * DT
        self.pose.publish(_pose(cube_yaw, t))
        if torque is not None:
            w = WrenchStamped()
            w.wrench.torque.z = torque
            self.torque.publish(w)
        self.clock.publish(_clock(t))
        return {topic: log.wait_for(self.base[topic] + self.k, 30.0)[self.base[topic] + self.k - 1].data
                for topic, log in self.logs.items()}


def test_lockstep_reaction_to_the_screen_after_the_visual_delay(launch_node, probe):
    launch_node("bihap_eval", "simulated_operator",
                params={"subject": "A", "clock": "lockstep", "use_sim_time": True, **QUIET})
    ls = Lockstep(probe, ["/bihap/operator/hand_yaw"])
    ls.start(10.0)                                      # start the model before the first frame
    ls.goal.publish(_pose(0.3, 10.0))
    hand = [ls.tick(0.0)["/bihap/operator/hand_yaw"] for _ in range(30)]
    # visual delay 0.2 s = 5 ticks (+ one tick for the frame/clock order): the hand holds still
    assert all(h == 0.0 for h in hand[:5])
    assert hand[-1] > 0.1                               # then it turns toward the goal (cube frozen at 0)
    assert all(b >= a - 1e-9 for a, b in zip(hand, hand[1:]))


def test_feedback_off_feels_no_torque(launch_node, probe):
    base = {"subject": "A", "clock": "lockstep", "use_sim_time": True, **QUIET}
    launch_node("bihap_eval", "simulated_operator", params={**base, "feedback_enabled": True}, name="op_on",
                ros_args=["-r", "/bihap/operator/hand_yaw:=/op_on/hand_yaw"])
    launch_node("bihap_eval", "simulated_operator", params={**base, "feedback_enabled": False}, name="op_off",
                ros_args=["-r", "/bihap/operator/hand_yaw:=/op_off/hand_yaw"])
    ls = Lockstep(probe, ["/op_on/hand_yaw", "/op_off/hand_yaw"])
    ls.start(10.0)                                      # both models running before the first frame
    ls.goal.publish(_pose(0.0, 10.0))
    out = [ls.tick(0.0, torque=0.02) for _ in range(25)]   # cube on target, the device pushes +0.02 N·m
    on = [o["/op_on/hand_yaw"] for o in out]
    off = [o["/op_off/hand_yaw"] for o in out]
    assert all(h == 0.0 for h in off)                   # the ablation device: nothing felt
    assert on[-1] > 0.02 / 3.0                          # pushed past the passive deflection tau/K_n


def test_parameters_are_validated_and_realtime_mode_publishes(launch_node, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64

    bad = launch_node("bihap_eval", "simulated_operator", params={"subject": "F"}, expected_exit={2})
    assert bad.wait(timeout=20.0) == 2 and "subject must be one of" in bad.output()

    launch_node("bihap_eval", "simulated_operator", params={"subject": "C", "rate": 50.0})
    probe.wait_for_messages("/bihap/operator/hand_yaw", Float64, 10, 20.0)
    d = probe.wait_for_messages("/diagnostics", DiagnosticArray, 1, 30.0,
                                predicate=lambda a: "simulated operator" in a.status[0].name)[0]
    assert d.status[0].level == WARN and "no screen frames" in d.status[0].message
    res = probe.set_parameters("simulated_operator", {"vibration_slowdown": 2.0})
    assert not res[0].successful and "vibration_slowdown" in res[0].reason
    res = probe.set_parameters("simulated_operator", {"subject": "Z"})
    assert not res[0].successful
    assert probe.set_parameters("simulated_operator", {"subject": "E", "visual_delay": 0.25})[0].successful
    assert probe.get_parameters("simulated_operator", ["subject", "visual_delay"]) == {
        "subject": "E", "visual_delay": pytest.approx(0.25)}
