"""When to send the last EF_t again for readers that matched after it went out (rclpy-free).

A lockstep graph's clock stands still until the policy answers, and the policy waits for the
target of the observation it holds: a target published before the policy's reader had matched
the generator's writer is lost to it (volatile QoS keeps no history for late readers), and the
graph stops until the sim's ``lockstep_timeout`` steps on with the wrong goal. Matching is per
side, so a reader the writer already counts may still miss a sample sent within milliseconds of
the match (see ``bihap_sim.sim_node.START_SETTLE``).

:class:`LateReaderResend` says when to publish the last sample once more: the stream has stood
still for ``settle_s`` (a flowing stream reaches a late reader with its next sample anyway), and
the writer's reader count has grown, or changed around the last publish, and then stayed the same
for ``settle_s``. A resend is the same message (same stamp), so a reader that got it already sees
one repeated stamp, which the policy's target buffer takes as the same target.

Times are seconds on a monotonic clock; counts are the writer's matched reader counts.
"""
from __future__ import annotations

import math

__all__ = ["LateReaderResend", "SETTLE_S"]

SETTLE_S = 0.5
"""s a reader count (and a stalled stream) must stay unchanged before the last sample is re-sent."""


class LateReaderResend:
    """Tracks the writer's reader count and the last publish; :meth:`due` says when to re-send."""

    def __init__(self, settle_s: float = SETTLE_S) -> None:
        if not settle_s > 0.0:
            raise ValueError(f"settle_s must be > 0 (got {settle_s})")
        self.settle_s = settle_s
        self._count = 0
        self._changed_at = -math.inf
        self._published_at: float | None = None
        self._covered = 0  # readers the last sample surely reached (-1: not sure of any)

    def _observe(self, now_s: float, count: int) -> None:
        if count != self._count:
            self._count, self._changed_at = count, now_s
            self._covered = min(self._covered, count)  # a reader left: its successor missed it

    def published(self, now_s: float, count: int) -> None:
        """A new sample went out at ``now_s`` with ``count`` readers matched."""
        self._observe(now_s, count)
        self._published_at = now_s
        self._covered = count if now_s - self._changed_at >= self.settle_s else -1

    def due(self, now_s: float, count: int) -> bool:
        """True if the last sample should be sent again now (then it counts as sent to all)."""
        self._observe(now_s, count)
        if self._published_at is None or count <= 0 or count <= self._covered:
            return False
        if now_s - self._published_at < self.settle_s or now_s - self._changed_at < self.settle_s:
            return False
        self._covered = count
        return True
