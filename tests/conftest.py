"""Fixtures of the cross-package integration tests (real processes over real topics).

See ``tests/harness.py`` for what each gives. Every test in tests/ runs in its own
ROS domain (``ros_domain`` is autouse here); package unit tests (``<pkg>/test``) do
not see these fixtures and need no ROS graph.
"""
from __future__ import annotations

import os
import signal
from collections.abc import Iterator

import pytest
from harness import CLEAN_EXIT_CODES, ROS_ENV_REMOVED, DomainLease, GraphProbe, NodeLauncher, domain_environment

_PROCS_KEY = pytest.StashKey[NodeLauncher]()

# Tests stop node processes and CLIs with SIGINT (Ctrl-C). A child inherits an *ignored*
# SIGINT across exec (a suite started as a background job of a non-interactive shell, or
# under nohup), and then a Python CLI never sees its KeyboardInterrupt. Catching SIGINT
# here makes every child start with the default disposition: caught signals reset at exec.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID held by this test alone (machine-wide), localhost discovery."""
    lease = DomainLease()
    for key, value in domain_environment(lease.domain_id).items():
        monkeypatch.setenv(key, value)
    for key in ROS_ENV_REMOVED:
        monkeypatch.delenv(key, raising=False)
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def launch_node(request: pytest.FixtureRequest, tmp_path, ros_domain: int) -> Iterator[NodeLauncher]:
    """``launch_node(pkg, exe, params={...}, ros_args=[...])`` -> NodeProcess.

    At teardown every process still running is stopped with SIGINT and must exit
    cleanly (exit code in its ``expected_exit``, default {0}); a process that the
    test stopped itself is checked by the test.
    """
    launcher = NodeLauncher(tmp_path, env=dict(os.environ))
    request.node.stash[_PROCS_KEY] = launcher
    yield launcher
    unclean = [f"{problem} after SIGINT" for node, rc in launcher.stop_all()
               if (problem := node.exit_problem(rc)) is not None]
    if unclean:
        pytest.fail("unclean node exit: " + "; ".join(unclean) + " (logs below)", pytrace=False)


@pytest.fixture
def probe(ros_domain: int) -> Iterator[GraphProbe]:
    """A test-side rclpy node (own context, own domain) spun by a background thread."""
    p = GraphProbe(ros_domain)
    try:
        yield p
    finally:
        p.close()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """When a test (or its teardown) fails, attach the output of its node processes."""
    report = yield
    launcher = item.stash.get(_PROCS_KEY, None)
    if launcher is not None and report.failed:
        for node in launcher.processes:
            text = node.output() or "(no output)"
            lines = text.splitlines()
            if len(lines) > 200:
                text = "\n".join(["... (%d lines cut)" % (len(lines) - 200), *lines[-200:]])
            report.sections.append(
                (f"node {node.label} exit={node.returncode} argv={' '.join(node.argv[1:])}", text))
    return report


__all__ = ["CLEAN_EXIT_CODES"]
