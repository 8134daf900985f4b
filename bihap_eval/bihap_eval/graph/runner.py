"""Run a set of node executables as one ROS graph: start, watch, stop (rclpy-free core).

Used by the experiments (``bihap_eval.experiments.cli``) and the demo (``bihap_eval.demo``):

- :class:`Graph` (a context manager) leases a private ``ROS_DOMAIN_ID`` (a lock file
  per id, shared with ``tests/harness.py``, so parallel runs and tests never share a
  domain), sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and starts each
  :class:`NodeSpec` as a process found through the ament index exactly like
  ``ros2 run`` (:func:`resolve_executable`), with its parameters in a
  ``--params-file`` and its output in ``<workdir>/logs/<name>.log``;
- :meth:`Graph.stop` stops every process with SIGINT (like Ctrl-C) in the reverse
  order of starting (so a recorder started first stops last and finalises its bag)
  and reports who did not exit with 0; SIGTERM/SIGKILL only after a timeout;
- :class:`Progress` prints steps done, rate and ETA (to stderr, so ``--json`` output
  on stdout stays clean);
- :class:`GraphClient` (imports rclpy lazily) is the runner's own node in the graph's
  domain: subscriptions, service calls and remote parameter sets, spun in a thread.

Ctrl-C: node processes run in their own sessions, so a terminal Ctrl-C reaches only
the runner; its ``KeyboardInterrupt`` leaves the ``with Graph(...)`` block, which
stops every node with SIGINT; the recorder finalises the bag on SIGINT, so the bag
stays readable. :func:`sigterm_as_interrupt` makes SIGTERM behave the same.
"""
from __future__ import annotations

import errno
import fcntl
import math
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
from typing import Any

from bihap_eval.workspace import git_revision

#: ROS domain ids handed out (the same range and lock directory as tests/harness.py).
DOMAIN_IDS = range(1, 102)
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "bihap-ros-domains"


class GraphError(RuntimeError):
    """A node failed to start, exited early, or an awaited event did not happen."""


class ExecutableNotFound(GraphError):
    """A node executable does not resolve through the ament index."""


# ------------------------------------------------------------------------ domain
class DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID among the processes of this machine (flock)."""

    def __init__(self) -> None:
        DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        ids = list(DOMAIN_IDS)
        first = (os.getpid() * 13 + 5) % len(ids)
        self.domain_id = -1
        self._fh = None
        for k in range(len(ids)):
            cand = ids[(first + k) % len(ids)]
            fh = open(DOMAIN_LOCK_DIR / f"{cand}.lock", "w")  # noqa: SIM115 - held for the lease
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                fh.close()
                if exc.errno in (errno.EAGAIN, errno.EACCES):
                    continue
                raise
            self.domain_id, self._fh = cand, fh
            return
        raise GraphError("every ROS domain id 1..101 is in use on this machine")

    def release(self) -> None:
        """Give the id back."""
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None


# ------------------------------------------------------------------------ nodes
@dataclass
class NodeSpec:
    """One node process of a graph.

    Attributes:
        package, executable: what ``ros2 run`` would run.
        name: label (log file name, messages); default the executable name.
        params: ROS parameters (float -> double, int -> integer, bool, str, lists).
        remaps: topic remappings ``{from: to}``.
        args: arguments before ``--ros-args`` (e.g. the emulator's plain CLI).
        use_sim_time: add ``use_sim_time: true``.
        required: exiting before :meth:`Graph.stop` is an error.
    """

    package: str
    executable: str
    name: str = ""
    params: Mapping[str, Any] = field(default_factory=dict)
    remaps: Mapping[str, str] = field(default_factory=dict)
    args: Sequence[str] = ()
    use_sim_time: bool = False
    required: bool = True

    @property
    def label(self) -> str:
        """``name`` or the executable."""
        return self.name or self.executable


def write_params_file(path: Path, params: Mapping[str, Any]) -> Path:
    """A ROS 2 parameter YAML for any node name (``/**``)."""
    import yaml  # noqa: PLC0415

    def plain(v: Any) -> Any:
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    doc = {"/**": {"ros__parameters": {k: plain(v) for k, v in params.items()}}}
    path.write_text(yaml.safe_dump(doc, default_flow_style=False, sort_keys=True))
    return path


@dataclass
class NodeProc:
    """A running node process."""

    spec: NodeSpec
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen
    returncode: int | None = None

    @property
    def label(self) -> str:
        """``pkg/exe[pid]``."""
        return f"{self.spec.package}/{self.spec.label}[{self.popen.pid}]"

    def running(self) -> bool:
        """True while the process has not exited."""
        return self.popen.poll() is None

    def output(self) -> str:
        """Everything the process wrote so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def tail(self, n: int = 30) -> str:
        """The last ``n`` lines of output."""
        return "\n".join(self.output().splitlines()[-n:])

    def wait_for_output(self, pattern: str, timeout: float) -> re.Match:
        """Wait until the output matches ``pattern`` (the log is polled at 20 Hz)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        wake = threading.Event()
        while True:
            m = rx.search(self.output())
            if m:
                return m
            if not self.running():
                raise GraphError(f"{self.label} exited ({self.popen.returncode}) before printing "
                                 f"/{pattern}/; last output:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise GraphError(f"{self.label} did not print /{pattern}/ within {timeout:g} s")
            wake.wait(0.05)

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT, wait ``timeout`` s; then SIGTERM, SIGKILL. The exit code (negative: signal)."""
        if self.popen.poll() is None:
            for sig, wait_s in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                try:
                    self.popen.send_signal(sig)
                except ProcessLookupError:
                    break
                try:
                    self.popen.wait(timeout=wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        self.returncode = self.popen.wait()
        return self.returncode


class Graph:
    """A set of node processes on a private ROS domain (see the module docstring).

    Args:
        workdir: folder for ``logs/`` and parameter files (created).
        domain_id: use this id instead of leasing one (e.g. a test's domain).
        env: base environment (default ``os.environ``).
        verbose: print a line per started/stopped node (stderr).
    """

    def __init__(self, workdir: Path, *, domain_id: int | None = None,
                 env: Mapping[str, str] | None = None, verbose: bool = True) -> None:
        self.workdir = Path(workdir).resolve()  # node processes run with other working folders
        self.logdir = self.workdir / "logs"
        self.procs: list[NodeProc] = []
        self.verbose = verbose
        self._lease: DomainLease | None = None
        self._fixed_domain = domain_id
        self._base_env = dict(os.environ if env is None else env)
        self._saved_env: dict[str, str | None] = {}
        self.domain_id = -1
        self.exit_codes: dict[str, int] = {}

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
        settings = {"ROS_DOMAIN_ID": str(self.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        # the runner's own rclpy (GraphClient) reads these at init
        for k, v in settings.items():
            self._saved_env[k] = os.environ.get(k)
            os.environ[k] = v
        for k in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"):
            self._saved_env[k] = os.environ.pop(k, None)
            self._base_env.pop(k, None)
        self._base_env.update(settings)
        self._base_env["PYTHONUNBUFFERED"] = "1"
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
    def start(self, spec: NodeSpec) -> NodeProc:
        """Start one node; GraphError when its executable does not resolve."""
        path = resolve_executable(spec.package, spec.executable)
        n = len(self.procs)
        ros: list[str] = []
        params = dict(spec.params)
        if spec.use_sim_time:
            params["use_sim_time"] = True
        if params:
            pfile = write_params_file(self.logdir / f"{n:02d}_{spec.label}.params.yaml", params)
            ros += ["--params-file", str(pfile)]
        for src, dst in spec.remaps.items():
            ros += ["-r", f"{src}:={dst}"]
        argv = [str(path), *spec.args, "--ros-args", *ros]
        log_path = self.logdir / f"{spec.label}.log"
        with open(log_path, "wb") as log:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self._base_env, cwd=self.workdir, start_new_session=True)
        proc = NodeProc(spec, argv, log_path, popen)
        self.procs.append(proc)
        if self.verbose:
            print(f"  started {proc.label}", file=sys.stderr, flush=True)
        return proc

    def start_all(self, specs: Iterable[NodeSpec]) -> list[NodeProc]:
        """Start several nodes in order."""
        return [self.start(s) for s in specs]

    def get(self, label: str) -> NodeProc:
        """The process started with this label."""
        for p in self.procs:
            if p.spec.label == label:
                return p
        raise KeyError(label)

    def check_alive(self) -> None:
        """GraphError naming a required node that exited (with its last output)."""
        for p in self.procs:
            if p.spec.required and p.returncode is None and not p.running():
                raise GraphError(f"{p.label} exited early with {p.popen.returncode}; "
                                 f"last output:\n{p.tail()}")

    def wait_until(self, condition: Callable[[], Any], timeout: float, what: str,
                   progress: Callable[[], None] | None = None, poll: float = 0.05) -> Any:
        """Wait for ``condition()`` to be true (re-checked every ``poll`` s, nodes watched)."""
        deadline = time.monotonic() + timeout
        wake = threading.Event()
        while True:
            value = condition()
            if value:
                return value
            self.check_alive()
            if progress is not None:
                progress()
            if time.monotonic() > deadline:
                raise GraphError(f"{what} within {timeout:g} s")
            wake.wait(poll)

    def stop(self, timeout: float = 15.0) -> dict[str, int]:
        """SIGINT to every running node, newest first; ``{label: exit code}`` of all."""
        for p in reversed(self.procs):
            if p.returncode is None:
                rc = p.stop(timeout)
                self.exit_codes[p.spec.label] = rc
                if self.verbose:
                    print(f"  stopped {p.label}: exit {rc}", file=sys.stderr, flush=True)
        return dict(self.exit_codes)

    def unclean(self) -> dict[str, int]:
        """Nodes that did not exit with 0 (after :meth:`stop`)."""
        return {k: v for k, v in self.exit_codes.items() if v != 0}


def sigterm_as_interrupt() -> Callable[[], None]:
    """Make SIGTERM raise KeyboardInterrupt in the main thread (graceful stop); returns an undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(_sig: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, old)


# ------------------------------------------------------------------------ progress
class Progress:
    """Progress lines ``label: done/total (pct) rate/s ETA`` at most every ``period`` s (stderr)."""

    def __init__(self, label: str, total: float, unit: str = "steps", period: float = 2.0,
                 stream: Any = None, enabled: bool = True) -> None:
        self.label, self.total, self.unit, self.period = label, float(total), unit, period
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.t0 = time.monotonic()
        self._last = -math.inf
        self.done = 0.0

    def update(self, done: float, extra: str = "", force: bool = False) -> None:
        """Report ``done`` units so far (printed when ``period`` has passed or ``force``)."""
        self.done = float(done)
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < self.period):
            return
        self._last = now
        print(self.line(now) + (f"  {extra}" if extra else ""), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        """The current progress line."""
        elapsed = (time.monotonic() if now is None else now) - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        pct = 100.0 * self.done / self.total if self.total > 0 else 100.0
        eta = f"{left:5.0f} s" if math.isfinite(left) else "    ? s"
        return (f"[{self.label}] {self.done:.0f}/{self.total:.0f} {self.unit} ({pct:5.1f} %)  "
                f"{rate:6.1f} {self.unit}/s  elapsed {elapsed:5.0f} s  ETA {eta}")


# ------------------------------------------------------------------------ rclpy side
class GraphClient:
    """The runner's own rclpy node in the graph's domain, spun by an executor thread.

    Create it inside ``with Graph(...)`` (the domain is set in the environment then).
    """

    def __init__(self, name: str = "bihap_runner", domain_id: int | None = None) -> None:
        import rclpy  # noqa: PLC0415
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
        from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415

        self._rclpy = rclpy
        self.context = rclpy.Context()
        dom = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain_id is None else domain_id
        rclpy.init(context=self.context, domain_id=dom, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException  # noqa: PLC0415

        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):  # noqa: BLE001 - shutdown races
            pass

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 20.0) -> Any:
        """Call a service and wait for its response (GraphError on timeout)."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise GraphError(f"service {name} not available within {timeout:g} s")
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise GraphError(f"service {name} did not answer within {timeout:g} s")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: Mapping[str, Any], timeout: float = 20.0) -> None:
        """Set parameters of a remote node; GraphError when one is refused."""
        from rcl_interfaces.srv import SetParameters  # noqa: PLC0415
        from rclpy.parameter import Parameter  # noqa: PLC0415

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        res = self.call(SetParameters, f"/{node_name}/set_parameters", req, timeout)
        bad = [f"{k}: {r.reason}" for k, r in zip(values, res.results) if not r.successful]
        if bad:
            raise GraphError(f"{node_name} refused parameters: {'; '.join(bad)}")

    def close(self) -> None:
        """Stop spinning, shut the context down."""
        try:
            self.executor.shutdown(timeout_sec=5.0)
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)
            self._thread.join(timeout=5.0)


def resolve_executable(package: str, executable: str) -> Path:
    """``<prefix of PACKAGE>/lib/PACKAGE/EXECUTABLE``, exactly like ``ros2 run``.

    Raises :class:`ExecutableNotFound` naming what is missing (the package is not in the
    ament index, or it has no such executable: the ones it has are listed).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix  # noqa: PLC0415

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise ExecutableNotFound(f"package {package!r} not found in the ament index "
                                 f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')})") from None
    libdir = prefix / "lib" / package
    path = libdir / executable
    if path.is_file() and os.access(path, os.X_OK):
        return path
    found = sorted(p.name for p in libdir.iterdir()
                   if p.is_file() and os.access(p, os.X_OK)) if libdir.is_dir() else []
    raise ExecutableNotFound(f"no executable {executable!r} in package {package!r} "
                             f"(has: {', '.join(found) or 'none'})")


__all__ = ["DomainLease", "Graph", "GraphClient", "GraphError", "NodeProc", "NodeSpec", "Progress",
           "ExecutableNotFound", "git_revision", "resolve_executable", "sigterm_as_interrupt", "write_params_file"]
