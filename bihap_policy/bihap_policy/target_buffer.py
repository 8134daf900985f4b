"""The policy node's EF_t targets by stamp: which one answers an observation (rclpy-free).

Stamps are integer nanoseconds of the graph's clock (sim time in lockstep graphs), so equal
stamps compare equal. Two ways to pick the goal of an observation stamped ``t_obs``:

- **newest** (real time, the default): the newest target received, if it is not older than
  ``timeout`` before ``t_obs``: the lowest latency from the operator's hand.
- **causal** (lockstep experiments, ``wait_for_target``): the newest target stamped *at or
  before* ``t_obs``, never one from the observation's future. A reference generator that
  publishes ahead of the clock (``lead_periods``, so that step k + 1's target already waits
  when its observation arrives) then changes no goal, only when it is known.

:meth:`TargetBuffer.ready_for` tells a lockstep node whether the target of an observation can
still come (no target stamped at or after it yet) or not.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

__all__ = ["TargetBuffer", "Choice"]


@dataclass(frozen=True)
class Choice:
    """The goal picked for one observation: ``yaw`` (rad) or None with ``why`` ("none": no
    target at all; "stale": the candidate is older than the timeout)."""

    yaw: float | None
    why: str = ""


class TargetBuffer:
    """The last ``capacity`` targets (stamp ns, yaw rad), sorted by stamp."""

    def __init__(self, capacity: int = 16) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = capacity
        self._stamps: list[int] = []
        self._yaws: list[float] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, yaw: float) -> None:
        """Keep a target (a repeated stamp replaces the older one); the oldest go past ``capacity``."""
        i = bisect.bisect_left(self._stamps, stamp_ns)
        if i < len(self._stamps) and self._stamps[i] == stamp_ns:
            self._yaws[i] = yaw
            return
        self._stamps.insert(i, stamp_ns)
        self._yaws.insert(i, yaw)
        if len(self._stamps) > self.capacity:
            del self._stamps[0], self._yaws[0]

    def ready_for(self, t_obs_ns: int) -> bool:
        """True once a target stamped at or after ``t_obs_ns`` has arrived (the one for it, or a
        later one: waiting longer gains nothing)."""
        return bool(self._stamps) and self._stamps[-1] >= t_obs_ns

    def choose(self, t_obs_ns: int, timeout_ns: int, causal: bool) -> Choice:
        """The goal of an observation stamped ``t_obs_ns`` (see the module docstring)."""
        if not self._stamps:
            return Choice(None, "none")
        i = bisect.bisect_right(self._stamps, t_obs_ns) - 1 if causal else len(self._stamps) - 1
        if i < 0:
            return Choice(None, "none")  # every target is from the observation's future
        if t_obs_ns - self._stamps[i] > timeout_ns:
            return Choice(None, "stale")
        return Choice(self._yaws[i])
