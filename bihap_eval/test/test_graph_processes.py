"""bihap_eval.graph.processes, the rclpy-free harness of experiments and tests/ (no ROS graph)."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
import yaml

from bihap_eval.graph import processes
from bihap_eval.graph.processes import (
    CLEAN_EXIT_CODES,
    DomainLease,
    ExecutableNotFound,
    Graph,
    GraphError,
    NodeLauncher,
    NodeSpec,
    resolve_executable,
    write_params_file,
)


# ------------------------------------------------------------------------ domains
@pytest.fixture
def two_ids(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> range:
    """Leases drawn from ids 7..8 with locks in a private folder (no clash with real runs)."""
    ids = range(7, 9)
    monkeypatch.setattr(processes, "DOMAIN_IDS", ids)
    monkeypatch.setattr(processes, "DOMAIN_LOCK_DIR", tmp_path / "locks")
    return ids


def test_lock_folder_is_the_machine_wide_one():
    assert processes.DOMAIN_LOCK_DIR == Path(tempfile.gettempdir()) / "bihap-ros-domains"
    assert list(processes.DOMAIN_IDS) == list(range(1, 102))


def test_two_leases_never_share_an_id_and_a_released_id_is_free_again(two_ids: range):
    a, b = DomainLease(), DomainLease(start=3)
    assert {a.domain_id, b.domain_id} == set(two_ids)
    with pytest.raises(GraphError, match="7..8 are in use"):
        DomainLease()
    a.release()
    assert not a.held
    a.release()  # idempotent
    with DomainLease() as c:
        assert c.domain_id == a.domain_id and c.held
    assert not c.held
    b.release()


def test_a_lease_held_by_another_process_is_skipped_until_it_dies(two_ids: range, tmp_path: Path):
    lock_dir = tmp_path / "locks"
    lock_dir.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import fcntl, sys, time\n"
         f"fh = open({str(lock_dir / '7.lock')!r}, 'w')\n"
         "fcntl.flock(fh, fcntl.LOCK_EX)\n"
         "print('held', flush=True)\n"
         "time.sleep(60)\n"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        for _ in range(3):
            lease = DomainLease()
            assert lease.domain_id == 8
            lease.release()
    finally:
        holder.kill()
        holder.wait()
    lease = DomainLease(start=-os.getpid() * 7)  # start the search at the first id
    assert lease.domain_id == 7  # the OS released the dead holder's lock
    lease.release()


def test_graph_sets_the_domain_environment_and_restores_it(two_ids: range, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch):
    monkeypatch.delenv("BIHAP_GRAPH_DOMAIN_ID", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "55")
    monkeypatch.setenv("ROS_STATIC_PEERS", "10.0.0.1")
    with Graph(tmp_path / "g", verbose=False) as graph:
        assert graph.domain_id in two_ids
        assert os.environ["ROS_DOMAIN_ID"] == str(graph.domain_id)
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert "ROS_STATIC_PEERS" not in os.environ and "ROS_STATIC_PEERS" not in graph.env
        assert graph.env["ROS_DOMAIN_ID"] == str(graph.domain_id)
        other = DomainLease()  # the graph's id stays taken while it runs
        assert other.domain_id != graph.domain_id
        other.release()
    assert os.environ["ROS_DOMAIN_ID"] == "55" and os.environ["ROS_STATIC_PEERS"] == "10.0.0.1"
    assert (tmp_path / "g" / "logs").is_dir()
    a, b = DomainLease(), DomainLease()  # both ids free again
    a.release(), b.release()


# ------------------------------------------------------------------------ params files
def test_params_file_contents(tmp_path: Path):
    f = write_params_file(tmp_path / "p.yaml", {
        "rate": 1.0, "seed": 2, "name": "s", "gains": (1.0, 2.5), "flags": [True, False],
        "output": tmp_path / "bag", "limit": math.inf, "bad": math.nan, "on": True})
    doc = yaml.safe_load(f.read_text())
    assert list(doc) == ["/**"]
    p = doc["/**"]["ros__parameters"]
    assert p["rate"] == 1.0 and isinstance(p["rate"], float)  # stays a double
    assert p["seed"] == 2 and isinstance(p["seed"], int)
    assert p["gains"] == [1.0, 2.5] and p["flags"] == [True, False] and p["on"] is True
    assert p["output"] == str(tmp_path / "bag") and p["name"] == "s"
    assert p["limit"] == math.inf and math.isnan(p["bad"])
    assert "rate: 1.0" in f.read_text() and ".inf" in f.read_text() and ".nan" in f.read_text()
    g = write_params_file(tmp_path / "q.yaml", {"a": 1}, node_name="/game")
    assert yaml.safe_load(g.read_text()) == {"/game": {"ros__parameters": {"a": 1}}}


# ------------------------------------------------------------------------ executables
def test_resolve_executable_finds_what_ros2_run_runs():
    path = resolve_executable("bihap_eval", "reference_generator")
    assert path.name == "reference_generator" and path.parent.name == "bihap_eval"
    assert path.parent.parent.name == "lib" and os.access(path, os.X_OK)


def test_resolve_executable_names_the_missing_package():
    with pytest.raises(ExecutableNotFound, match="'no_such_pkg' is not in the ament index") as err:
        resolve_executable("no_such_pkg", "x")
    assert "AMENT_PREFIX_PATH" in str(err.value)


def test_resolve_executable_lists_the_executables_the_package_has():
    with pytest.raises(ExecutableNotFound) as err:
        resolve_executable("bihap_eval", "no_such_exe")
    msg = str(err.value)
    assert "'no_such_exe'" in msg and "'bihap_eval'" in msg
    has = msg.split("has: ", 1)[1]
    for exe in ("game", "player", "recorder", "reference_generator"):
        assert exe in has


def test_resolve_executable_raises_the_given_error_type():
    class Mine(AssertionError):
        pass

    with pytest.raises(Mine):
        resolve_executable("bihap_eval", "no_such_exe", error=Mine)


def test_graph_start_refuses_unknown_executables_and_duplicate_labels(tmp_path: Path):
    graph = Graph(tmp_path, domain_id=7, verbose=False)
    with pytest.raises(ExecutableNotFound):
        graph.start(NodeSpec("bihap_eval", "no_such_exe"))
    assert graph.processes == []
    graph.specs["reference_generator"] = NodeSpec("bihap_eval", "reference_generator")
    with pytest.raises(GraphError, match="already in the graph"):
        graph.start(NodeSpec("bihap_eval", "reference_generator"))


# ------------------------------------------------------------------------ processes
CHILD = """
import signal, sys, time
mode = sys.argv[1]
if mode in ("ignore_int", "ignore_all"):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
if mode == "ignore_all":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
if mode == "exit3":
    print("failing", flush=True)
    sys.exit(3)
print("ready", flush=True)
try:
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(0)
"""


@pytest.fixture
def launcher(tmp_path: Path):
    la = NodeLauncher(tmp_path)
    yield la
    for p in la.processes:  # never leave a child behind
        if p.is_running():
            p.process.kill()
            p.process.wait()


def _child(la: NodeLauncher, mode: str, **kw):
    return la.command([sys.executable, "-c", CHILD, mode], label=("py", mode), **kw)


def test_sigint_stops_cleanly_with_exit_0(launcher: NodeLauncher):
    p = _child(launcher, "clean")
    assert p.wait_for_output("ready", timeout=20.0)
    assert p.is_running() and p.label == f"py/clean[{p.process.pid}]"
    assert p.stop(timeout=10.0) == 0 and p.stopped
    assert p.exit_problem() is None and "interrupted" in p.output()
    p.assert_clean_exit()
    assert p.log_path.parent == launcher.workdir and p.log_path.name == "00_py_clean.log"
    assert p.stop() == 0  # stopping again only reports the code


def test_a_process_ignoring_sigint_gets_sigterm_which_is_never_clean(launcher: NodeLauncher):
    p = _child(launcher, "ignore_int")
    p.wait_for_output("ready", timeout=20.0)
    t0 = time.monotonic()
    assert p.stop(timeout=0.5) == -signal.SIGTERM
    assert time.monotonic() - t0 < 5.0
    assert "exited with -15, expected one of [0]" in p.exit_problem()
    with pytest.raises(GraphError, match="last output:\nready"):
        p.assert_clean_exit()


def test_a_process_ignoring_sigterm_too_gets_sigkill(launcher: NodeLauncher, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(processes, "KILL_WAIT", 0.5)
    p = _child(launcher, "ignore_all")
    p.wait_for_output("ready", timeout=20.0)
    assert p.stop(timeout=0.5) == -signal.SIGKILL


def test_escalation_reaches_the_whole_process_group(launcher: NodeLauncher):
    script = ("import signal, subprocess, sys, time\n"
              "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
              "g = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
              "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(60)'])\n"
              "print('grandchild', g.pid, flush=True)\n"
              "time.sleep(60)\n")
    p = launcher.command([sys.executable, "-c", script], label=("py", "group"))
    grandchild = int(p.wait_for_output(r"grandchild (\d+)", timeout=20.0).group(1))
    assert p.stop(timeout=0.5) == -signal.SIGTERM

    def gone() -> bool:
        try:
            state = Path(f"/proc/{grandchild}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        return state == "Z"
    processes.poll_until(gone, 10.0, "the grandchild did not die")


def test_expected_exit_codes_and_early_exit_while_waiting(launcher: NodeLauncher):
    p = _child(launcher, "exit3", expected_exit={3})
    with pytest.raises(GraphError, match=r"exited \(3\) before printing /ready/; last output:\nfailing"):
        p.wait_for_output("ready", timeout=20.0)
    assert p.wait(timeout=10.0) == 3
    assert p.exit_problem() is None
    p.expected_exit = CLEAN_EXIT_CODES
    assert p.exit_problem(3) is not None


def test_output_wait_times_out_and_stop_all_goes_newest_first(launcher: NodeLauncher):
    first, second = _child(launcher, "clean"), _child(launcher, "ignore_int")
    first.wait_for_output("ready", timeout=20.0)
    with pytest.raises(GraphError, match="did not print /never/ within 0.2 s"):
        first.wait_for_output("never", timeout=0.2)
    second.wait_for_output("ready", timeout=20.0)
    second.stopped = True  # as a test does when it signals a process itself
    assert [(p.name, rc) for p, rc in launcher.stop_all(timeout=10.0)] == [("clean", 0)]
    assert second.is_running()
    assert second.stop(timeout=0.2) == -signal.SIGTERM


def test_node_argv_has_params_remaps_rename_and_ros_args(launcher: NodeLauncher,
                                                        monkeypatch: pytest.MonkeyPatch):
    # the "node" is python itself (-c pass ignores the rest): no process joins a ROS domain
    monkeypatch.setattr(processes, "resolve_executable", lambda pkg, exe, error: Path(sys.executable))
    p = launcher.start_node("bihap_eval", "reference_generator", params={"rate": 5.0},
                            remaps={"/a": "/b"}, node_name="ref", ros_args=["--log-level", "warn"],
                            args=["-c", "pass"])
    assert p.wait(timeout=20.0) == 0
    assert p.argv[:4] == [sys.executable, "-c", "pass", "--ros-args"]
    assert p.argv[4] == "--params-file" and Path(p.argv[5]).name == "00_reference_generator.params.yaml"
    assert p.argv[6:] == ["-r", "/a:=/b", "-r", "__node:=ref", "--log-level", "warn"]
    assert p.log_path.name == "00_bihap_eval_reference_generator.log"
    bare = launcher.start_node("bihap_eval", "reference_generator", args=["-c", "pass"])
    assert bare.wait(timeout=20.0) == 0
    assert bare.argv == [sys.executable, "-c", "pass"]  # no empty --ros-args


def test_wait_on_condition_returns_when_notified_and_fails_with_the_message() -> None:
    import threading

    from bihap_eval.graph.runner import GraphError, wait_on_condition

    cond, box, ticks = threading.Condition(), {"v": 0}, []

    def later() -> None:
        with cond:
            box["v"] = 1
            cond.notify_all()

    threading.Timer(0.05, later).start()
    wait_on_condition(cond, lambda: box["v"] == 1, 10.0, lambda: "never", tick=lambda: ticks.append(1))
    assert ticks  # the lock was released to tick between the waits
    with pytest.raises(GraphError, match="still 1"):
        wait_on_condition(cond, lambda: box["v"] == 2, 0.2, lambda: f"still {box['v']}", period=0.05)
