"""Topic-level test harness: the pytest layer over :mod:`bihap_eval.graph`.

Processes, domain leases, params files and the rclpy probe are those of the experiments'
graph runner (:mod:`bihap_eval.graph.processes`, :mod:`bihap_eval.graph.client`; their
docstrings say what each does). Only what is specific to tests lives here:

- :class:`HarnessError`, an ``AssertionError`` (a failed wait is a test *failure*), and
  the thin subclasses that raise it: :class:`DomainLease`, :class:`NodeProcess`,
  :class:`NodeLauncher`, :class:`MessageLog`, :class:`GraphProbe`,
  :func:`resolve_executable`;
- :func:`resend_until`, for a test whose stimulus is one message (a probe's first samples on a
  new writer can be lost: see its docstring);
- the fixtures' call signatures: ``launch_node(pkg, exe, params={...}, ros_args=[...],
  args=[...], name=..., env=..., expected_exit=...)`` (``name`` renames the ROS node),
  ``GraphProbe(domain_id)``, and a probe's ``set_parameters`` returning the
  SetParametersResult list (tests assert on refusals) instead of raising.

Used through the fixtures of ``tests/conftest.py``:

``ros_domain``   a ROS_DOMAIN_ID (1..101) no other test *or experiment* on this machine
                 holds at the same time (the runner's lease and lock folder), set in
                 ``os.environ`` with localhost-only discovery for the test.
``launch_node``  a :class:`NodeLauncher`: starts ``<prefix>/lib/<pkg>/<exe>`` with its
                 output captured to a file. At the end of the test each process still
                 running gets SIGINT and must exit with an expected code (default
                 :data:`CLEAN_EXIT_CODES`); a failing test prints the logs.
``probe``        a :class:`GraphProbe`: a test-side rclpy node in its own context, spun
                 by an executor thread, with waits on events (no fixed sleeps).

Importing this module costs nothing (rclpy is imported when a probe is created).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from bihap_eval.graph import client as _client
from bihap_eval.graph import processes as _processes
from bihap_eval.graph.client import stamp_to_seconds
from bihap_eval.graph.processes import (
    CLEAN_EXIT_CODES,
    DOMAIN_IDS,
    DOMAIN_LOCK_DIR,
    ROS_ENV_REMOVED,
    GraphError,
    domain_environment,
    write_params_file,
)


class HarnessError(GraphError, AssertionError):
    """A harness wait or check failed; the message says what was expected."""


T = TypeVar("T")


def resend_until(publish: Callable[[], None], wait: Callable[[float], T], *, period: float = 0.5,
                 timeout: float = 60.0, what: str = "an answer") -> tuple[T, int]:
    """Call ``publish()``, then ``wait(period)``; repeat until ``wait`` returns instead of raising
    :class:`HarnessError`, for at most ``timeout`` s. Returns ``wait``'s result and how many times
    ``publish`` was called.

    Why a test that depends on *one* message needs this: a probe's writer created after the
    node's reader matches that reader at once (the probe's participant already knows it), so
    ``publisher(..., wait_for_subscribers=1)`` returns, but the node's reader matches the writer
    only when the probe's announcement of it reaches the node. A sample sent in between is
    dropped by the (volatile) reader and never repaired: a single stimulus can vanish (a fresh
    CI run lost the first ``/clock`` tick of an operator test this way). Once ``wait`` has seen
    the stimulus's effect, the node's reader has matched and later messages arrive reliably.
    """
    deadline = time.monotonic() + timeout
    sent = 0
    while True:
        publish()
        sent += 1
        try:
            return wait(period), sent
        except HarnessError:
            if time.monotonic() >= deadline:
                raise HarnessError(f"no {what} within {timeout:g} s ({sent} sends)") from None


#: The cube's rest position on the Shadow hand's palm, m (the sim's initial ``object_position``).
CUBE_REST_POSITION = (1.0, 0.87, 0.17)


def hand_observation(*, step: int = 0, yaw: float = 0.0, goal_yaw: float = 0.0, joint_seed: int | None = None):
    """A well-formed ``bihap_msgs/HandObservation``: the cube at :data:`CUBE_REST_POSITION` and at
    rest, yawed by ``yaw`` rad about z, the goal at the same position yawed by ``goal_yaw`` rad.

    ``joint_seed``: None leaves the 24 joint positions and velocities at zero; an int draws them
    (positions sd 0.3 rad, velocities sd 0.1 rad/s) from ``numpy.random.default_rng(joint_seed)``,
    so that two observations differ in every input the policy reads.
    """
    import math

    import numpy as np

    from bihap_msgs.msg import HandObservation

    m = HandObservation()
    m.step = step
    if joint_seed is None:
        m.joint_position = np.zeros(24)
        m.joint_velocity = np.zeros(24)
    else:
        rng = np.random.default_rng(joint_seed)
        m.joint_position = rng.normal(scale=0.3, size=24)
        m.joint_velocity = rng.normal(scale=0.1, size=24)
    m.object_linear_velocity = np.zeros(3)
    m.object_angular_velocity = np.zeros(3)
    m.object_position = np.array(CUBE_REST_POSITION)
    m.object_orientation = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    m.goal_position = np.array(CUBE_REST_POSITION)
    m.goal_orientation = np.array([0.0, 0.0, math.sin(goal_yaw / 2), math.cos(goal_yaw / 2)])
    return m


def resolve_executable(package: str, executable: str) -> Path:
    """:func:`bihap_eval.graph.processes.resolve_executable`, failing with HarnessError."""
    return _processes.resolve_executable(package, executable, error=HarnessError)


class DomainLease(_processes.DomainLease):
    """:class:`bihap_eval.graph.processes.DomainLease` (shared with experiments), HarnessError."""

    error = HarnessError


class NodeProcess(_processes.NodeProcess):
    """:class:`bihap_eval.graph.processes.NodeProcess`, HarnessError."""

    error = HarnessError


class NodeLauncher(_processes.NodeLauncher):
    """Starts node processes for one test; the fixture stops them at its end."""

    error = HarnessError
    not_found_error = HarnessError
    process_type = NodeProcess

    def __call__(self, package: str, executable: str, *, params: Mapping[str, Any] | None = None,
                 ros_args: Sequence[str] = (), args: Sequence[str] = (), name: str | None = None,
                 env: Mapping[str, str] | None = None,
                 expected_exit: Iterable[int] = CLEAN_EXIT_CODES) -> NodeProcess:
        """Start ``package``'s ``executable``; ``name`` renames the node (``__node:=``)."""
        return self.start_node(package, executable, params=params, node_name=name, ros_args=ros_args,
                               args=args, env=env, expected_exit=expected_exit)


class MessageLog(_client.MessageLog):
    """:class:`bihap_eval.graph.client.MessageLog`, HarnessError."""

    error = HarnessError


class GraphProbe(_client.GraphClient):
    """A test-side :class:`bihap_eval.graph.client.GraphClient` on the test's domain."""

    error = HarnessError
    log_type = MessageLog
    #: the SetParametersResult list: tests assert on refused values themselves
    set_parameters = _client.GraphClient.set_parameters_results

    def __init__(self, domain_id: int, name: str = "bihap_test_probe") -> None:
        super().__init__(name, domain_id)


__all__ = ["CLEAN_EXIT_CODES", "DOMAIN_IDS", "DOMAIN_LOCK_DIR", "ROS_ENV_REMOVED", "DomainLease", "GraphProbe",
           "HarnessError", "MessageLog", "NodeLauncher", "NodeProcess", "domain_environment",
           "resend_until", "resolve_executable", "stamp_to_seconds", "write_params_file"]
