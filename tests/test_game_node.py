"""The ``game`` node over real topics: scripted object poses -> scores and goals, finish and exit 0.

The probe plays the sim's part: it publishes one /bihap/object/pose per control step
(stamped k * 0.04 s, like lockstep) and waits for the score answering it before the
next one, so the node sees exactly the scripted sequence. The expected scores come
from the rclpy-free core fed the same sequence.
"""
from __future__ import annotations

import math
from typing import Any

import pytest
from harness import resend_until, stamp_to_seconds

DT = 0.04
WHITE, BLUE, GREEN = 0, 1, 2   # bihap_msgs/GameScore REGION_*
OK, WARN = b"\x00", b"\x01"


def _pose(yaw: float, t: float, nan: bool = False) -> Any:
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "world"
    ns = int(round(t * 1e9))
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    m.pose.orientation.z = math.sin(yaw / 2.0)
    m.pose.orientation.w = math.nan if nan else math.cos(yaw / 2.0)
    return m


def _yaw(msg: Any) -> float:
    q = msg.pose.orientation
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


PARAMS = {"scene": "discrete", "trial": 3, "seed": 5, "trial_duration": 3.0, "warmup": 0.2,
          "hold_time": 0.4, "target_timeout": 0.0, "goal_republish_period": 0.2, "exit_on_finish": True}


def _script(step_index: int, goal: float) -> tuple[float, bool]:
    """Cube yaw offset from the goal at step k (and whether the pose is corrupt)."""
    k = step_index
    if k == 30:
        return 0.0, True                       # a NaN quaternion: a step without a point
    phase = k % 25
    if phase < 15:
        return goal, False                     # on target (holds of 0.4 s complete)
    if phase < 19:
        return goal + 0.04, False              # blue
    return goal - 0.2, False                   # green


def test_scripted_poses_give_the_expected_scores_goals_and_a_clean_exit(launch_node, probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from bihap_eval.game.rules import Game, GameConfig
    from bihap_msgs.msg import GameScore

    node = launch_node("bihap_eval", "game", params=PARAMS)
    scores = probe.subscribe("/bihap/game/score", GameScore, _qos())
    goals = probe.subscribe("/bihap/task/goal", PoseStamped, _qos())
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    # the start goal is re-sent before any pose arrives
    first_goal = goals.wait_for(1, 20.0)[0]
    assert _yaw(first_goal) == pytest.approx(0.0, abs=1e-9)
    d = diags.wait_for(1, 20.0)[0]
    assert d.status[0].level == WARN and "waiting" in d.status[0].message

    # the score of step 0 answers the first pose: match the score reader before the pose publisher
    # exists (the node's writer matches it independently; this makes it the earlier event)
    probe.wait_for_subscription_match(scores, timeout=20.0)
    pub = probe.publisher("/bihap/object/pose", PoseStamped, _qos(), wait_for_subscribers=1, timeout=20.0)
    core = Game(GameConfig.from_mapping(PARAMS), PARAMS["seed"])
    goal = core.goal
    expected, received = [], []
    for k in range(200):
        t = (k + 1) * DT
        offset_yaw, corrupt = _script(k, goal)
        step = core.update(t, math.nan if corrupt else offset_yaw)
        expected.append(step)
        pose = _pose(offset_yaw, t, nan=corrupt)

        def answered(timeout: float, t: float = t) -> Any:
            return scores.wait_for(1, timeout, predicate=lambda m: abs(stamp_to_seconds(m.header.stamp) - t) < 1e-6)[0]

        if k == 0:  # re-sent until scored (a first sample can be lost); copies at one time are dropped
            msg, _ = resend_until(lambda pose=pose: pub.publish(pose), answered, what="score of step 0")
        else:
            pub.publish(pose)
            msg = answered(30.0)
        received.append(msg)
        goal = step.next_goal
        if step.finished:
            break
    assert expected[-1].finished, "the script is long enough to finish the trial"
    for exp, msg in zip(expected, received):
        assert msg.fit_count == exp.fit_count and msg.targets_completed == exp.targets_completed
        assert msg.region == int(exp.region) and msg.finished == exp.finished
        assert msg.elapsed == pytest.approx(exp.elapsed, abs=1e-6)
        assert (math.isnan(msg.error) and math.isnan(exp.error)) or msg.error == pytest.approx(exp.error, abs=1e-9)
        assert msg.scene == "discrete" and msg.trial == 3
    final = received[-1]
    assert final.finished and final.fit_count > 0 and final.targets_completed >= 1
    assert {m.region for m in received} == {WHITE, BLUE, GREEN}
    assert math.isnan(received[30].error) and received[30].region == GREEN
    assert sum(1 for m in received if m.finished) == 1
    # every step's goal was published with the step's stamp (before its score, on another topic:
    # wait for the last one; one writer's messages arrive in order); the targets jumped after completions
    goals.wait_for(1, 30.0, predicate=lambda g: abs(stamp_to_seconds(g.header.stamp) - expected[-1].t) < 1e-6)
    stamped = {round(stamp_to_seconds(g.header.stamp), 6): _yaw(g) for g in goals.snapshot()}
    for exp in expected:
        assert stamped[round(exp.t, 6)] == pytest.approx(exp.next_goal, abs=1e-9)
    assert len({round(e.next_goal, 9) for e in expected}) >= 3
    # exit_on_finish: the node ends by itself, cleanly
    assert node.wait(timeout=20.0) == 0
    assert "trial finished" in node.output() and "Traceback" not in node.output()


def test_continuous_scene_on_a_timer_of_sim_time(launch_node, probe):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from bihap_eval.game.rules import ContinuousTarget, GameConfig
    from bihap_msgs.msg import GameScore

    params = {"scene": "continuous", "seed": 2, "trigger": "timer", "rate": 25.0, "warmup": 0.0,
              "trial_duration": 100.0, "use_sim_time": True, "input_timeout": 1.0}
    launch_node("bihap_eval", "game", params=params)
    scores = probe.subscribe("/bihap/game/score", GameScore, _qos())
    goals = probe.subscribe("/bihap/task/goal", PoseStamped, _qos())
    # the first score and goal (elapsed 0) come at the first tick of sim time: match both readers
    # before the /clock publisher exists (the node's writers match them independently)
    probe.wait_for_subscription_match(scores, timeout=20.0)
    probe.wait_for_subscription_match(goals, timeout=20.0)
    pose_pub = probe.publisher("/bihap/object/pose", PoseStamped, _qos(), wait_for_subscribers=1, timeout=20.0)
    clock_pub = probe.publisher("/clock", Clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    target = ContinuousTarget.make(GameConfig(scene="continuous"), 2)
    sim = {"t": 50.0, "away": None}  # away: None = the cube follows the goal; a yaw = it stays there

    def tick():  # sim time at 2x from 50 s; the cube sits on the newest goal (the start goal before one)
        sim["t"] += 0.02
        m = Clock()
        m.clock.sec = int(sim["t"])
        m.clock.nanosec = int(round((sim["t"] - int(sim["t"])) * 1e9)) % 1_000_000_000
        clock_pub.publish(m)
        latest = goals.messages[-1:]
        yaw = sim["away"] if sim["away"] is not None else (_yaw(latest[0]) if latest else target(0.0))
        pose_pub.publish(_pose(yaw, 0.0))

    probe.node.create_timer(0.01, tick)
    scores.wait_for(15, 30.0, predicate=lambda m: not math.isnan(m.error))
    everything = scores.snapshot()
    # the first ticks may come before the first pose (GREEN, no yaw): only as a prefix
    first = next(i for i, m in enumerate(everything) if not math.isnan(m.error))
    assert all(m.region == GREEN for m in everything[:first])
    got = everything[first:]
    stamps = [stamp_to_seconds(m.header.stamp) for m in got]
    assert all(50.0 < s < 200.0 for s in stamps)                  # stamped on sim time
    # elapsed is sim time since the trial's first tick: one t0 = stamp - elapsed for every score, on
    # a tick of the probe's clock (50 + 0.02 k s). (The first score itself may not reach the probe: a
    # reliable writer that has not matched a reader yet sends it nothing, and only the reader side of
    # the match can be waited for; how soon the first tick comes is timing, not asserted.)
    t0 = [s - m.elapsed for s, m in zip(stamps, got)]
    assert max(t0) - min(t0) < 1e-6, t0
    assert abs((t0[0] - 50.0) / 0.02 - round((t0[0] - 50.0) / 0.02)) < 1e-6 and t0[0] > 50.0, t0[0]
    assert all(m.elapsed >= 0.0 for m in got) and all(a < b for a, b in zip(stamps, stamps[1:]))
    # the cube is on the goal (a tick behind it: ~1 mrad of the 28 mrad tolerance), and from the first
    # pose on the pose is never stale (one comes with each /clock tick): every step scores a point. (With the cube still at
    # the start, only the steps of the first ~0.8 s of sim time could: a timing-dependent count, which
    # a loaded machine's first ticks cut to 4 of 15 in a fresh-clone suite run.)
    assert all(m.region == WHITE for m in got), [(m.region, m.error) for m in got]
    assert [m.fit_count - got[0].fit_count for m in got] == list(range(len(got)))
    # the cube 0.5 rad away from the goal: GREEN, no more points
    sim["away"] = _yaw(goals.messages[-1]) + 0.5
    late = scores.wait_for(2, 60.0, predicate=lambda m: m.elapsed > 1.0 and abs(m.error) > 0.1)
    assert all(m.region == GREEN for m in late[:2]) and late[0].fit_count == late[1].fit_count
    g = [_yaw(m) for m in goals.snapshot() if m.header.stamp.sec >= 50]
    assert g[0] == pytest.approx(target(0.0), abs=1e-6)
    assert max(abs(y - target(0.0)) for y in g) > 0.02          # the target moves


def test_invalid_parameters_exit_2_and_runtime_changes_are_validated(launch_node, probe):
    bad = launch_node("bihap_eval", "game", params={"theta_s": 0.07}, expected_exit={2})
    assert bad.wait(timeout=20.0) == 2
    assert "invalid parameters" in bad.output() and "theta_n" in bad.output()

    launch_node("bihap_eval", "game", params={"scene": "discrete"})
    probe.wait_for_node("game", timeout=20.0)
    res = probe.set_parameters("game", {"min_jump": 0.9})         # > target_range
    assert not res[0].successful and "min_jump" in res[0].reason
    res = probe.set_parameters("game", {"trial_duration": -1.0})  # out of the declared range
    assert not res[0].successful
    assert probe.set_parameters("game", {"scene": "continuous"})[0].successful
    assert probe.get_parameters("game", ["scene", "min_jump"]) == {"scene": "continuous", "min_jump": 0.15}
    from std_srvs.srv import Trigger

    resp = probe.call(Trigger, "/bihap/game/restart", Trigger.Request(), timeout=10.0)
    assert resp.success and "scene=continuous" in resp.message
