"""Scripted runs of the strategy for the bihap_feedback tests."""

from __future__ import annotations

from typing import Callable, Iterable

from bihap_feedback.strategy import FeedbackOutput, FeedbackParams, FeedbackStrategy, TaskState

DT = 0.04  # the simulator's control step (s)


def run_script(
    goal: Callable[[float], float],
    obj: Callable[[float], float],
    duration: float,
    *,
    params: FeedbackParams | None = None,
    dropped: Callable[[float], bool] = lambda t: False,
    flywheel: Callable[[float], float | None] = lambda t: None,
    dt: float = DT,
) -> list[FeedbackOutput]:
    """Run a fresh strategy over scripted goal/object yaw trajectories (rad) of time (s)."""
    s = FeedbackStrategy(params)
    out = []
    n = int(round(duration / dt))
    for k in range(n + 1):
        t = k * dt
        out.append(s.update(t, goal(t), obj(t), dropped=dropped(t), flywheel_speed=flywheel(t)))
    return out


def compress(states: Iterable[TaskState]) -> list[TaskState]:
    """The state sequence with consecutive repeats removed."""
    seq: list[TaskState] = []
    for s in states:
        if not seq or seq[-1] is not s:
            seq.append(s)
    return seq
