"""The supervisor's own rclpy node in a graph's domain (experiments' client, tests' probe).

:class:`GraphClient` is one rclpy node in its own ``rclpy.Context`` (so it never shares
state with a node of the same process), initialised without signal handlers (Ctrl-C
stays the supervisor's ``KeyboardInterrupt``), spun by a ``SingleThreadedExecutor`` in a
daemon thread. The node has no parameters and offers no parameter services (six services
fewer in every wait of its executor, which rebuilds its wait set for each message). It offers:

- topics: :meth:`~GraphClient.subscribe` records a topic into a :class:`MessageLog`
  (messages with receive times; :meth:`MessageLog.wait_for` waits on a condition
  variable, no sleeps), :meth:`~GraphClient.wait_for_subscription_match`,
  :meth:`~GraphClient.wait_for_messages`, :meth:`~GraphClient.publisher` (optionally
  waiting for subscribers);
- the graph: :meth:`~GraphClient.wait_for_topic` / ``wait_for_publishers`` /
  ``wait_for_node`` (polled at 20 Hz: the ROS graph has no Python event);
- services: :meth:`~GraphClient.call` (waits for the service, then for the answer);
- parameters of other nodes: :meth:`~GraphClient.set_parameters_results` (the
  SetParametersResult list), :meth:`~GraphClient.set_parameters` (the same, but a refused
  value is an error), :meth:`~GraphClient.get_parameters` (Python values).

Waits raise the class attribute ``error`` (:class:`GraphError`; the test harness uses its
``AssertionError`` type). An exception in the spin thread is ignored only once the
context is shut down (a shutdown race); otherwise it propagates (printed by
``threading.excepthook``) so that a broken callback is not silent.

:class:`EventsNode` is the same kind of node for a hot path (the lockstep game's conductor,
~12 messages a step): spun by rclpy's ``EventsExecutor`` (C++ queue, no wait-set rebuild per
message; ~160 against ~560 µs of CPU a message on this 2-core machine), with every entity
created before it spins and none after (that executor hangs when another thread creates an
entity while it spins), so it has no service calls: use a :class:`GraphClient` beside it.

rclpy is imported when a client is created, so importing this module costs nothing.
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

from bihap_common.stamps import stamp_to_seconds  # noqa: F401 - re-exported (its home before bihap_common)
from bihap_eval.graph.processes import GraphError, poll_until

#: Default seconds of the waits below (they return as soon as the event happens).
WAIT_TIMEOUT = 20.0


class MessageLog:
    """Messages received on one subscription, with their receive times (monotonic s)."""

    error: ClassVar[type[Exception]] = GraphError

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self.received_at: list[float] = []
        #: the rclpy Subscription filling this log (set by :meth:`GraphClient.subscribe`)
        self.subscription: Any = None
        self._cond = threading.Condition()

    def append(self, msg: Any) -> None:
        """Subscription callback."""
        with self._cond:
            self.messages.append(msg)
            self.received_at.append(time.monotonic())
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self.messages)

    def snapshot(self) -> list[Any]:
        """A copy of the messages so far."""
        with self._cond:
            return list(self.messages)

    def wait_for(self, n: int, timeout: float,
                 predicate: Callable[[Any], bool] | None = None) -> list[Any]:
        """Wait until ``n`` messages (matching ``predicate``, if given) have arrived."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = self.messages if predicate is None else [m for m in self.messages if predicate(m)]
                if len(got) >= n:
                    return list(got)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self.error(f"got {len(got)} of {n} messages within {timeout:g} s")
                self._cond.wait(left)


class GraphClient:
    """An rclpy node in its own context, spun by an executor thread (see the module).

    Args:
        name: the node name.
        domain_id: the ROS domain (default ``$ROS_DOMAIN_ID``, which ``with Graph(...)``
            sets).
    """

    error: ClassVar[type[Exception]] = GraphError
    log_type: ClassVar[type[MessageLog]] = MessageLog

    def __init__(self, name: str = "bihap_runner", domain_id: int | None = None) -> None:
        import rclpy  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - lazy: rclpy-free at import time

        self._rclpy = rclpy
        self.context = rclpy.Context()
        dom = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
        rclpy.init(context=self.context, domain_id=dom, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._logs: dict[str, MessageLog] = {}
        self._closing = False
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException  # noqa: PLC0415 - lazy: rclpy-free at import time

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:
            if self.context.ok() and not self._closing:
                raise  # a failing callback, not a shutdown race
            # (after close() began: executor.shutdown destroys its guard condition under a running
            # handler, InvalidHandle, seen once in a fresh-clone suite run; or handles destroyed)

    def _poll(self, condition: Callable[[], Any], timeout: float, what: str) -> Any:
        """Re-check a graph condition at 20 Hz until true; ``error`` after ``timeout`` s."""
        return poll_until(condition, timeout, what, error=self.error)

    # topics -----------------------------------------------------------------
    def subscribe(self, topic: str, msg_type: type, qos: Any = 10) -> MessageLog:
        """Start recording ``topic`` (idempotent); the MessageLog fills as messages arrive."""
        log = self._logs.get(topic)
        if log is None:
            log = self.log_type()
            log.subscription = self.node.create_subscription(msg_type, topic, log.append, qos)
            self._logs[topic] = log
        return log

    def wait_for_subscription_match(self, log_or_sub: Any, n: int = 1,
                                    timeout: float = WAIT_TIMEOUT) -> int:
        """Wait until a subscription of this node has matched ``n`` publishers; their count.

        ``log_or_sub``: a :class:`MessageLog` from :meth:`subscribe` or an rclpy
        Subscription. A DDS writer delivers nothing (volatile durability) to a reader it
        has not matched yet, so a count of a node's messages is exact only from a
        message the node sends *after* the match. This waits for this side of the match
        (this node has discovered the other node's writer); the other node matches the
        reader independently, in no fixed order with its other endpoints. So wait here
        *before* creating what starts the node's stream (the publisher it waits for,
        the first input it answers): the node sees that later still. Where a node
        publishes unprompted, assert on the stream from the first message received.
        """
        sub = getattr(log_or_sub, "subscription", log_or_sub)
        if sub is None:
            raise self.error("wait_for_subscription_match: the MessageLog has no subscription "
                             "(make it with subscribe)")
        return self._poll(lambda: sub.get_publisher_count() >= n and sub.get_publisher_count(),
                          timeout, f"{sub.topic_name} did not match {n} publisher(s)")

    def wait_for_messages(self, topic: str, msg_type: type, n: int = 1, timeout: float = WAIT_TIMEOUT,
                          predicate: Callable[[Any], bool] | None = None, qos: Any = 10) -> list[Any]:
        """Subscribe if needed, then wait for ``n`` messages (matching ``predicate``)."""
        return self.subscribe(topic, msg_type, qos).wait_for(n, timeout, predicate)

    def publisher(self, topic: str, msg_type: type, qos: Any = 10,
                  wait_for_subscribers: int = 0, timeout: float = WAIT_TIMEOUT) -> Any:
        """A publisher; optionally wait until ``wait_for_subscribers`` have matched."""
        pub = self.node.create_publisher(msg_type, topic, qos)
        if wait_for_subscribers:
            self._poll(lambda: pub.get_subscription_count() >= wait_for_subscribers, timeout,
                       f"{topic} did not get {wait_for_subscribers} subscriber(s)")
        return pub

    # the graph ------------------------------------------------------------------
    def wait_for_topic(self, topic: str, timeout: float = WAIT_TIMEOUT) -> list[str]:
        """Wait until ``topic`` exists in the graph; its type names."""
        def types() -> list[str] | None:
            for name, type_names in self.node.get_topic_names_and_types():
                if name == topic:
                    return list(type_names)
            return None
        return self._poll(types, timeout, f"topic {topic} did not appear")

    def wait_for_publishers(self, topic: str, n: int = 1, timeout: float = WAIT_TIMEOUT) -> int:
        """Wait until ``topic`` has at least ``n`` publishers; their count."""
        return self._poll(lambda: self.node.count_publishers(topic) >= n and
                          self.node.count_publishers(topic), timeout,
                          f"{topic} did not get {n} publisher(s)")

    def wait_for_node(self, name: str, timeout: float = WAIT_TIMEOUT) -> bool:
        """Wait until a node called ``name`` (no namespace) is in the graph."""
        return self._poll(lambda: name in self.node.get_node_names(), timeout,
                          f"node {name} did not appear")

    # services / parameters ------------------------------------------------------
    def call(self, srv_type: type, name: str, request: Any, timeout: float = WAIT_TIMEOUT) -> Any:
        """Call a service and wait for its response."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise self.error(f"service {name} not available within {timeout:g} s")
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise self.error(f"service {name} did not answer within {timeout:g} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters_results(self, node_name: str, values: Mapping[str, Any],
                               timeout: float = WAIT_TIMEOUT) -> list[Any]:
        """Set parameters of a remote node; its SetParametersResult list (refusals included)."""
        from rcl_interfaces.srv import SetParameters  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.parameter import Parameter  # noqa: PLC0415 - lazy: rclpy-free at import time

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f"/{node_name}/set_parameters", req, timeout).results)

    def set_parameters(self, node_name: str, values: Mapping[str, Any],
                       timeout: float = WAIT_TIMEOUT) -> list[Any]:
        """Set parameters of a remote node; ``error`` when one is refused."""
        results = self.set_parameters_results(node_name, values, timeout)
        bad = [f"{k}: {r.reason}" for k, r in zip(values, results) if not r.successful]
        if bad:
            raise self.error(f"{node_name} refused parameters: {'; '.join(bad)}")
        return results

    def get_parameters(self, node_name: str, names: Sequence[str],
                       timeout: float = WAIT_TIMEOUT) -> dict[str, Any]:
        """Values of remote parameters (Python values)."""
        from rcl_interfaces.srv import GetParameters  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.parameter import parameter_value_to_python  # noqa: PLC0415 - lazy: rclpy-free at import time

        req = GetParameters.Request()
        req.names = list(names)
        res = self.call(GetParameters, f"/{node_name}/get_parameters", req, timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def close(self) -> None:
        """Stop spinning, then destroy the node, then shut the context down.

        The spin thread is joined *before* the node's handles go: ``executor.shutdown`` only
        waits for running callbacks, not for the spin thread to leave its wait set, and a node
        destroyed under that wait is a segfault of this process (seen once in a stressed suite
        run, in the wait's exit)."""
        self._closing = True
        try:
            self.executor.shutdown(timeout_sec=5.0)
            self._thread.join(timeout=5.0)  # (spin() returns once the executor is shut down)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)
            self._thread.join(timeout=5.0)


class EventsNode:
    """An rclpy node in its own context, spun by ``EventsExecutor`` in a daemon thread (see the module).

    Args:
        name: the node name.
        build: called with the node before spinning starts; creates every subscription,
            publisher and timer the node will ever have (publishing from any thread is fine
            later; creating is not).
        domain_id: the ROS domain (default ``$ROS_DOMAIN_ID``).
        spin_timeout: s, each ``spin_once``'s timeout: how soon :meth:`close` ends the thread
            (``spin_once``, not ``spin``: the thread then leaves the C++ wait regularly).

    The node has no parameter services. An exception in a callback propagates out of the
    spin thread (``threading.excepthook``) unless the node is closing.
    """

    def __init__(self, name: str, build: Callable[[Any], None], domain_id: int | None = None,
                 spin_timeout: float = 0.1) -> None:
        import rclpy  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - lazy: rclpy-free at import time

        self._rclpy = rclpy
        self.context = rclpy.Context()
        dom = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
        rclpy.init(context=self.context, domain_id=dom, signal_handler_options=SignalHandlerOptions.NO)
        self._stop = threading.Event()
        self.node = None
        self.executor = None
        try:
            self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
            build(self.node)
            self.executor = EventsExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self._destroy()
            raise
        self._spin_timeout = float(spin_timeout)
        self._thread = threading.Thread(target=self._spin, name=f"{name}-events", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=self._spin_timeout)
        except Exception:
            if not self._stop.is_set() and self.context.ok():
                raise

    def _destroy(self) -> None:
        try:
            if self.executor is not None:
                self.executor.shutdown(timeout_sec=5.0)
            if self.node is not None:
                self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def close(self) -> None:
        """Stop the spin thread (within ``spin_timeout``), then destroy the node and the context."""
        self._stop.set()
        self._thread.join(timeout=5.0 + self._spin_timeout)
        self._destroy()


__all__ = ["WAIT_TIMEOUT", "EventsNode", "GraphClient", "MessageLog", "stamp_to_seconds"]
