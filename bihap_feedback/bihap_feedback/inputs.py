"""The feedback node's inputs: freshness, goal selection and the reason for a zero output.

rclpy-free. Times are integers in nanoseconds on the node clock (sim time works); angles are
unwrapped yaws in rad. :class:`FeedbackInputs` holds the latest value of each input and when it
was received, and :meth:`FeedbackInputs.step_inputs` turns them into what one strategy step
needs (:class:`StepInputs`), with the reason when the output must be zero:

- the object pose is missing, older than ``input_timeout`` or non-finite;
- no goal: the task goal (on-change topic) holds until replaced, or for ``task_goal_timeout``
  s when that is > 0; without one, the end-effect target is the goal when
  ``goal_fallback_to_target`` and it is fresh and finite;
- device state and the drop flag are optional: stale device state (or a disconnected device)
  turns the momentum taper off; a stale drop flag reads as not dropped.

:func:`pose_yaw` turns a pose message's fields into the yaw stored; :func:`keepalive_due` is the
keep-alive timer's rule (step only when no event did for a period).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .geometry import YawUnwrapper, is_finite, yaw_from_quaternion


def pose_yaw(position: tuple[float, float, float], orientation: tuple[float, float, float, float]) -> float:
    """Yaw (rad) of a pose (position m, quaternion x, y, z, w); NaN when any field is non-finite
    or the quaternion has (near) zero norm."""
    if not is_finite(*position):
        return math.nan
    return yaw_from_quaternion(*orientation)


def keepalive_due(now_ns: int, last_step_ns: int | None, period_ns: int, event_driven: bool,
                  last_step_was_event: bool = False) -> bool:
    """Whether the timer at ``now_ns`` must step: always when not event-driven; else when no step
    happened yet, the clock went back (sim time reset), or the last step is a period old (ns).

    After an event's step the keep-alive waits for *more* than a period (``last_step_was_event``):
    on a clock that the events tick on too (sim time in a lockstep graph: /clock, the pose and
    this timer all advance by one 40 ms period), the event a period old is the last tick's, and
    this tick's is on its way; stepping at exactly a period sent a second command for every pose
    (session 13: 2.9 commands a step in the game graph, each to the bridge, the recorder, the
    conductor and the operator). Once the events stop, the keep-alive steps one period later than
    before, then every period (a keep-alive's own step needs only a period)."""
    if not event_driven or last_step_ns is None or now_ns < last_step_ns:
        return True
    age = now_ns - last_step_ns
    return age > period_ns if last_step_was_event else age >= period_ns


@dataclass
class InputSlot:
    """Latest value of one input and when it was received (node clock, ns)."""

    value: float = math.nan
    received_ns: int | None = None

    def age(self, now_ns: int) -> float:
        """Seconds since receipt; +inf when never received or received 'in the future'."""
        if self.received_ns is None or now_ns < self.received_ns:
            return math.inf
        return (now_ns - self.received_ns) * 1e-9

    def age_text(self, now_ns: int) -> str:
        """The age for diagnostics: seconds with 3 decimals, or 'never'."""
        a = self.age(now_ns)
        return "never" if math.isinf(a) else f"{a:.3f}"


@dataclass(frozen=True)
class StepInputs:
    """What one strategy step needs.

    Attributes:
        goal: goal yaw (rad) or None.
        goal_source: ``task``, ``end_effect_target`` or why there is no goal.
        object_yaw: unwrapped cube yaw (rad), possibly NaN.
        flywheel_speed: rad/s, or None when the device state is stale or disconnected.
        dropped: the cube fell (a fresh drop flag says so).
        reason: why the output must be zero; empty when the step is valid.
    """

    goal: float | None
    goal_source: str
    object_yaw: float
    flywheel_speed: float | None
    dropped: bool
    reason: str


@dataclass
class FeedbackInputs:
    """The feedback node's input state (see module docstring).

    Args:
        input_timeout: s; object pose, fallback target and device state older than this are stale.
        task_goal_timeout: s; a task goal older than this no longer counts (0: holds until replaced).
        goal_fallback_to_target: use the end-effect target while no task goal counts.
    """

    input_timeout: float = 0.2
    task_goal_timeout: float = 0.0
    goal_fallback_to_target: bool = True
    object: InputSlot = field(default_factory=InputSlot)
    task_goal: InputSlot = field(default_factory=InputSlot)
    target: InputSlot = field(default_factory=InputSlot)
    flywheel: InputSlot = field(default_factory=InputSlot)
    flywheel_connected: bool = False
    dropped: InputSlot = field(default_factory=lambda: InputSlot(value=0.0))
    _unwrappers: dict[str, YawUnwrapper] = field(default_factory=lambda: {
        "object": YawUnwrapper(), "task_goal": YawUnwrapper(), "target": YawUnwrapper()})

    def store_yaw(self, name: str, yaw: float, now_ns: int) -> bool:
        """Store a yaw (rad, wrapped) for ``object``, ``task_goal`` or ``target``; False (and the
        input poisoned until a good one arrives) when it is not finite."""
        slot: InputSlot = getattr(self, name)
        ok = math.isfinite(yaw)
        slot.value = self._unwrappers[name](yaw) if ok else math.nan
        slot.received_ns = now_ns
        return ok

    def store_task_goal(self, yaw: float, now_ns: int) -> tuple[bool, bool]:
        """Store a task goal (as :meth:`store_yaw`); returns ``(ok, news)``. ``news`` is False for a
        repeat: the same yaw as the task goal that already counts, so a step would see no new input
        (a game sends its goal with every scored pose, and again every ``goal_republish_period``;
        while its target holds each is a repeat). A goal that is new, changed, non-finite, or
        that replaces a timed-out one is news."""
        counted, before = self.task_goal_counts(now_ns), self.task_goal.value
        ok = self.store_yaw("task_goal", yaw, now_ns)
        return ok, not ok or not counted or self.task_goal.value != before

    def store_device(self, speed: float, connected: bool, now_ns: int) -> bool:
        """Store the flywheel speed (rad/s; NaN is kept and makes the next step invalid) and the
        connected flag; returns whether ``connected`` changed."""
        changed = bool(connected) != self.flywheel_connected
        self.flywheel.value = float(speed)
        self.flywheel_connected = bool(connected)
        self.flywheel.received_ns = now_ns
        return changed

    def store_dropped(self, dropped: bool, now_ns: int) -> None:
        """Store the sim's drop flag."""
        self.dropped.value = 1.0 if dropped else 0.0
        self.dropped.received_ns = now_ns

    def task_goal_counts(self, now_ns: int) -> bool:
        """A task goal was received and has not timed out."""
        return self.task_goal.received_ns is not None and (
            self.task_goal_timeout <= 0.0 or self.task_goal.age(now_ns) <= self.task_goal_timeout)

    def wants_target(self, now_ns: int) -> bool:
        """The end-effect target can be the goal now (subscribe to it only then)."""
        return self.goal_fallback_to_target and not self.task_goal_counts(now_ns)

    def select_goal(self, now_ns: int) -> tuple[float | None, str]:
        """(goal yaw or None, its source or why there is none)."""
        if self.task_goal_counts(now_ns):
            if not math.isfinite(self.task_goal.value):
                return None, "task goal non-finite"
            return self.task_goal.value, "task"
        if not self.goal_fallback_to_target:
            return None, "no task goal (fallback off)"
        if self.target.received_ns is None:
            return None, "no goal: neither task goal nor end-effect target received"
        age = self.target.age(now_ns)
        if age > self.input_timeout:
            return None, f"end-effect target stale ({age:.3f} s)"
        if not math.isfinite(self.target.value):
            return None, "end-effect target non-finite"
        return self.target.value, "end_effect_target"

    def step_inputs(self, now_ns: int) -> StepInputs:
        """Everything one strategy step at ``now_ns`` needs (see :class:`StepInputs`)."""
        goal, source = self.select_goal(now_ns)
        obj_age = self.object.age(now_ns)
        if self.object.received_ns is None:
            reason = "no object pose received"
        elif obj_age > self.input_timeout:
            reason = f"object pose stale ({obj_age:.3f} s)"
        elif not math.isfinite(self.object.value):
            reason = "object pose non-finite"
        elif goal is None:
            reason = source
        else:
            reason = ""
        flywheel = None
        if self.flywheel_connected and self.flywheel.age(now_ns) <= self.input_timeout:
            flywheel = self.flywheel.value  # a disconnected device's speed means nothing
        dropped = self.dropped.age(now_ns) <= self.input_timeout and self.dropped.value > 0.5
        return StepInputs(goal, source, self.object.value, flywheel, dropped, reason)
