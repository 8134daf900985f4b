"""Node executables as supervised processes on a private ROS domain (rclpy-free).

The one implementation behind the experiments' :class:`Graph` (``bihap_eval.graph.runner``)
and the integration-test harness (``tests/harness.py``, which only swaps in
``HarnessError`` and the fixtures' call signature). What each piece does:

:class:`DomainLease`
    An exclusive lease on one ``ROS_DOMAIN_ID`` in 1..101 (Fast DDS maps larger ids past
    its port range) among *all* processes of this machine: an ``flock`` on
    ``<tmp>/bihap-ros-domains/<id>.lock`` (:data:`DOMAIN_LOCK_DIR`, the same folder for
    experiments, the demo, the station and tests), released by the OS if the holder
    dies. flock locks belong to an open file, so two leases in one process exclude each
    other too. The search starts at ``(pid * 7 + start) % 101`` so parallel runs rarely
    contend. :func:`domain_environment` / :data:`ROS_ENV_REMOVED` are the environment
    that pins a process to a leased domain (localhost discovery, no static peers).
:func:`write_params_file`
    A ``--params-file`` YAML (``/**`` or a node name): float -> double (``1.0`` stays a
    double, nan/inf as ``.nan``/``.inf``), int, bool, str, lists of those; tuples become
    lists and paths strings.
:func:`resolve_executable`
    ``<prefix of PACKAGE>/lib/PACKAGE/EXECUTABLE`` from the ament index, exactly like
    ``ros2 run``; the error names what is missing and the executables the package has.
:class:`NodeProcess`
    One child process, started in its own session (its own process group, so a terminal
    Ctrl-C reaches only the supervisor), stdin closed, stdout+stderr captured to a log
    file. :meth:`~NodeProcess.wait_for_output` polls that log (20 Hz; another process's
    output has no event to wait on) and fails at once, with the last output, when the
    process exits first. :meth:`~NodeProcess.stop` sends SIGINT (like Ctrl-C) to the
    process and waits :data:`STOP_TIMEOUT` s, then SIGTERM and SIGKILL to its whole
    process group (so no grandchild outlives it on the domain), 5 s each; a process that
    needed them exits with -SIGTERM/-SIGKILL, never a clean exit. Exit codes are checked
    against ``expected_exit`` (default :data:`CLEAN_EXIT_CODES`: our nodes exit 0).
:class:`NodeLauncher`
    Starts node executables (params file, remaps, node rename, extra ROS args, plain
    args before ``--ros-args``) and any command under the same supervision; stops them
    newest first (a recorder started first stops last and finalises its bag).
:class:`Graph`
    A :class:`NodeLauncher` as a context manager for a whole experiment: leases a domain
    (or uses ``domain_id=`` / ``$BIHAP_GRAPH_DOMAIN_ID``), puts it in ``os.environ`` for
    the runner's own rclpy client and in every node's environment, starts
    :class:`NodeSpec` s with logs in ``<workdir>/logs/<label>.log``, watches ``required``
    nodes while waiting, and stops everything (and gives the domain back) on exit.

Errors: every class raises its ``error`` class attribute (:class:`GraphError` here, a
``RuntimeError``); the test harness subclasses set an ``AssertionError`` type instead.
"""
from __future__ import annotations

import errno
import fcntl
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import yaml

#: ROS domain ids handed out (Fast DDS maps ids > 101 past the port range).
DOMAIN_IDS = range(1, 102)
#: Where the per-domain lock files live: one folder for every experiment and test run here.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "bihap-ros-domains"
#: Environment variables that would let a process discover peers outside its leased domain.
ROS_ENV_REMOVED = ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY")
#: Exit codes that count as a clean stop after SIGINT. Our nodes exit 0 (house rule).
CLEAN_EXIT_CODES: frozenset[int] = frozenset({0})
#: Seconds a process gets to exit after SIGINT before SIGTERM (a recorder finalises its bag).
STOP_TIMEOUT = 15.0
#: Seconds after SIGTERM, and after SIGKILL.
KILL_WAIT = 5.0
#: Period of the polls on another process's state (log output, graph conditions).
POLL_PERIOD = 0.05


class GraphError(RuntimeError):
    """A node failed to start, exited early, or an awaited event did not happen."""


class ExecutableNotFound(GraphError):
    """A node executable does not resolve through the ament index."""


def poll_until(condition: Callable[[], Any], timeout: float, what: str, *,
               error: type[Exception] = GraphError, check: Callable[[], None] | None = None,
               period: float = POLL_PERIOD) -> Any:
    """Re-check ``condition()`` every ``period`` s until it is truthy; its value.

    ``check()`` runs after each false check (it may raise, e.g. a node exited);
    ``error(f"{what} within {timeout} s")`` when the time is up.
    """
    deadline = time.monotonic() + timeout
    wake = threading.Event()
    while True:
        value = condition()
        if value:
            return value
        if check is not None:
            check()
        if time.monotonic() > deadline:
            raise error(f"{what} within {timeout:g} s")
        wake.wait(period)


# ------------------------------------------------------------------------ domains
def domain_environment(domain_id: int) -> dict[str, str]:
    """The variables that put a process on ``domain_id`` with localhost-only discovery.

    (Remove :data:`ROS_ENV_REMOVED` from the environment as well.)
    """
    return {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


class DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID among all processes of this machine (see module)."""

    error: ClassVar[type[Exception]] = GraphError

    def __init__(self, start: int | None = None) -> None:
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        first = (os.getpid() * 7 + (start or 0)) % len(ids)
        self.domain_id: int = -1
        self._fh = None
        for k in range(len(ids)):
            candidate = ids[(first + k) % len(ids)]
            fh = open(DOMAIN_LOCK_DIR / f"{candidate}.lock", "w")  # noqa: SIM115 - held for the lease
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                fh.close()
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    continue
                raise
            self.domain_id, self._fh = candidate, fh
            return
        raise self.error(f"all ROS domain ids {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1} "
                         "are in use on this machine")

    @property
    def held(self) -> bool:
        """True until :meth:`release`."""
        return self._fh is not None

    def release(self) -> None:
        """Give the id back (idempotent)."""
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def __enter__(self) -> DomainLease:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


# ------------------------------------------------------------------------ files
def write_params_file(path: Path, params: Mapping[str, Any], node_name: str = "/**") -> Path:
    """A ROS 2 parameter YAML for ``node_name`` (``/**`` matches any name); see the module."""

    def plain(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v  # a non-finite float is written .nan / .inf, which rcl parses as a double

    doc = {node_name or "/**": {"ros__parameters": {k: plain(v) for k, v in params.items()}}}
    path.write_text(yaml.safe_dump(doc, default_flow_style=False, sort_keys=True))
    return path


def resolve_executable(package: str, executable: str,
                       error: type[Exception] = ExecutableNotFound) -> Path:
    """``<prefix of PACKAGE>/lib/PACKAGE/EXECUTABLE``, exactly like ``ros2 run``.

    Raises ``error`` naming what is missing: the package is not in the ament index, or
    it has no such executable (the ones it has are listed).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix  # noqa: PLC0415 - lazy: rclpy-free at import time

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise error(f"package {package!r} is not in the ament index "
                    f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}); "
                    "run through ./bihap (test, run, experiment)") from None
    libdir = prefix / "lib" / package
    path = libdir / executable
    if path.is_file() and os.access(path, os.X_OK):
        return path
    found = sorted(p.name for p in libdir.iterdir()
                   if p.is_file() and os.access(p, os.X_OK)) if libdir.is_dir() else []
    raise error(f"no executable {executable!r} in package {package!r} at {path} "
                f"(has: {', '.join(found) or 'none'}; is it in the package's console_scripts, "
                "and the workspace built?)")


# ------------------------------------------------------------------------ processes
@dataclass(eq=False)
class NodeProcess:
    """A node executable (or any command) running as a supervised child process.

    Attributes:
        package, executable: what runs (for a plain command: a label pair).
        argv: the command line; log_path: its stdout+stderr.
        process: the ``subprocess.Popen`` (its own session and process group).
        expected_exit: exit codes that count as clean (tests may change it).
        stopped: set by :meth:`stop`; a test that signals the process itself sets it so
            that the fixture's teardown leaves the process alone.
        name: a label (the Graph's :attr:`NodeSpec.label`); default the executable.
    """

    error: ClassVar[type[Exception]] = GraphError

    package: str
    executable: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen
    expected_exit: frozenset[int] = CLEAN_EXIT_CODES
    stopped: bool = field(default=False)
    name: str = ""

    def __post_init__(self) -> None:
        self.name = self.name or self.executable

    @property
    def label(self) -> str:
        """``pkg/name[pid]``."""
        return f"{self.package}/{self.name}[{self.process.pid}]"

    @property
    def popen(self) -> subprocess.Popen:
        """The Popen (same as :attr:`process`)."""
        return self.process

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

    def tail(self, n: int = 40) -> str:
        """The last ``n`` lines of output."""
        return "\n".join(self.output().splitlines()[-n:])

    def wait_for_output(self, pattern: str, timeout: float = 10.0) -> re.Match:
        """Wait until the output matches the regex ``pattern`` (polled, see the module)."""
        rx = re.compile(pattern)

        def exited() -> None:
            if not self.is_running():
                raise self.error(f"{self.label} exited ({self.returncode}) before printing "
                                 f"/{pattern}/; last output:\n{self.tail()}")
        return poll_until(lambda: rx.search(self.output()), timeout,
                          f"{self.label} did not print /{pattern}/", error=self.error, check=exited)

    def wait(self, timeout: float = 10.0) -> int:
        """Wait for the process to exit by itself; its exit code."""
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise self.error(f"{self.label} still running after {timeout:g} s") from None

    def send_signal(self, sig: int, *, group: bool = False) -> None:
        """Signal the process (``group``: its whole process group); nothing once it is reaped."""
        if self.process.poll() is not None:
            return  # reaped: its pid (and so its group id) may belong to another process now
        try:
            if group:
                os.killpg(self.process.pid, sig)  # unreaped leader: the group id is still ours
            else:
                self.process.send_signal(sig)
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = STOP_TIMEOUT) -> int:
        """SIGINT, wait ``timeout`` s; then SIGTERM, SIGKILL to the group. The exit code."""
        self.stopped = True
        steps = ((signal.SIGINT, False, timeout), (signal.SIGTERM, True, KILL_WAIT),
                 (signal.SIGKILL, True, KILL_WAIT))
        for sig, group, wait_s in steps:
            if self.process.poll() is not None:
                break
            self.send_signal(sig, group=group)
            try:
                self.process.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                continue
        return self.process.wait()

    def exit_problem(self, rc: int | None = None) -> str | None:
        """None when the exit code (default: the current one) is expected, else what is wrong."""
        rc = self.returncode if rc is None else rc
        if rc in self.expected_exit:
            return None
        return f"{self.label} exited with {rc}, expected one of {sorted(self.expected_exit)}"

    def assert_clean_exit(self, rc: int | None = None) -> None:
        """``error`` with the log tail unless the exit code is an expected one."""
        problem = self.exit_problem(rc)
        if problem is not None:
            raise self.error(f"{problem}; last output:\n{self.tail()}")


class NodeLauncher:
    """Starts node processes and any commands, and stops them again (newest first).

    Args:
        workdir: the processes' working folder (and the default ``logdir``).
        env: their base environment (default a copy of ``os.environ`` now).
        logdir: where logs and params files go (default ``workdir``).
        verbose: a line per started/stopped process on stderr.
    """

    error: ClassVar[type[Exception]] = GraphError
    not_found_error: ClassVar[type[Exception]] = ExecutableNotFound
    process_type: ClassVar[type[NodeProcess]] = NodeProcess

    def __init__(self, workdir: Path, env: Mapping[str, str] | None = None, *,
                 logdir: Path | None = None, verbose: bool = False) -> None:
        self.workdir = Path(workdir).resolve()  # node processes run with other working folders
        self.logdir = self.workdir if logdir is None else Path(logdir).resolve()
        self.env = dict(os.environ if env is None else env)
        self.verbose = verbose
        self.processes: list[NodeProcess] = []

    def start_node(self, package: str, executable: str, *, params: Mapping[str, Any] | None = None,
                   remaps: Mapping[str, str] | None = None, node_name: str | None = None,
                   ros_args: Sequence[str] = (), args: Sequence[str] = (),
                   env: Mapping[str, str] | None = None, expected_exit: Iterable[int] = CLEAN_EXIT_CODES,
                   label: str | None = None, log_name: str | None = None) -> NodeProcess:
        """Start ``package``'s ``executable`` as ``ros2 run`` would.

        ``args`` go before ``--ros-args`` (a plain CLI); after it: ``--params-file``
        (``params``), ``-r from:=to`` (``remaps``), ``-r __node:=node_name``, ``ros_args``.
        ``--ros-args`` is added only when something follows it. The log is
        ``<logdir>/<log_name>.log`` (default ``NN_<package>_<executable>``).
        """
        path = resolve_executable(package, executable, error=self.not_found_error)
        n = len(self.processes)
        ros: list[str] = []
        if params:
            self.logdir.mkdir(parents=True, exist_ok=True)
            pfile = write_params_file(self.logdir / f"{n:02d}_{label or executable}.params.yaml", params)
            ros += ["--params-file", str(pfile)]
        for src, dst in (remaps or {}).items():
            ros += ["-r", f"{src}:={dst}"]
        if node_name:
            ros += ["-r", f"__node:={node_name}"]
        ros += list(ros_args)
        argv = [str(path), *args] + (["--ros-args", *ros] if ros else [])
        return self._spawn(package, label or executable, argv, log_name or f"{n:02d}_{package}_{executable}",
                           env, expected_exit, executable=executable)

    def command(self, argv: Sequence[str], *, label: tuple[str, str] = ("cmd", "cmd"),
                env: Mapping[str, str] | None = None,
                expected_exit: Iterable[int] = CLEAN_EXIT_CODES) -> NodeProcess:
        """Start any command (e.g. ``./bihap run ...``) under the same supervision."""
        n = len(self.processes)
        return self._spawn(label[0], label[1], list(argv), f"{n:02d}_{label[0]}_{label[1]}",
                           env, expected_exit)

    def _spawn(self, package: str, name: str, argv: list[str], log_name: str,
               env: Mapping[str, str] | None, expected_exit: Iterable[int],
               executable: str | None = None) -> NodeProcess:
        self.logdir.mkdir(parents=True, exist_ok=True)
        log_path = self.logdir / f"{log_name}.log"
        proc_env = {**self.env, **(env or {}), "PYTHONUNBUFFERED": "1"}
        with open(log_path, "wb") as log:
            process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, env=proc_env,
                                       cwd=self.workdir, start_new_session=True)
        node = self.process_type(package, executable or name, argv, log_path, process,
                                 expected_exit=frozenset(expected_exit), name=name)
        self.processes.append(node)
        if self.verbose:
            print(f"  started {node.label}", file=sys.stderr, flush=True)
        return node

    def get(self, name: str) -> NodeProcess:
        """The process started with this name (label); KeyError if none."""
        for p in self.processes:
            if p.name == name:
                return p
        raise KeyError(name)

    def stop_all(self, timeout: float = STOP_TIMEOUT) -> list[tuple[NodeProcess, int]]:
        """Stop every process not stopped yet, newest first; ``(process, exit code)`` of each."""
        stopped = []
        for p in reversed(self.processes):
            if not p.stopped:
                rc = p.stop(timeout)
                stopped.append((p, rc))
                if self.verbose:
                    print(f"  stopped {p.label}: exit {rc}", file=sys.stderr, flush=True)
        return stopped


# ------------------------------------------------------------------------ graphs
@dataclass
class NodeSpec:
    """One node process of a graph.

    Attributes:
        package, executable: what ``ros2 run`` would run.
        name: label (log file name, :meth:`Graph.get`, exit codes); default the executable.
        params: ROS parameters (float -> double, int -> integer, bool, str, lists).
        remaps: topic remappings ``{from: to}``.
        args: arguments before ``--ros-args`` (e.g. the emulator's plain CLI).
        use_sim_time: add ``use_sim_time: true``.
        required: exiting before :meth:`Graph.stop` is an error.
        expected_exit: exit codes after SIGINT that count as clean.
    """

    package: str
    executable: str
    name: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)
    remaps: Mapping[str, str] = field(default_factory=dict)
    args: Sequence[str] = ()
    use_sim_time: bool = False
    required: bool = True
    expected_exit: frozenset[int] = CLEAN_EXIT_CODES

    @property
    def label(self) -> str:
        """``name`` or the executable."""
        return self.name or self.executable


class Graph(NodeLauncher):
    """A set of node processes on a private ROS domain (see the module docstring).

    Args:
        workdir: folder for ``logs/`` and parameter files (created).
        domain_id: use this id instead of leasing one (e.g. a test's domain).
        env: base environment (default ``os.environ``).
        verbose: print a line per started/stopped node (stderr).
    """

    def __init__(self, workdir: Path, *, domain_id: int | None = None,
                 env: Mapping[str, str] | None = None, verbose: bool = True) -> None:
        workdir = Path(workdir).resolve()
        super().__init__(workdir, env, logdir=workdir / "logs", verbose=verbose)
        self.specs: dict[str, NodeSpec] = {}
        self._lease: DomainLease | None = None
        self._fixed_domain = domain_id
        self._saved_env: dict[str, str | None] = {}
        self.domain_id = -1
        self.exit_codes: dict[str, int] = {}

    @property
    def procs(self) -> list[NodeProcess]:
        """The processes started so far (same as :attr:`processes`)."""
        return self.processes

    # context -----------------------------------------------------------------
    def __enter__(self) -> Graph:
        self.logdir.mkdir(parents=True, exist_ok=True)
        if self._fixed_domain is None:
            env_id = os.environ.get("BIHAP_GRAPH_DOMAIN_ID")
            if env_id:
                self.domain_id = int(env_id)
            else:
                self._lease = DomainLease()
                self.domain_id = self._lease.domain_id
        else:
            self.domain_id = int(self._fixed_domain)
        settings = domain_environment(self.domain_id)
        # the runner's own rclpy (GraphClient) reads these at init
        for k, v in settings.items():
            self._saved_env[k] = os.environ.get(k)
            os.environ[k] = v
        for k in ROS_ENV_REMOVED:
            self._saved_env[k] = os.environ.pop(k, None)
            self.env.pop(k, None)
        self.env.update(settings)
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            for k, v in self._saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            if self._lease is not None:
                self._lease.release()
                self._lease = None

    # nodes ---------------------------------------------------------------------
    def start(self, spec: NodeSpec) -> NodeProcess:
        """Start one node; ExecutableNotFound (a GraphError) when it does not resolve."""
        if spec.label in self.specs:
            raise self.error(f"a node labelled {spec.label!r} is already in the graph "
                             "(labels name logs and exit codes: give it another name)")
        params = dict(spec.params)
        if spec.use_sim_time:
            params["use_sim_time"] = True
        proc = self.start_node(spec.package, spec.executable, params=params, remaps=spec.remaps,
                               args=spec.args, expected_exit=spec.expected_exit,
                               label=spec.label, log_name=spec.label)
        self.specs[spec.label] = spec
        return proc

    def start_all(self, specs: Iterable[NodeSpec]) -> list[NodeProcess]:
        """Start several nodes in order."""
        return [self.start(s) for s in specs]

    def check_alive(self) -> None:
        """GraphError naming a required node that exited (with its last output)."""
        for p in self.processes:
            spec = self.specs.get(p.name)
            if spec is not None and spec.required and not p.stopped and not p.is_running():
                raise self.error(f"{p.label} exited early with {p.returncode}; "
                                 f"last output:\n{p.tail()}")

    def wait_until(self, condition: Callable[[], Any], timeout: float, what: str,
                   progress: Callable[[], None] | None = None, poll: float = POLL_PERIOD) -> Any:
        """Wait for ``condition()`` to be true (re-checked every ``poll`` s, nodes watched)."""
        def check() -> None:
            self.check_alive()
            if progress is not None:
                progress()
        return poll_until(condition, timeout, what, error=self.error, check=check, period=poll)

    def stop(self, timeout: float = STOP_TIMEOUT) -> dict[str, int]:
        """SIGINT to every running node, newest first; ``{label: exit code}`` of all."""
        for p, rc in self.stop_all(timeout):
            self.exit_codes[p.name] = rc
        return dict(self.exit_codes)

    def unclean(self) -> dict[str, int]:
        """Nodes whose exit code (after :meth:`stop`) is not an expected one."""
        return {k: v for k, v in self.exit_codes.items() if self.get(k).exit_problem(v) is not None}


__all__ = ["CLEAN_EXIT_CODES", "DOMAIN_IDS", "DOMAIN_LOCK_DIR", "KILL_WAIT", "POLL_PERIOD", "ROS_ENV_REMOVED",
           "STOP_TIMEOUT", "DomainLease", "ExecutableNotFound", "Graph", "GraphError", "NodeLauncher",
           "NodeProcess", "NodeSpec", "domain_environment", "poll_until", "resolve_executable",
           "write_params_file"]
