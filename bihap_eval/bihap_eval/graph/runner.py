"""Run a set of node executables as one ROS graph: the experiments' entry point.

Used by the experiments (``bihap_eval.experiments``), the demo (``bihap_eval.demo``), the
station CLI and ``bihap_eval/scripts``. The machinery lives in two modules that the test
harness (``tests/harness.py``) uses as well, re-exported here:

- :mod:`bihap_eval.graph.processes` (rclpy-free): :class:`Graph` (a context manager:
  leased ``ROS_DOMAIN_ID``, localhost discovery, each :class:`NodeSpec` started like
  ``ros2 run`` via :func:`resolve_executable` with a ``--params-file``, output in
  ``<workdir>/logs/<label>.log``, stop with SIGINT newest first so a recorder started
  first finalises its bag last, exit codes checked), :class:`DomainLease`,
  :func:`write_params_file`, :class:`NodeProcess` (alias ``NodeProc``);
- :mod:`bihap_eval.graph.client`: :class:`GraphClient`, the runner's own rclpy node in
  the graph's domain (subscriptions, service calls, remote parameters), spun in a thread.

Here: :class:`Progress` prints steps done, rate and ETA (to stderr, so ``--json`` output on
stdout stays clean); :func:`sigterm_as_interrupt`.

Ctrl-C: node processes run in their own sessions, so a terminal Ctrl-C reaches only
the runner; its ``KeyboardInterrupt`` leaves the ``with Graph(...)`` block, which
stops every node with SIGINT; the recorder finalises the bag on SIGINT, so the bag
stays readable. :func:`sigterm_as_interrupt` makes SIGTERM behave the same.
"""
from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from bihap_eval.graph.client import GraphClient, MessageLog
from bihap_eval.graph.processes import (
    DomainLease,
    ExecutableNotFound,
    Graph,
    GraphError,
    NodeProcess,
    NodeSpec,
    resolve_executable,
    write_params_file,
)
from bihap_eval.workspace import git_revision

#: The running-node type under its former name.
NodeProc = NodeProcess


def sigterm_as_interrupt() -> Callable[[], None]:
    """Make SIGTERM raise KeyboardInterrupt in the main thread (graceful stop); returns an undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(_sig: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, old)


# ------------------------------------------------------------------------ progress
def wait_on_condition(cond: threading.Condition, pred: Callable[[], Any], timeout: float,
                      failure: Callable[[], str], graph: Graph | None = None,
                      tick: Callable[[], None] | None = None, period: float = 0.5) -> None:
    """Wait until ``pred()`` (called holding ``cond``) is true; GraphError(``failure()``) after ``timeout`` s.

    Every ``period`` s at most (and at each notify) the lock is released to check that the
    graph's required nodes are alive and to call ``tick()`` (e.g. to re-send a request).
    """
    deadline = time.monotonic() + timeout
    with cond:
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                raise GraphError(failure())
            cond.wait(min(left, period))
            if graph is None and tick is None:
                continue
            cond.release()
            try:
                if graph is not None:
                    graph.check_alive()
                if tick is not None:
                    tick()
            finally:
                cond.acquire()


class Progress:
    """Progress lines ``label: done/total (pct) rate/s ETA`` at most every ``period`` s (stderr)."""

    def __init__(self, label: str, total: float, unit: str = "steps", period: float = 2.0,
                 stream: Any = None, enabled: bool = True) -> None:
        self.label, self.total, self.unit, self.period = label, float(total), unit, period
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.monotonic()
        self._last = -math.inf
        self.done = 0.0

    def update(self, done: float, extra: str = "", force: bool = False) -> None:
        """Report ``done`` units so far (printed when ``period`` has passed or ``force``)."""
        self.done = float(done)
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < self.period):
            return
        self._last = now
        print(self.line(now) + (f"  {extra}" if extra else ""), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        """The current progress line."""
        elapsed = (time.monotonic() if now is None else now) - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        pct = 100.0 * self.done / self.total if self.total > 0 else 100.0
        eta = f"{left:5.0f} s" if math.isfinite(left) else "    ? s"
        return (f"[{self.label}] {self.done:.0f}/{self.total:.0f} {self.unit} ({pct:5.1f} %)  "
                f"{rate:6.1f} {self.unit}/s  elapsed {elapsed:5.0f} s  ETA {eta}")


__all__ = ["DomainLease", "ExecutableNotFound", "Graph", "GraphClient", "GraphError", "MessageLog", "NodeProc",
           "NodeProcess", "NodeSpec", "Progress", "git_revision", "resolve_executable", "sigterm_as_interrupt",
           "wait_on_condition", "write_params_file"]
