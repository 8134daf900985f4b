"""Pacing of report-driven messages (rclpy-free): publish on the device's own reports, at most
``rate`` Hz, and keep a silent stream alive.

The bridge publishes ``/bihap/device/state`` when the device reports its motor instead of on a
timer of its own; :class:`ReportPacer` decides which reports to turn into messages and when a
keep-alive is due.
"""

from __future__ import annotations

import threading


class ReportPacer:
    """Which device reports become messages (thread-safe).

    Args:
        rate: most messages per second driven by reports, Hz (> 0).
        keepalive_period: a message at least this often, also without reports, s (> 0).

    :meth:`report` is due-time limited on the reports' own times (host-mapped device stamps,
    s), so reports at exactly ``rate`` all pass (one up to a tenth of a period early counts)
    and faster ones are thinned to ``rate`` on average; after a gap it resynchronises.
    :meth:`keepalive_due` says whether nothing was sent for ``keepalive_period``.
    """

    def __init__(self, rate: float, keepalive_period: float) -> None:
        if not (rate > 0.0 and keepalive_period > 0.0):
            raise ValueError(f"rate = {rate}, keepalive_period = {keepalive_period}: both must be > 0")
        self.period = 1.0 / rate
        self.keepalive_period = keepalive_period
        self._lock = threading.Lock()
        self._next_due = float("-inf")  # report time of the next report-driven message
        self._last_sent = float("-inf")  # clock time of the last message

    def report(self, at: float, now: float) -> bool:
        """A report stamped ``at`` arrived at clock time ``now`` (s): True when it is due (sent)."""
        with self._lock:
            if at < self._next_due - 0.1 * self.period:
                return False
            due = self._next_due + self.period
            self._next_due = due if due > at - self.period else at + self.period
            self._last_sent = now
            return True

    def sent(self, now: float) -> None:
        """A message went out at clock time ``now`` without a report (keep-alive, link change)."""
        with self._lock:
            self._last_sent = now

    def keepalive_due(self, now: float) -> bool:
        """True when nothing was sent for ``keepalive_period`` (clock time ``now``, s)."""
        with self._lock:
            return now - self._last_sent >= self.keepalive_period
