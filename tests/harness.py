"""Topic-level test harness: real node processes, a private ROS domain, event waits.

Used through the fixtures of ``tests/conftest.py``:

``ros_domain``   a ROS_DOMAIN_ID (1..101) no other test on this machine holds at the
                 same time (a lock file per id), set in ``os.environ`` together with
                 ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` for the test.
``launch_node``  ``launch_node(pkg, exe, params={...}, ros_args=[...], args=[...])``
                 starts ``<prefix>/lib/<pkg>/<exe>`` (the ament index lookup of
                 ``ros2 run``) as a process with its output captured to a file. At the
                 end of the test each process still running gets SIGINT and must exit
                 with 0 (see :data:`CLEAN_EXIT_CODES`); a failing test prints the logs.
``probe``        a :class:`GraphProbe`: a test-side rclpy node in its own context,
                 spun by an executor thread, with waits on events (no fixed sleeps).

Helpers here import rclpy lazily, so importing this module costs nothing.
"""
from __future__ import annotations

import errno
import fcntl
import math
import os
import re
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Exit codes that count as a clean stop after SIGINT. Our nodes exit 0 (house rule).
CLEAN_EXIT_CODES: frozenset[int] = frozenset({0})
#: ROS domain ids handed out to tests (Fast DDS maps ids > 101 past the port range).
DOMAIN_IDS = range(1, 102)
#: Where the per-domain lock files live (shared by every test run on this machine).
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "bihap-ros-domains"


class HarnessError(AssertionError):
    """A harness wait or check failed; the message says what was expected."""


# ------------------------------------------------------------------------ domains
class DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID among all processes of this machine.

    Held as an ``flock`` on ``<tmp>/bihap-ros-domains/<id>.lock`` (released by the OS
    if the holder dies). The search starts at an offset from the pid so that
    parallel runs rarely contend.
    """

    def __init__(self, start: int | None = None) -> None:
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        first = (os.getpid() * 7 + (start or 0)) % len(ids)
        self.domain_id: int = -1
        self._fh = None
        for k in range(len(ids)):
            candidate = ids[(first + k) % len(ids)]
            fh = open(DOMAIN_LOCK_DIR / f"{candidate}.lock", "w")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                fh.close()
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    continue
                raise
            self.domain_id, self._fh = candidate, fh
            return
        raise HarnessError(f"all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} are in use")

    def release(self) -> None:
        """Give the id back."""
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None


# ------------------------------------------------------------------- node processes
def resolve_executable(package: str, executable: str) -> Path:
    """``get_package_prefix(package)/lib/package/executable`` (what ``ros2 run`` runs)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise HarnessError(f"package {package!r} is not in the ament index "
                           f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH')!r}); "
                           "run the tests through ./bihap test") from None
    path = prefix / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise HarnessError(f"no executable {path} (is {executable!r} in {package}'s setup.py "
                           "console_scripts, and the workspace built?)")
    return path


def write_params_file(path: Path, node_name: str, params: Mapping[str, Any]) -> Path:
    """A ROS 2 parameter YAML for ``node_name`` (``/**`` matches any name).

    Types follow the Python values: float -> double (1.0 stays a double), int -> integer,
    bool, str, and homogeneous lists of those.
    """
    import yaml

    def plain(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, float) and not math.isfinite(v):
            return v  # yaml writes .nan / .inf, which rcl parses as doubles
        return v

    doc = {node_name or "/**": {"ros__parameters": {k: plain(v) for k, v in params.items()}}}
    path.write_text(yaml.safe_dump(doc, default_flow_style=False, sort_keys=True))
    return path


@dataclass
class NodeProcess:
    """A node executable running as a child process, its output in ``log_path``."""

    package: str
    executable: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen
    expected_exit: frozenset[int] = CLEAN_EXIT_CODES
    stopped: bool = field(default=False)

    @property
    def label(self) -> str:
        """``pkg/exe[pid]``."""
        return f"{self.package}/{self.executable}[{self.process.pid}]"

    @property
    def returncode(self) -> int | None:
        """Exit code once exited (negative: killed by that signal), else None."""
        return self.process.poll()

    def is_running(self) -> bool:
        """True while the process has not exited."""
        return self.process.poll() is None

    def output(self) -> str:
        """Everything the process wrote to stdout/stderr so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def wait_for_output(self, pattern: str, timeout: float = 10.0) -> re.Match:
        """Wait until the output matches the regex ``pattern``; HarnessError otherwise.

        (Polls the log file at 20 Hz: output of another process has no event to wait on.)
        """
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        wake = threading.Event()
        while True:
            m = rx.search(self.output())
            if m:
                return m
            if not self.is_running():
                raise HarnessError(f"{self.label} exited ({self.returncode}) before printing "
                                   f"/{pattern}/")
            if time.monotonic() > deadline:
                raise HarnessError(f"{self.label} did not print /{pattern}/ within {timeout} s")
            wake.wait(0.05)

    def wait(self, timeout: float = 10.0) -> int:
        """Wait for the process to exit by itself; its exit code."""
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise HarnessError(f"{self.label} still running after {timeout} s") from None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (like Ctrl-C), wait; escalate to SIGTERM/SIGKILL after ``timeout`` s.

        Returns the exit code. A process that needed SIGTERM or SIGKILL returns
        -SIGTERM/-SIGKILL, which is never a clean exit.
        """
        self.stopped = True
        if self.process.poll() is not None:
            return self.process.returncode
        for sig, wait_s in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            try:
                self.process.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.process.wait(timeout=wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
        rc = self.process.wait()
        return rc if rc is not None else -signal.SIGKILL

    def assert_clean_exit(self, rc: int | None = None) -> None:
        """HarnessError with the log tail unless the exit code is an expected one."""
        rc = self.returncode if rc is None else rc
        if rc not in self.expected_exit:
            tail = "\n".join(self.output().splitlines()[-40:])
            raise HarnessError(f"{self.label} exited with {rc}, expected one of "
                               f"{sorted(self.expected_exit)}; last output:\n{tail}")


class NodeLauncher:
    """Starts node processes for one test and stops them at its end."""

    def __init__(self, workdir: Path, env: Mapping[str, str] | None = None) -> None:
        self.workdir = workdir
        self.env = dict(os.environ if env is None else env)
        self.processes: list[NodeProcess] = []

    def __call__(self, package: str, executable: str, *, params: Mapping[str, Any] | None = None,
                 ros_args: Sequence[str] = (), args: Sequence[str] = (), name: str | None = None,
                 env: Mapping[str, str] | None = None,
                 expected_exit: Iterable[int] = CLEAN_EXIT_CODES) -> NodeProcess:
        """Start ``package``'s ``executable``; see the module docstring."""
        path = resolve_executable(package, executable)
        n = len(self.processes)
        ros: list[str] = []
        if params:
            pfile = write_params_file(self.workdir / f"{n:02d}_{executable}.params.yaml",
                                      "/**", params)
            ros += ["--params-file", str(pfile)]
        if name:
            ros += ["-r", f"__node:={name}"]
        ros += list(ros_args)
        argv = [str(path), *args] + (["--ros-args", *ros] if ros else [])
        log_path = self.workdir / f"{n:02d}_{package}_{executable}.log"
        proc_env = {**self.env, **(env or {}), "PYTHONUNBUFFERED": "1"}
        with open(log_path, "wb") as log:
            process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=proc_env,
                                       cwd=self.workdir, start_new_session=True)
        node = NodeProcess(package, executable, argv, log_path, process,
                           expected_exit=frozenset(expected_exit))
        self.processes.append(node)
        return node

    def command(self, argv: Sequence[str], *, label: tuple[str, str] = ("cmd", "cmd"),
                env: Mapping[str, str] | None = None,
                expected_exit: Iterable[int] = CLEAN_EXIT_CODES) -> NodeProcess:
        """Start any command (e.g. ``./bihap run ...``) under the same supervision."""
        n = len(self.processes)
        log_path = self.workdir / f"{n:02d}_{label[0]}_{label[1]}.log"
        proc_env = {**self.env, **(env or {}), "PYTHONUNBUFFERED": "1"}
        with open(log_path, "wb") as log:
            process = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=proc_env,
                                       cwd=self.workdir, start_new_session=True)
        node = NodeProcess(label[0], label[1], list(argv), log_path, process,
                           expected_exit=frozenset(expected_exit))
        self.processes.append(node)
        return node

    def stop_all(self) -> list[tuple[NodeProcess, int]]:
        """Stop every process still running (SIGINT first); their exit codes."""
        return [(node, node.stop()) for node in reversed(self.processes)]


# ------------------------------------------------------------------- test-side node
class MessageLog:
    """Messages received on one subscription, with their receive times (monotonic s)."""

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self.received_at: list[float] = []
        #: the rclpy Subscription filling this log (set by :meth:`GraphProbe.subscribe`)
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
                    raise HarnessError(f"got {len(got)} of {n} messages within {timeout} s")
                self._cond.wait(left)


class GraphProbe:
    """A test-side rclpy node in its own context (own domain), spun in a thread."""

    def __init__(self, domain_id: int, name: str = "bihap_test_probe") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._logs: dict[str, MessageLog] = {}
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    # topics -----------------------------------------------------------------
    def subscribe(self, topic: str, msg_type: type, qos: Any = 10) -> MessageLog:
        """Start recording ``topic`` (idempotent); the MessageLog fills as messages arrive."""
        log = self._logs.get(topic)
        if log is None:
            log = MessageLog()
            log.subscription = self.node.create_subscription(msg_type, topic, log.append, qos)
            self._logs[topic] = log
        return log

    def wait_for_subscription_match(self, log_or_sub: Any, n: int = 1, timeout: float = 10.0) -> int:
        """Wait until a subscription of this probe has matched ``n`` publishers; their count.

        ``log_or_sub``: a :class:`MessageLog` from :meth:`subscribe` or an rclpy
        Subscription. A DDS writer delivers nothing (volatile durability) to a reader it
        has not matched yet, so a count of a node's messages is exact only from a
        message the node sends *after* the match. This waits for the probe's side of
        the match (the probe has discovered the node's writer); the node matches the
        reader independently, in no fixed order with its other endpoints. So wait here
        *before* creating what starts the node's stream (the publisher it waits for,
        the first input it answers): the node sees that later still. Where a node
        publishes unprompted, assert on the stream from the first message received.
        """
        sub = getattr(log_or_sub, "subscription", log_or_sub)
        if sub is None:
            raise HarnessError("wait_for_subscription_match: the MessageLog has no subscription "
                               "(make it with probe.subscribe)")
        return self._poll(lambda: sub.get_publisher_count() >= n and sub.get_publisher_count(),
                          timeout, f"{sub.topic_name} did not match {n} publisher(s)")

    def wait_for_messages(self, topic: str, msg_type: type, n: int = 1, timeout: float = 10.0,
                          predicate: Callable[[Any], bool] | None = None, qos: Any = 10) -> list[Any]:
        """Subscribe if needed, then wait for ``n`` messages (matching ``predicate``)."""
        return self.subscribe(topic, msg_type, qos).wait_for(n, timeout, predicate)

    def _poll(self, condition: Callable[[], Any], timeout: float, what: str) -> Any:
        """Re-check a graph condition at 20 Hz until true (the ROS graph has no Python event)."""
        deadline = time.monotonic() + timeout
        wake = threading.Event()
        while True:
            value = condition()
            if value:
                return value
            if time.monotonic() > deadline:
                raise HarnessError(f"{what} within {timeout} s")
            wake.wait(0.05)

    def wait_for_topic(self, topic: str, timeout: float = 10.0) -> list[str]:
        """Wait until ``topic`` exists in the graph; its type names."""
        def types() -> list[str] | None:
            for name, type_names in self.node.get_topic_names_and_types():
                if name == topic:
                    return list(type_names)
            return None
        return self._poll(types, timeout, f"topic {topic} did not appear")

    def wait_for_publishers(self, topic: str, n: int = 1, timeout: float = 10.0) -> int:
        """Wait until ``topic`` has at least ``n`` publishers."""
        return self._poll(lambda: self.node.count_publishers(topic) >= n and
                          self.node.count_publishers(topic), timeout,
                          f"{topic} did not get {n} publisher(s)")

    def wait_for_node(self, name: str, timeout: float = 10.0) -> bool:
        """Wait until a node called ``name`` (no namespace) is in the graph."""
        return self._poll(lambda: name in self.node.get_node_names(), timeout,
                          f"node {name} did not appear")

    def publisher(self, topic: str, msg_type: type, qos: Any = 10,
                  wait_for_subscribers: int = 0, timeout: float = 10.0) -> Any:
        """A publisher; optionally wait until ``wait_for_subscribers`` have matched."""
        pub = self.node.create_publisher(msg_type, topic, qos)
        if wait_for_subscribers:
            self._poll(lambda: pub.get_subscription_count() >= wait_for_subscribers, timeout,
                       f"{topic} did not get {wait_for_subscribers} subscriber(s)")
        return pub

    # services / parameters ------------------------------------------------------
    def call(self, srv_type: type, name: str, request: Any, timeout: float = 10.0) -> Any:
        """Call a service and wait for the response."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise HarnessError(f"service {name} not available within {timeout} s")
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise HarnessError(f"service {name} did not answer within {timeout} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: Mapping[str, Any],
                       timeout: float = 10.0) -> list[Any]:
        """Set parameters of a remote node; its SetParametersResult list."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f"/{node_name}/set_parameters", req, timeout).results)

    def get_parameters(self, node_name: str, names: Sequence[str],
                       timeout: float = 10.0) -> dict[str, Any]:
        """Values of remote parameters (Python values)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        req = GetParameters.Request()
        req.names = list(names)
        res = self.call(GetParameters, f"/{node_name}/get_parameters", req, timeout)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=5.0)


def stamp_to_seconds(stamp: Any) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9
