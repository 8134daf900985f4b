"""The feedback node's input core: freshness, goal selection, zero-output reasons."""
from __future__ import annotations

import math

from bihap_feedback.inputs import FeedbackInputs

MS = 1_000_000  # ns


def test_object_pose_freshness_gives_the_reason_for_a_zero_output() -> None:
    inp = FeedbackInputs(input_timeout=0.2)
    assert inp.step_inputs(0).reason == "no object pose received"
    inp.store_yaw("task_goal", 0.5, 0)
    inp.store_yaw("object", 0.1, 10 * MS)
    s = inp.step_inputs(100 * MS)
    assert s.reason == "" and s.goal == 0.5 and s.goal_source == "task" and s.object_yaw == 0.1
    assert inp.step_inputs(211 * MS).reason.startswith("object pose stale (0.201")
    assert not inp.store_yaw("object", math.nan, 220 * MS)
    assert inp.step_inputs(221 * MS).reason == "object pose non-finite"  # poisoned until a good one
    assert inp.store_yaw("object", 0.2, 230 * MS) and inp.step_inputs(231 * MS).reason == ""


def test_task_goal_beats_the_target_and_the_target_is_wanted_only_without_one() -> None:
    inp = FeedbackInputs(input_timeout=0.2, task_goal_timeout=1.0)
    inp.store_yaw("object", 0.0, 0)
    assert inp.wants_target(0)
    inp.store_yaw("target", -0.3, 0)
    assert inp.select_goal(50 * MS) == (-0.3, "end_effect_target")
    assert inp.select_goal(300 * MS)[1].startswith("end-effect target stale")
    inp.store_yaw("task_goal", 0.7, 400 * MS)
    assert not inp.wants_target(400 * MS) and inp.select_goal(450 * MS) == (0.7, "task")
    # the task goal times out after task_goal_timeout: the target is wanted again
    assert inp.wants_target(1_401 * MS)
    inp.goal_fallback_to_target = False
    assert not inp.wants_target(1_401 * MS)
    assert inp.select_goal(1_401 * MS) == (None, "no task goal (fallback off)")


def test_yaws_are_unwrapped_per_input_and_device_state_is_optional() -> None:
    inp = FeedbackInputs(input_timeout=0.2)
    inp.store_yaw("object", 3.1, 0)
    inp.store_yaw("object", -3.1, MS)  # crossed +-pi: continuous
    assert math.isclose(inp.object.value, 2 * math.pi - 3.1, abs_tol=1e-12)
    inp.store_yaw("task_goal", 0.0, MS)
    assert inp.step_inputs(2 * MS).flywheel_speed is None           # never received
    assert inp.store_device(12.0, True, 2 * MS)                      # connection change reported
    assert not inp.store_device(13.0, True, 3 * MS)
    assert inp.step_inputs(4 * MS).flywheel_speed == 13.0
    inp.store_device(14.0, False, 5 * MS)
    assert inp.step_inputs(6 * MS).flywheel_speed is None            # disconnected: meaningless
    inp.store_dropped(True, 6 * MS)
    assert inp.step_inputs(7 * MS).dropped and not inp.step_inputs(300 * MS).dropped  # stale flag


def test_pose_yaw_rejects_non_finite_poses_and_zero_quaternions() -> None:
    from bihap_feedback.inputs import pose_yaw

    half = 0.35
    assert abs(pose_yaw((0.0, 0.0, 0.1), (0.0, 0.0, math.sin(half), math.cos(half))) - 0.7) < 1e-12
    assert abs(pose_yaw((0.0, 0.0, 0.1), (0.0, 0.0, 3 * math.sin(half), 3 * math.cos(half))) - 0.7) < 1e-12
    assert math.isnan(pose_yaw((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))
    assert math.isnan(pose_yaw((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)))
    assert math.isnan(pose_yaw((0.0, 0.0, 0.0), (0.0, 0.0, math.inf, 1.0)))


def test_keepalive_steps_only_when_no_event_did_for_a_period() -> None:
    from bihap_feedback.inputs import keepalive_due

    period = 40 * MS
    assert keepalive_due(0, None, period, True)  # no step yet
    assert not keepalive_due(30 * MS, 0, period, True)  # an event stepped 30 ms ago
    assert keepalive_due(40 * MS, 0, period, True)  # the last step was the keep-alive's own
    assert keepalive_due(5 * MS, 10 * MS, period, True)  # the clock went back (sim time reset)
    assert keepalive_due(1 * MS, 0, period, False)  # timer-driven: every tick steps


def test_keepalive_after_an_event_waits_for_more_than_a_period() -> None:
    """On a shared tick (lockstep sim time) the event a period old is the last tick's: no second step."""
    from bihap_feedback.inputs import keepalive_due

    period = 40 * MS
    assert not keepalive_due(40 * MS, 0, period, True, last_step_was_event=True)
    assert keepalive_due(40 * MS + 1, 0, period, True, last_step_was_event=True)
    assert keepalive_due(80 * MS, 0, period, True, last_step_was_event=True)  # the events stopped
    assert not keepalive_due(30 * MS, 0, period, True, last_step_was_event=True)
    assert keepalive_due(5 * MS, 10 * MS, period, True, last_step_was_event=True)  # sim time reset
    assert keepalive_due(40 * MS, 0, period, False, last_step_was_event=True)  # timer-driven


def test_lockstep_ticks_give_one_step_per_pose_and_a_keepalive_once_poses_stop() -> None:
    """A timer and poses on the same 40 ms ticks, the timer's callback first on each tick (the
    order that sent two commands a pose): one step a tick while poses come, then the keep-alive
    every tick from the second tick after the last pose."""
    from bihap_feedback.inputs import keepalive_due

    period, last, was_event, steps = 40 * MS, None, False, []
    for k in range(1, 11):
        now = k * period
        if keepalive_due(now, last, period, True, was_event):
            last, was_event = now, False
            steps.append((k, "keep-alive"))
        if k <= 5:  # poses on ticks 1..5
            last, was_event = now, True
            steps.append((k, "pose"))
    assert steps[:6] == [(1, "keep-alive"), (1, "pose"), (2, "pose"), (3, "pose"), (4, "pose"), (5, "pose")]
    assert steps[6:] == [(7, "keep-alive"), (8, "keep-alive"), (9, "keep-alive"), (10, "keep-alive")]


def test_a_repeated_task_goal_is_not_news_a_changed_or_returning_one_is() -> None:
    inp = FeedbackInputs(task_goal_timeout=0.5)
    assert inp.store_task_goal(0.3, 0) == (True, True)             # the first goal
    assert inp.store_task_goal(0.3, 40 * MS) == (True, False)      # the game's per-step repeat
    assert inp.task_goal.received_ns == 40 * MS                     # ... still refreshes its age
    assert inp.store_task_goal(0.3 + 1e-9, 80 * MS) == (True, True)  # any change is news
    assert inp.store_task_goal(math.nan, 120 * MS) == (False, True)  # poisoned: step to a zero output
    assert inp.store_task_goal(0.3, 160 * MS) == (True, True)        # good again after the poison
    assert inp.store_task_goal(0.3, 900 * MS) == (True, True)        # replaces a timed-out goal
    assert inp.select_goal(900 * MS) == (0.3, "task")
    wrapped = FeedbackInputs()
    wrapped.store_task_goal(math.pi - 0.01, 0)
    assert wrapped.store_task_goal(math.pi - 0.01, 1) == (True, False)  # unwrapped alike: a repeat
