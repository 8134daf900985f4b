"""What reaches the hand from the device side is checked where it lands (issue 17, smaller items):

* an EF_t quaternion whose norm overflows, (0, 0, 1e200, 1e200), is rejected and counted by the
  sim and the policy node (it used to read as yaw 0);
* the real-time sim says when its command stream went stale (a dead policy is not "ok").
"""
from __future__ import annotations

import math

import pytest
from harness import hand_observation, resend_until

from bihap_common.angles import yaw_from_quaternion

STALE_AFTER = 0.3


def _pose(x: float, y: float, z: float, w: float):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = "bihap_device_origin"
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = x, y, z, w
    return msg


def _observation():
    """A well-formed HandObservation (the cube upright, at rest)."""
    return hand_observation()


def _value(status, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


def _statuses(probe, name: str):
    from diagnostic_msgs.msg import DiagnosticArray

    log = probe.subscribe("/diagnostics", DiagnosticArray, qos=100)

    def wait(predicate, timeout: float = 30.0):
        def match(arr):
            return any(s.name == name and predicate(s) for s in arr.status)
        arr = log.wait_for(1, timeout, match)[-1]
        return next(s for s in arr.status if s.name == name and predicate(s))
    return wait


@pytest.fixture(autouse=True)
def _quiet_gym_warning(monkeypatch) -> None:
    monkeypatch.setenv("PYTHONWARNINGS", "ignore")


def test_realtime_sim_reports_a_stale_command_stream_and_rejects_an_overflowing_target(launch_node, probe):
    from bihap_msgs.msg import HandCommand, HandObservation

    wait = _statuses(probe, "bihap_sim: sim_node")
    obs = probe.subscribe("/bihap/hand/observation", HandObservation)
    launch_node("bihap_sim", "sim_node", params={"mode": "realtime", "seed": 0, "command_timeout": STALE_AFTER})
    obs.wait_for(1, timeout=60.0)
    # no policy yet: the sim says so
    stale = wait(lambda s: "no valid command" in s.message)
    assert stale.level in (b"\x01", 1)
    # a policy that answers: ok
    pub = probe.publisher("/bihap/hand/command", HandCommand, wait_for_subscribers=1, timeout=20.0)
    cmd = HandCommand()
    cmd.action = [0.0] * 20
    timer = probe.node.create_timer(0.04, lambda: pub.publish(cmd))
    ok = wait(lambda s: s.message == "ok" and float(_value(s, "command_age_s")) < STALE_AFTER)
    assert ok.level in (b"\x00", 0)
    # the policy dies: WARN with the age, however long the sim keeps stepping
    timer.cancel()
    stale = wait(lambda s: s.message.startswith("command stream stale"))
    assert stale.level in (b"\x01", 1) and float(_value(stale, "command_age_s")) > STALE_AFTER
    print(f"sim diagnostics after the commands stopped: {stale.message}")

    # an EF_t target whose quaternion norm overflows is counted, not taken as yaw 0. First a valid
    # target (yaw 0.7), re-sent until the sim's observations carry it as their goal: then the sim's
    # reader has matched ours and the bad one below arrives, once
    target = probe.publisher("/bihap/end_effect_target", type(_pose(0, 0, 0, 1)), wait_for_subscribers=1)
    valid = _pose(0.0, 0.0, math.sin(0.35), math.cos(0.35))

    def goal_yaw(m) -> float:
        return yaw_from_quaternion(*m.goal_orientation)  # (x, y, z, w), as the sim publishes it

    resend_until(lambda: target.publish(valid),
                 lambda t: obs.wait_for(1, t, predicate=lambda m: abs(goal_yaw(m) - 0.7) < 1e-4),
                 what="observation with the EF_t goal")
    target.publish(_pose(0.0, 0.0, 1e200, 1e200))
    wait(lambda s: _value(s, "goals_rejected") == "1")


def test_policy_node_rejects_an_overflowing_target(launch_node, probe):
    from bihap_msgs.msg import HandCommand, HandObservation

    wait = _statuses(probe, "bihap_policy: policy_node")
    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    launch_node("bihap_policy", "policy_node")
    wait(lambda s: True, timeout=90.0)  # up
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    target = probe.publisher("/bihap/end_effect_target", type(_pose(0, 0, 0, 1)), wait_for_subscribers=1,
                             timeout=30.0)
    observations = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=30.0)
    # a valid target and an observation after it, re-sent until an answer used the target (its
    # goal is counted in neither no_target nor stale_target): then the node's target reader has
    # matched ours and the three bad targets below arrive, each once
    valid, obs = _pose(0.0, 0.0, math.sin(0.35), math.cos(0.35)), _observation()

    def send() -> None:
        now = probe.node.get_clock().now().to_msg()
        valid.header.stamp = obs.header.stamp = now
        target.publish(valid)
        observations.publish(obs)

    resend_until(send, lambda t: wait(lambda s: int(_value(s, "commands")) > int(_value(s, "no_target"))
                                      + int(_value(s, "stale_target")), timeout=t),
                 what="answer that used the EF_t target")
    for q in ((0.0, 0.0, 1e200, 1e200), (float("nan"), 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0)):
        target.publish(_pose(*q))
    wait(lambda s: _value(s, "targets_rejected") == "3")
