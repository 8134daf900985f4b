"""policy_node over real topics: answers observations exactly as the in-process policy does."""
from __future__ import annotations

import math

import numpy as np
from harness import hand_observation, resend_until


def _observation(step: int, yaw: float = 0.2):
    """Observation ``step`` (joints drawn from seed ``step``), cube yaw ``yaw``, goal yaw 1.2 rad."""
    return hand_observation(step=step, yaw=yaw, goal_yaw=1.2, joint_seed=step)


def _expected(m, goal_yaw: float, checkpoint=None, short_way: bool = True) -> np.ndarray:
    """The in-process policy's action for ``m`` and a goal of ``goal_yaw`` rad: the goal's
    quaternion on the cube's side (as the node builds it), or upstream's (w >= 0) if not ``short_way``."""
    from bihap_policy.obs_builder import build_goal, build_observation
    from bihap_policy.policy import Policy

    obs = build_observation(m.joint_position, m.joint_velocity, m.object_linear_velocity,
                            m.object_angular_velocity, m.object_position, m.object_orientation)
    return Policy.load(checkpoint).act(obs, build_goal(obs[54:57], goal_yaw, obs if short_way else None))


def _tiny_tqc_zip(path) -> None:
    """An untrained sb3-contrib TQC model (16x16 ReLU actor) for the upstream task's spaces, saved
    as train_sb3.py saves its models (``model.save``)."""
    import gymnasium as gym
    from gymnasium import spaces
    from sb3_contrib import TQC

    box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731

    class Spaces(gym.Env):  # never stepped: the model only needs the spaces to build its networks
        observation_space = spaces.Dict({"achieved_goal": box(7), "desired_goal": box(7), "observation": box(61)})
        action_space = spaces.Box(-1.0, 1.0, (20,), np.float32)

    TQC("MultiInputPolicy", Spaces(), buffer_size=10, seed=3, device="cpu",
        policy_kwargs={"net_arch": [16, 16], "n_quantiles": 5}).save(path)


def test_commands_match_in_process_policy_and_bad_input_is_rejected(launch_node, probe) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from bihap_msgs.msg import HandCommand, HandObservation

    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    node = launch_node("bihap_policy", "policy_node")
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    pub = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=60.0)
    # a valid observation 0, re-sent until answered: then the node's reader has matched ours and
    # the three below arrive, each once
    warm = _observation(0)
    resend_until(lambda: pub.publish(warm), lambda t: cmds.wait_for(1, t), what="answer to observation 0")

    bad = _observation(1)
    bad.joint_position[3] = math.nan
    pub.publish(bad)                 # NaN: rejected, no command
    unnormalised = _observation(2)
    unnormalised.object_orientation = np.array([0.0, 0.0, 0.0, 2.0])
    pub.publish(unnormalised)        # not a unit quaternion: rejected
    good = _observation(3)
    pub.publish(good)                # no EF_t target: the sim's goal (1.2 rad) is used
    got = cmds.wait_for(1, timeout=30.0, predicate=lambda c: c.step != 0)
    assert [c.step for c in got] == [3]
    action = np.asarray(got[0].action)
    assert action.shape == (20,) and np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    assert np.allclose(action, np.clip(_expected(good, 1.2), -1, 1), atol=1e-6)
    # across yaw ±pi: the cube at 3.0 rad, the goal at 3.25 (wrapped: -3.03, upstream's w >= 0 would
    # ask the shipped sign-sensitive policy for a turn of 2 pi - 0.25): the node's goal is the short way
    across = hand_observation(step=4, yaw=3.0, goal_yaw=3.25, joint_seed=4)
    pub.publish(across)
    got = cmds.wait_for(1, timeout=30.0, predicate=lambda c: c.step == 4)
    action = np.asarray(got[0].action)
    assert np.allclose(action, np.clip(_expected(across, 3.25), -1, 1), atol=1e-6)
    assert not np.allclose(action, np.clip(_expected(across, 3.25, short_way=False), -1, 1), atol=1e-3)

    def counted(arr) -> bool:
        # every command (the observation-0 ones, steps 3 and 4) used the sim's goal; the two bad ones none
        vals = {kv.key: kv.value for st in arr.status for kv in st.values}
        answered = int(vals.get("commands", "0"))
        return vals.get("malformed") == "2" and answered >= 3 and vals.get("no_target") == str(answered)

    diags.wait_for(1, timeout=30.0, predicate=counted)
    assert node.is_running()


def test_fresh_target_is_used_as_goal(launch_node, probe) -> None:
    from geometry_msgs.msg import PoseStamped

    from bihap_msgs.msg import HandCommand, HandObservation

    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    launch_node("bihap_policy", "policy_node")
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    obs_pub = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=60.0)
    tgt_pub = probe.publisher("/bihap/end_effect_target", PoseStamped, wait_for_subscribers=1, timeout=60.0)
    target = PoseStamped()
    target.pose.orientation.z, target.pose.orientation.w = math.sin(-0.4), math.cos(-0.4)  # yaw -0.8
    m = _observation(7)
    expected = np.clip(_expected(m, -0.8), -1, 1)

    def matches(c) -> bool:
        return np.allclose(np.asarray(c.action), expected, atol=1e-6)

    def send() -> None:
        now = probe.node.get_clock().now().to_msg()
        target.header.stamp = now
        m.header.stamp = now
        tgt_pub.publish(target)
        obs_pub.publish(m)

    # both inputs re-sent until an answer uses the target (delivery order is not guaranteed);
    # answers to earlier sends still count, so a slow answer costs a re-send, not the test
    resend_until(send, lambda t: cmds.wait_for(1, timeout=t, predicate=matches), period=0.25,
                 what="command that used the EF_t target as its goal")


def test_on_wait_for_target_an_observation_waits_for_its_target_before_any_target_publisher_exists(
        launch_node, probe) -> None:
    """Lockstep: the observation is held even while no EF_t publisher is known (a graph's
    conductor that the policy has not discovered yet must not make it answer with the sim's goal)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from bihap_msgs.msg import HandCommand, HandObservation

    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    launch_node("bihap_policy", "policy_node", params={"wait_for_target": True, "target_wait": 10.0})
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    obs_pub = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=60.0)
    m = _observation(5)
    m.header.stamp.sec = 100

    def counters(arr) -> dict[str, int]:
        return {kv.key: int(kv.value) for st in arr.status for kv in st.values
                if kv.key in ("observations", "repeated_observations")}

    # no EF_t publisher anywhere yet; re-sent until the node has it (a first sample can be lost)
    resend_until(lambda: obs_pub.publish(m),
                 lambda t: diags.wait_for(1, t, predicate=lambda a: counters(a).get("observations", 0) >= 1),
                 what="diagnostics counting the observation")
    obs_pub.publish(m)  # the sim's re-send of an unanswered observation 0: the same step, still held

    def held_copies(arr) -> bool:  # every copy after the first held as the same step, none answered
        c = counters(arr)
        return c.get("observations", 0) >= 2 and c.get("repeated_observations") == c["observations"] - 1

    diags.wait_for(1, timeout=30.0, predicate=held_copies)  # (the old node answered the first at once)
    assert len(cmds) == 0, "an observation waiting for its target was answered"
    # the target publisher appears only after the observation was sent; the target is re-sent
    # until an answer comes (the node's reader may match after ours)
    tgt_pub = probe.publisher("/bihap/end_effect_target", PoseStamped, wait_for_subscribers=1, timeout=60.0)
    target = PoseStamped()
    target.header.stamp.sec = 100
    target.pose.orientation.z, target.pose.orientation.w = math.sin(-0.4), math.cos(-0.4)  # yaw -0.8
    got, _ = resend_until(lambda: tgt_pub.publish(target), lambda t: cmds.wait_for(1, timeout=t),
                          what="answer to the held observation")
    assert [c.step for c in got] == [5]
    action = np.asarray(got[0].action)
    assert np.allclose(action, np.clip(_expected(m, -0.8), -1, 1), atol=1e-6)  # the target's goal,
    assert not np.allclose(action, np.clip(_expected(m, 1.2), -1, 1), atol=1e-3)  # not the sim's


def test_target_wait_is_wall_time_under_a_frozen_sim_clock(launch_node, probe) -> None:
    """Under sim time with the clock standing still (a lockstep graph waits for this very answer
    before the next tick), a held observation is still answered after ``target_wait`` s of wall
    time. Its check ran on a sim-time timer, which never fired: the game graph's first step
    waited for the sim's watchdog instead (~60 s)."""
    from rosgraph_msgs.msg import Clock

    from bihap_msgs.msg import HandCommand, HandObservation

    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    launch_node("bihap_policy", "policy_node",
                params={"use_sim_time": True, "wait_for_target": True, "target_wait": 0.5})
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    clock = probe.publisher("/clock", Clock, wait_for_subscribers=1, timeout=60.0)
    tick = Clock()
    tick.clock.sec = 100
    obs_pub = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=60.0)
    m = _observation(7)
    m.header.stamp.sec = 100

    def send() -> None:  # sim time 100 s, and it stays there; copies of m are held as the same step
        clock.publish(tick)
        obs_pub.publish(m)

    got, _ = resend_until(send, lambda t: cmds.wait_for(1, t), what="answer to the held observation")
    assert {c.step for c in got} == {7}
    action = np.asarray(got[0].action)
    assert np.allclose(action, np.clip(_expected(m, 1.2), -1, 1), atol=1e-6)  # no target: the sim's goal


def test_a_library_learners_model_drives_the_node(launch_node, probe, tmp_path) -> None:
    """checkpoint:=RUN/last.zip (train_sb3.py's TQC): the node answers with that actor, read by torch alone."""
    from bihap_msgs.msg import HandCommand, HandObservation

    model = tmp_path / "last.zip"
    _tiny_tqc_zip(model)
    cmds = probe.subscribe("/bihap/hand/command", HandCommand)
    node = launch_node("bihap_policy", "policy_node", params={"checkpoint": str(model)})
    probe.wait_for_subscription_match(cmds, timeout=60.0)
    pub = probe.publisher("/bihap/hand/observation", HandObservation, wait_for_subscribers=1, timeout=60.0)
    m = _observation(4)
    got, _ = resend_until(lambda: pub.publish(m), lambda t: cmds.wait_for(1, t), what="answer to observation 4")
    expected = np.clip(_expected(m, 1.2, model), -1, 1)
    assert not np.allclose(expected, np.clip(_expected(m, 1.2), -1, 1), atol=1e-3)  # not the shipped policy
    assert {c.step for c in got} == {4}
    assert np.allclose(np.asarray(got[0].action), expected, atol=1e-6)
    assert node.is_running()
