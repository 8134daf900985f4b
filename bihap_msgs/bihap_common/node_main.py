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
3. Spins a ``SingleThreadedExecutor`` with ``spin_once(timeout_sec=spin_timeout_s)`` while the
   context is ok. The wall-clock timeout (0.2 s) lets Python run the signal handler even when
   nothing wakes the wait (a node on sim time whose /clock stopped).
4. SIGINT, SIGTERM or an external shutdown (``ExternalShutdownException``, context shut down
   elsewhere): destroys the node (``node.destroy_node()``; a node with threads stops them there
   before the publishers go), shuts the context down and returns 0.

Exit codes: 0 clean stop, 1 a crash (an exception from a callback while running: traceback
on stderr), 2 bad parameters.

Why not rclpy's signal handlers: on SIGINT they shut the context down from a thread of their
own while the main thread may be inside a callback or ``destroy_node``: a publish then raises
``RCLError`` (publisher's context is invalid), and a ``try_shutdown`` in a ``finally`` can race
the handler's own shutdown (``rcl_shutdown already called``), so a Ctrl-C could end with a
traceback and exit 1. Here a signal only raises ``KeyboardInterrupt`` in the main thread (once:
a second signal during the stop is ignored) and the context is shut down by this function
after the node is destroyed; an exception that still surfaces after a signal (or after the
context went down) counts as part of the stop, exit 0.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping

from .params import EXIT_BAD_PARAMETERS, exit_bad_parameters

__all__ = ["run_node", "ros_context", "EXIT_OK", "EXIT_CRASH", "EXIT_BAD_PARAMETERS"]

EXIT_OK = 0
EXIT_CRASH = 1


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
    """The signal state of one :func:`run_node` call."""

    def __init__(self) -> None:
        self.signalled: int | None = None

    def handler(self, signum: int, _frame: object) -> None:
        if self.signalled is not None:
            return  # already stopping: let the clean-up finish
        self.signalled = signum
        raise KeyboardInterrupt


def run_node(make_node: Callable[[], object], name: str, args: list[str] | None = None, *,
             spin_timeout_s: float | None = 0.2, allowed: Mapping[str, str] | None = None,
             bad_parameter_errors: tuple[type[BaseException], ...] = ()) -> int:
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

    Returns:
        0 after a clean stop, 1 after a crash (traceback printed), 2 for bad parameters.
    """
    from rclpy.exceptions import ParameterException  # noqa: PLC0415 - lazy: rclpy-free at import time
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: PLC0415 - lazy: rclpy-free at import time

    stop = _Stop()
    previous = {sig: signal.signal(sig, stop.handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    code = EXIT_OK
    node = None
    try:
        with ros_context(args) as context:
            try:
                node = make_node()
            except (ValueError, ParameterException, *bad_parameter_errors) as exc:
                if stop.signalled is None:
                    return exit_bad_parameters(name, exc, allowed)
                return EXIT_OK  # interrupted during start-up
            executor = SingleThreadedExecutor()
            try:
                executor.add_node(node)
                while context.ok():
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
                node = None
    except KeyboardInterrupt:  # a signal during init or construction
        code = EXIT_OK
    finally:
        if node is not None:  # construction finished but the stop came before the spin
            with contextlib.suppress(Exception):
                node.destroy_node()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def _close(node: object, executor: object) -> None:
    """Shut the executor down and destroy the node. An error there cannot change the exit code
    (the node is stopping either way) but is not hidden: its traceback goes to stderr."""
    try:
        executor.shutdown(timeout_sec=1.0)
    except Exception:  # noqa: BLE001 - the executor is going anyway
        pass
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
