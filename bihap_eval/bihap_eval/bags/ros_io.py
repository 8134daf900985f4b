"""rclpy helpers shared by the recorder and player nodes (the only bag module importing rclpy).

- :func:`get_message`: the Python message class of ``pkg/msg/Name`` (what
  ``rosidl_runtime_py.utilities.get_message`` does; that package is not among the
  ROS wheels here, so it is re-done with importlib).
- QoS conversion between rclpy endpoint info and the bag's ``offered_qos_profiles``.
- :class:`StopSignals` / :func:`spin_until_signal`: SIGINT/SIGTERM handled on the
  main thread between executor iterations.
- :func:`run_bag_node`: the ``main`` of the two nodes, :func:`bihap_common.node_main.run_node`'s
  contract (exit 0 / 1 / 2, bad parameters as one stderr line) with the signals as a flag
  (a Ctrl-C never interrupts a write in the middle) and the recorder's executor choice.
- :func:`compile_patterns`: topic selection by patterns (``*`` within one name
  segment, ``**`` across segments, ``?`` one character).
"""

from __future__ import annotations

import importlib
import re
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos, QosDurability, QosReliability

from bihap_common.node_main import EXIT_CRASH, EXIT_OK
from bihap_common.params import exit_bad_parameters
from bihap_eval.bags.storage import INFINITE_NS, BagError, make_qos

__all__ = [
    'StopSignals',
    'compile_patterns',
    'get_message',
    'publisher_qos',
    'qos_from_endpoint',
    'run_bag_node',
    'spin_until_signal',
    'subscription_qos',
]


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """A CLI's own arguments and the ``--ros-args ...`` tail it hands to its node."""
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def get_message(msgtype: str) -> type:
    """The rosidl Python class for ``pkg/msg/Name``.

    Raises:
        LookupError: the interface package is not built/installed or lacks the type.
    """
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise LookupError(f'not a message type name: {msgtype!r}')
    pkg, sub, name = parts
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
    except ImportError as err:
        raise LookupError(f'cannot import {pkg}.{sub} for {msgtype}: {err}') from err
    try:
        cls = getattr(module, name)
    except AttributeError:
        raise LookupError(f'{pkg}.{sub} has no {name}') from None
    return cls


def _pattern_regex(pattern: str) -> str:
    out = []
    i = 0
    while i < len(pattern):
        c = pattern[i]
        if pattern.startswith('**', i):
            out.append('.*')
            i += 2
            continue
        if c == '*':
            out.append('[^/]*')
        elif c == '?':
            out.append('[^/]')
        else:
            out.append(re.escape(c))
        i += 1
    return ''.join(out)


def compile_patterns(patterns: Iterable[str]) -> re.Pattern[str]:
    """One regex matching any of the topic ``patterns`` (full match).

    Raises:
        ValueError: no non-empty pattern, or one that does not start with '/' or '*'.
    """
    pats = [p.strip() for p in patterns if p and p.strip()]
    if not pats:
        raise ValueError('no topic patterns given')
    for p in pats:
        if not (p.startswith('/') or p.startswith('*')):
            raise ValueError(f'topic pattern must be absolute (start with /): {p!r}')
    return re.compile('(?:' + '|'.join(f'(?:{_pattern_regex(p)})' for p in pats) + r')\Z')


def _dur_ns(d: Any) -> int:
    ns = int(d.nanoseconds) if hasattr(d, 'nanoseconds') else int(d)
    return INFINITE_NS if ns >= INFINITE_NS or ns < 0 else ns


def _enum_name(value: Any, enum_type: Any) -> str:
    try:
        return enum_type(value).name.lower()
    except ValueError:
        return 'unknown'


def qos_from_endpoint(profile: QoSProfile) -> Qos:
    """A publisher's QoS (from ``get_publishers_info_by_topic``) as the bag records it."""

    return make_qos(
        history=_enum_name(profile.history, HistoryPolicy),
        depth=int(profile.depth),
        reliability=_enum_name(profile.reliability, ReliabilityPolicy),
        durability=_enum_name(profile.durability, DurabilityPolicy),
        deadline_ns=_dur_ns(profile.deadline),
        lifespan_ns=_dur_ns(profile.lifespan),
        liveliness=_enum_name(profile.liveliness, LivelinessPolicy),
        liveliness_lease_duration_ns=_dur_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """A subscription that matches every offered profile, as ``ros2 bag record`` picks it.

    Reliable only when every publisher is reliable, transient-local only when every
    publisher is (a reliable / transient-local reader would not match a best-effort /
    volatile writer); keep-last ``depth``.
    """
    reliable = bool(offered) and all(_enum_name(p.reliability, ReliabilityPolicy) == 'reliable' for p in offered)
    transient = bool(offered) and all(
        _enum_name(p.durability, DurabilityPolicy) == 'transient_local' for p in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def publisher_qos(recorded: Sequence[Qos], depth: int) -> QoSProfile:
    """A player's publisher QoS from the bag's recorded profiles (first one wins).

    Reliability and durability are copied (deadline, lifespan and liveliness are
    left at their defaults); history is keep-last ``depth``; a bag without
    profiles gets reliable / volatile.
    """
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if recorded:
        q = recorded[0]
        if q.reliability == QosReliability.BEST_EFFORT:
            reliability = ReliabilityPolicy.BEST_EFFORT
        if q.durability == QosDurability.TRANSIENT_LOCAL:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


class StopSignals:
    """SIGINT/SIGTERM as a flag, checked between executor iterations.

    rclpy's own signal handling shuts the context down from its signal thread
    while the executor may still be taking messages; with raw subscriptions under
    load that crashed the process here (a segfault in the middle of finalising the
    bag). With ``SignalHandlerOptions.NO`` and this flag, the node finalises on the
    main thread after the current ``spin_once`` returns (<= 0.1 s).
    """

    def __init__(self) -> None:
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def install(self) -> StopSignals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        if self.received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C: give up waiting
        self.received = signum

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


#: after a stop signal, a draining node spins on until this long (s) passes without progress ...
DRAIN_QUIET_S = 0.2
#: ... or this long (s) in all
DRAIN_MAX_S = 2.0


def spin_until_signal(node: Node, stop: StopSignals, *, until: Any = None, executor_kind: str = 'single',
                      drain: Callable[[], int] | None = None) -> None:
    """Spin ``node`` until SIGINT/SIGTERM (``stop``), ``until()`` is true, or the context ends.

    ``executor_kind``: 'single' (``SingleThreadedExecutor``) or 'events'
    (``rclpy.experimental.EventsExecutor``, cheaper per callback; its ``spin()``
    hangs in the rclpy 7.1.6 wheels, so both are driven by ``spin_once``).

    ``drain``: a progress counter (a recorder's messages written). After a stop signal the node
    spins on until the counter has not moved for :data:`DRAIN_QUIET_S` (at most
    :data:`DRAIN_MAX_S`): messages its readers had already received (and DDS acknowledged to
    their publishers) when the signal came are still taken and written, not dropped with the
    queue. A second Ctrl-C ends the drain at once.
    """
    if executor_kind == 'events':
        executor: Any = EventsExecutor(context=node.context)
    else:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while stop.received is None and rclpy.ok(context=node.context) and not (until and until()):
            executor.spin_once(timeout_sec=0.1)
        if drain is not None and stop.received is not None:
            _drain(executor, node, drain)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=1.0)


def _drain(executor: Any, node: Node, progress: Callable[[], int]) -> None:
    """Spin until ``progress()`` stands still for DRAIN_QUIET_S after a spin (DRAIN_MAX_S at most).

    The quiet time is judged only after a ``spin_once`` that left the counter unchanged: a
    process descheduled for longer than the quiet time still takes what waited before it stops.
    """
    last, end = progress(), time.monotonic() + DRAIN_MAX_S
    quiet_since = time.monotonic()
    while rclpy.ok(context=node.context) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
        now, count = time.monotonic(), progress()
        if count != last:
            last, quiet_since = count, now
        elif now - quiet_since >= DRAIN_QUIET_S:
            return


class BagNode(Protocol):
    """What :func:`run_bag_node` needs of a node (besides ``rclpy.node.Node``)."""

    executor_kind: str  #: 'single' or 'events'

    def start(self) -> None:
        """Called once before spinning."""

    def done(self) -> bool:
        """True once the node has finished its work (the process then exits 0)."""

    def close(self) -> str:
        """Finish (bag finalised, playback stopped) before the node is destroyed; a summary line."""

    # Optional: ``drain_progress() -> int``, a counter of work done (a recorder's messages
    # written). A node that has it keeps spinning after a stop signal until the counter stands
    # still (:func:`spin_until_signal`'s ``drain``), so nothing already received is lost; a player
    # has none (it stops publishing at once).


def run_bag_node(make_node: Callable[[], BagNode], name: str, args: Sequence[str] | None = None) -> int:
    """Run a bag node until SIGINT/SIGTERM or ``node.done()``; the process exit code.

    :func:`bihap_common.node_main.run_node`'s contract, with the differences a bag needs:
    SIGINT/SIGTERM only set a flag (:class:`StopSignals`), so the node closes its bag on the
    main thread after the current ``spin_once`` instead of being interrupted in the middle of a
    write, and the executor is ``node.executor_kind``.

    Exit codes: 0 after a clean stop (signal, ``done()``, external shutdown), 1 when the bag
    cannot be opened (``BagError``: one line ``<name>: <why>``) or for a crash (traceback), 2 for
    bad parameters (``ValueError`` / ``ParameterException`` at construction: one line
    ``<name>: invalid parameters: ...``). ``node.close()``'s summary goes to stderr as
    ``<name>: <summary>``.
    """
    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Any = None
    try:
        try:
            node = make_node()
        except BagError as err:
            print(f'{name}: {err}', file=sys.stderr, flush=True)
            return EXIT_CRASH
        except (ValueError, ParameterException) as err:
            return exit_bad_parameters(name, err)
        node.start()
        spin_until_signal(node, stop, until=node.done, executor_kind=node.executor_kind,
                          drain=getattr(node, 'drain_progress', None))
        return EXIT_OK
    finally:
        if node is not None:
            print(f'{name}: {node.close()}', file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()
