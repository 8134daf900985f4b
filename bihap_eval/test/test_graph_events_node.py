"""bihap_eval.graph.client.EventsNode: built before it spins, takes messages, closes cleanly."""
from __future__ import annotations

import threading
import time

import pytest
from std_msgs.msg import Float64

from bihap_eval.graph.client import EventsNode, GraphClient
from bihap_eval.graph.processes import DomainLease, domain_environment


@pytest.fixture
def domain(monkeypatch):
    """A leased ROS domain, with localhost-only discovery (read when each context starts)."""
    lease = DomainLease()
    try:
        for key, value in domain_environment(lease.domain_id).items():
            monkeypatch.setenv(key, value)
        yield lease.domain_id
    finally:
        lease.release()


def test_a_built_subscription_receives_what_a_client_publishes(domain: int):
    got: list[float] = []
    ten = threading.Event()

    def on_msg(msg: Float64) -> None:
        got.append(msg.data)
        if len(got) >= 10:
            ten.set()

    built: list[str] = []

    def build(node) -> None:
        built.append(node.get_name())
        node.create_subscription(Float64, "/events_node_test", on_msg, 10)

    events = EventsNode("events_node_test", build, domain_id=domain)
    client = GraphClient("events_node_test_client", domain_id=domain)
    try:
        assert built == ["events_node_test"]
        pub = client.publisher("/events_node_test", Float64, wait_for_subscribers=1)
        client.wait_for_node("events_node_test")
        # the subscriber may match the writer after it matched the reader: publish until ten arrive
        deadline, k = time.monotonic() + 60.0, 0
        while time.monotonic() < deadline:
            pub.publish(Float64(data=float(k)))
            k += 1
            if ten.wait(0.05):
                break
        assert ten.is_set(), f"only {len(got)} messages arrived"
        assert got == sorted(got) and len(set(got)) == len(got)  # in order, none twice
    finally:
        client.close()
        events.close()
    assert not events._thread.is_alive()
    assert not events.context.ok()


def test_a_failing_build_leaves_no_context_behind(domain: int):
    contexts = []

    def build(node) -> None:
        contexts.append(node.context)
        raise RuntimeError("bad build")

    with pytest.raises(RuntimeError, match="bad build"):
        EventsNode("events_node_bad", build, domain_id=domain)
    assert len(contexts) == 1 and not contexts[0].ok()
