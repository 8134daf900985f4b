"""The one ``main`` of every Bi-Hap node: :func:`run_node`.

::

    def main(args: list[str] | None = None) -> int:
        return run_node(SimNode, "sim_node", args)

    if __name__ == "__main__":
        sys.exit(main())

What it does:

1. ``rclpy.init(args=args)`` on the default context *without* rclpy's signal handlers, and its
   own SIGINT/SIGTERM handlers instead (see below); :func:`ros_context` is the
   ``with rclpy.init(...)`` form that this rclpy (Jazzy 7.1) lacks.
2. Constructs the node with ``make_node()``. A ``ValueError`` or
   ``rclpy.exceptions.ParameterException`` raised *while constructing* is a bad parameter: one
   line on stderr (``<name>: invalid parameters: ...``) and exit code 2.
3. Spins an executor (:func:`make_executor`: rclpy's ``EventsExecutor`` for a node on the system
   clock, ``SingleThreadedExecutor`` for one with ``use_sim_time``; ``BIHAP_EXECUTOR=events`` or
   ``single`` forces one for every node) with ``spin_once(timeout_sec=spin_timeout_s)`` while the
   context is ok. The wall-clock timeout (0.2 s) lets Python run the signal handler even when
   nothing wakes the wait (a node on sim time whose /clock stopped).
4. SIGINT, SIGTERM or an external shutdown (``ExternalShutdownException``, context shut down
   elsewhere): the spin loop ends after the running callback (a signal while spinning is only
   recorded; before the spin it raises ``KeyboardInterrupt``), then it destroys the node
   (``node.destroy_node()``; a node with threads stops them there before the publishers go),
   shuts the context down and returns 0.

Why the events executor: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python on
every wake (each subscription, timer, service, guard condition and QoS event handler of the
node, ~0.2-0.5 ms on this machine), which was most of a node's time per message in the haptic
loop (``bihap_eval/scripts/bench_loop.py``: the feedback node's CPU fell from 12 to 5 % of a
core, the bridge's command path by about half). rclpy's ``EventsExecutor`` (C++, in rclpy 7.1
as ``rclpy.experimental``) queues middleware events instead and runs timers on the node's
clock, sim time included (its timers manager follows ``/clock`` jumps). It is still marked
experimental upstream, and under sim time it was not reliable enough here: in stressed suite
runs a node on ``/clock`` (the game's sim-time timer, the simulated operator's lockstep clock)
missed its first ticks under it, which it never did under the classic executor; so ``auto``
(the default) keeps sim-time nodes (the lockstep graphs) on ``SingleThreadedExecutor``.
``BIHAP_EXECUTOR`` (an environment variable, read once per process like ``RMW_IMPLEMENTATION``)
= ``events`` / ``single`` forces one executor for every node of a launch; any other value is a
bad parameter (exit 2).

Exit codes: 0 clean stop, 1 a crash (an exception from a callback while running: traceback
on stderr), 2 bad parameters.

Why not rclpy's signal handlers: on SIGINT they shut the context down from a thread of their
own while the main thread may be inside a callback or ``destroy_node``: a publish then raises
``RCLError`` (publisher's context is invalid), and a ``try_shutdown`` in a ``finally`` can race
the handler's own shutdown (``rcl_shutdown already called``), so a Ctrl-C could end with a
traceback and exit 1. Here a signal only raises ``KeyboardInterrupt`` in the main thread before
the spin, or ends the spin loop after the callback that runs (once: a second signal during the
stop is ignored), and the context is shut down by this function
after the node is destroyed; an exception that still surfaces after a signal (or after the
context went down) counts as part of the stop, exit 0.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping

from .params import EXIT_BAD_PARAMETERS, exit_bad_parameters

__all__ = ["run_node", "ros_context", "make_executor", "executor_kind", "EXIT_OK", "EXIT_CRASH",
           "EXIT_BAD_PARAMETERS", "EXECUTOR_ENV", "EXECUTORS", "SIM_TIME_PACED_ATTR"]

EXIT_OK = 0
EXIT_CRASH = 1

EXECUTOR_ENV = "BIHAP_EXECUTOR"
"""The environment variable that picks every node's executor (see :func:`make_executor`)."""
EXECUTORS = ("auto", "events", "single")
"""Its values: ``auto`` (the default: ``events``, except ``single`` for a node with
``use_sim_time`` whose class sets :data:`SIM_TIME_PACED_ATTR`), rclpy's ``EventsExecutor`` or
``SingleThreadedExecutor``."""
SIM_TIME_PACED_ATTR = "SIM_TIME_PACED"
"""A node (class or instance) attribute: True when the node paces its output with a timer on sim
time whose every tick counts (the game with ``trigger:=timer``, a simulated operator with
``clock:=realtime``; both set it per instance from that read-only parameter). Under rclpy 7.1's
events executor such a timer once started 0.66 s late on a sim clock; the classic executor never
did. Nodes that only react to messages (sim, policy, the game and the operator in lockstep) or
catch up on missed ticks (the reference generator) run the events executor under sim time too
(the quick game graph: 31 -> 41 steps/s when the game and the operator switched, session 9)."""


def executor_kind(environ: Mapping[str, str] | None = None) -> str:
    """The executor this process asks for: ``$BIHAP_EXECUTOR`` (default ``auto``); a
    ``ValueError`` naming the allowed values for anything else."""
    value = (os.environ if environ is None else environ).get(EXECUTOR_ENV, EXECUTORS[0]).strip().lower()
    if value not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={value!r}: use one of {', '.join(EXECUTORS)}")
    return value


def make_executor(kind: str | None = None, node: object | None = None) -> object:
    """A new executor of ``kind`` (None: :func:`executor_kind`) on the default context;
    ``auto``: ``single`` for a node on sim time that is paced by sim-time timers
    (:data:`SIM_TIME_PACED_ATTR`), else ``events``."""
    kind = executor_kind() if kind is None else kind
    if kind == "auto":
        paced = node is not None and bool(getattr(node, SIM_TIME_PACED_ATTR, False))
        kind = "single" if paced and _uses_sim_time(node) else "events"
    if kind == "events":
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 - lazy: rclpy-free at import time
        return EventsExecutor()
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 - lazy: rclpy-free at import time
        return SingleThreadedExecutor()
    raise ValueError(f"executor {kind!r}: use one of {', '.join(EXECUTORS)}")


@contextlib.contextmanager
def ros_context(args: list[str] | None = None) -> Iterator[object]:
    """``with ros_context(args) as context:``: ``rclpy.init`` (no rclpy signal handlers) on the
    default context, ``rclpy.try_shutdown()`` on leaving. Yields the default context."""
    import rclpy  # noqa: PLC0415 - lazy: rclpy-free at import time
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 - lazy: rclpy-free at import time

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield rclpy.get_default_context()
    finally:
        rclpy.try_shutdown()


class _Stop:
    """The signal state of one :func:`run_node` call.

    Before the spin (init, construction) a signal raises ``KeyboardInterrupt`` at once. While
    spinning it is only recorded: the spin loop ends after the callback that runs (or the
    ``spin_once`` timeout). An exception raised inside a callback would reach the executor
    instead of this loop: the events executor logs it as a FATAL "Exception in callback"
    before passing it on, a clean Ctrl-C must not.
    """

    def __init__(self) -> None:
        self.signalled: int | None = None
        self.spinning = False

    def handler(self, signum: int, _frame: object) -> None:
        if self.signalled is not None:
            return  # already stopping: let the clean-up finish
        self.signalled = signum
        if not self.spinning:
            raise KeyboardInterrupt


def run_node(make_node: Callable[[], object], name: str, args: list[str] | None = None, *,
             spin_timeout_s: float | None = 0.2, allowed: Mapping[str, str] | None = None,
             bad_parameter_errors: tuple[type[BaseException], ...] = (), executor: str | None = None) -> int:
    """Run one node until SIGINT/SIGTERM/external shutdown; the process exit code.

    Args:
        make_node: constructs the node (an ``rclpy.node.Node``), e.g. the class itself.
        name: the node's name in the bad-parameters line.
        args: command-line arguments for ``rclpy.init`` (None: ``sys.argv``).
        spin_timeout_s: wall-clock timeout (s) of each ``spin_once``; None waits without one
            (then a signal is noticed only at the next callback).
        allowed: name -> allowed-values text, completing rclpy's type-error line.
        bad_parameter_errors: more exception types that count as bad parameters when raised
            by ``make_node`` (besides ``ValueError`` and ``ParameterException``).
        executor: the executor this node needs (one of :data:`EXECUTORS`), whatever the
            environment says; None: :func:`executor_kind` (e.g. ``single`` for a node that
            wakes its executor with a guard condition, which the events executor of this
            rclpy does not support).

    Returns:
        0 after a clean stop, 1 after a crash (traceback printed), 2 for bad parameters.
    """
    from rclpy.exceptions import ParameterException  # noqa: PLC0415 - lazy: rclpy-free at import time
    from rclpy.executors import ExternalShutdownException  # noqa: PLC0415 - lazy: rclpy-free at import time

    try:
        kind = executor_kind() if executor is None else executor
        if kind not in EXECUTORS:
            raise ValueError(f"executor {kind!r}: use one of {', '.join(EXECUTORS)}")
    except ValueError as exc:
        return exit_bad_parameters(name, exc, allowed)

    stop = _Stop()
    previous = {sig: signal.signal(sig, stop.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    code = EXIT_OK
    try:
        with ros_context(args) as context:
            # Everything from here to the node's destruction is in one try: a signal that comes
            # after construction but before the spin (the node's own threads may already publish,
            # e.g. the device bridge's link thread) must still destroy the node before the context
            # shuts down, or those threads find an invalid context.
            node = executor = None
            try:
                try:
                    node = make_node()
                except (ValueError, ParameterException, *bad_parameter_errors) as exc:
                    _destroy_node_under_construction(exc)
                    if stop.signalled is None:
                        return exit_bad_parameters(name, exc, allowed)
                    return EXIT_OK  # interrupted during start-up
                executor = make_executor(kind, node)
                executor.add_node(node)
                stop.spinning = True  # a signal from here on ends the loop, not a callback
                if stop.signalled is not None:
                    raise KeyboardInterrupt  # (it came before the spin)
                while context.ok() and stop.signalled is None:
                    executor.spin_once(timeout_sec=spin_timeout_s)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            except Exception:  # noqa: BLE001 - a crash, unless we are already stopping
                if stop.signalled is None and context.ok():
                    traceback.print_exc()
                    code = EXIT_CRASH
            finally:
                stop.signalled = stop.signalled or -1  # a signal from here on only completes the stop
                _close(node, executor)
    except KeyboardInterrupt:  # a signal during init
        code = EXIT_OK
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def _destroy_node_under_construction(exc: BaseException) -> None:
    """Destroy the rclpy node whose constructor raised ``exc`` (found in the traceback's frames)
    while the context is still up, as a running node is. Left to the garbage collector, it went
    after the context, at interpreter exit, and one bad-parameter start of the device bridge in a
    CI run hung there for 90 s after printing its line. Only ``rclpy.node.Node.destroy_node``:
    a subclass's own clean-up may need what the constructor never made."""
    from rclpy.node import Node  # noqa: PLC0415 - lazy: rclpy-free at import time

    tb = exc.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if isinstance(candidate, Node):
            try:
                Node.destroy_node(candidate)
            except Exception:  # noqa: BLE001 - the exit code and the one line stand either way
                pass
            return
        tb = tb.tb_next


def _uses_sim_time(node: object) -> bool:
    try:
        return bool(node.get_parameter("use_sim_time").value)  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - not an rclpy node, or the parameter is missing
        return False


def _close(node: object | None, executor: object | None) -> None:
    """Shut the executor down and destroy the node (either may be None: not made yet). An error
    there cannot change the exit code (the node is stopping either way) but is not hidden: its
    traceback goes to stderr."""
    if executor is not None:
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001 - the executor is going anyway
            pass
    if node is None:
        return
    try:
        node.destroy_node()
    except Exception:  # noqa: BLE001
        print("error while destroying the node:", file=sys.stderr)
        traceback.print_exc()


def publish_unless_shutting_down(node: object, publisher: object, msg: object) -> bool:
    """``publisher.publish(msg)``; False instead of an error while ``node``'s context shuts down.

    A signal can arrive between a callback's start and its publish: rclpy then raises (RCLError)
    because the context is invalid. That is a stop, not a crash; any other failure is raised.
    """
    try:
        publisher.publish(msg)  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - rclpy raises RCLError once the context is invalid
        if node.context.ok():  # type: ignore[attr-defined]
            raise
        return False
    return True
