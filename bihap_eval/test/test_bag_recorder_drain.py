"""The recorder writes what its readers already hold when Ctrl-C comes (``spin_until_signal``'s drain).

A stop signal used to end the spin after the current callback: messages DDS had delivered
(and acknowledged to their publisher) but the executor had not taken yet were lost with the
queue. Here the recorder is not spun while 50 messages are published and acknowledged, so all
50 wait in its reader when the signal comes; the drain must write every one, in order.
"""
from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64

from bihap_eval.bags import storage as bagio
from bihap_eval.bags.recorder import RecorderNode
from bihap_eval.bags.ros_io import StopSignals, spin_until_signal
from bihap_eval.graph.processes import DomainLease, domain_environment

TOPIC = "/bihap_drain_test"
N = 50


@pytest.fixture
def context(monkeypatch):
    """An rclpy context on a leased domain with localhost-only discovery."""
    lease = DomainLease()
    for key, value in domain_environment(lease.domain_id).items():
        monkeypatch.setenv(key, value)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=lease.domain_id)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
        lease.release()


def _values(bag: Path) -> list[float]:
    return [deserialize_message(m.data, Float64).data for m in bagio.read_bag(bag) if m.topic == TOPIC]


@pytest.mark.parametrize("drain", [True, False], ids=["drain", "no-drain"])
def test_messages_waiting_in_the_reader_at_the_stop_are_written(context, tmp_path: Path, drain: bool) -> None:
    out = tmp_path / "bag"
    rec = RecorderNode(context=context, parameter_overrides=[
        Parameter("output", value=str(out)), Parameter("topics", value=[TOPIC]),
        Parameter("poll_period", value=0.05)])
    talker = rclpy.create_node("bihap_drain_talker", context=context)
    pub = talker.create_publisher(Float64, TOPIC, QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(rec)
    try:
        # spun until it records: the recorder subscribed (graph poll) and its reader matched ours
        deadline = time.monotonic() + 30.0
        while rec.drain_progress() == 0 and time.monotonic() < deadline:
            pub.publish(Float64(data=-1.0))
            executor.spin_once(timeout_sec=0.05)
        assert rec.drain_progress() > 0, "the recorder never recorded the warm-up"
        executor.remove_node(rec)  # not spun from here: what arrives waits in its reader
        for k in range(N):
            pub.publish(Float64(data=float(k)))
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
        stop = StopSignals()
        stop.received = signal.SIGINT  # Ctrl-C before the node spins again
        spin_until_signal(rec, stop, drain=rec.drain_progress if drain else None)
    finally:
        executor.shutdown(timeout_sec=1.0)
        rec.close()
        talker.destroy_node()
        rec.destroy_node()
    got = [v for v in _values(out) if v >= 0.0]
    if drain:
        assert got == [float(k) for k in range(N)]
    else:  # the control: without the drain the queue is lost (the behaviour this fixes)
        assert got == []
