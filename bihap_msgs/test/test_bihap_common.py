"""Unit tests of bihap_common (installed by bihap_msgs): parameter errors, run_node's exit codes,
diagnostics and angles."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from bihap_common.angles import tilt_from_quaternion, unwrap, wrap_angle, yaw_from_quaternion, yaw_to_quaternion
from bihap_common.node_main import EXECUTOR_ENV, EXECUTORS, executor_kind
from bihap_common.params import Param, allowed_texts, exit_bad_parameters, parameter_error_line

# ------------------------------------------------------------------ params: the error lines

RANGE_MSG = ("Invalid parameter value (5.0) for parameter. Reason: Parameter torque_limit out of range "
             "Min: 0.0, Max: 0.2, value: 5.0: torque_limit")
INT_RANGE_MSG = ("Invalid parameter value (70000) for parameter. Reason: Parameter tcp_port out of range. "
                 "Min: 0, Max: 65535, value: 70000: tcp_port")
TYPE_MSG = "Trying to set parameter 'rate_hz' to 'abc' of type 'STRING', expecting type 'DOUBLE': rate_hz"


def test_range_error_line() -> None:
    assert parameter_error_line(ValueError(RANGE_MSG)) == "torque_limit = 5.0: outside the allowed range [0.0, 0.2]"
    assert parameter_error_line(ValueError(INT_RANGE_MSG)) == "tcp_port = 70000: outside the allowed range [0, 65535]"


def test_type_error_line_with_and_without_allowed() -> None:
    assert parameter_error_line(ValueError(TYPE_MSG)) == "rate_hz = 'abc' (string): wrong type, allowed: double"
    assert parameter_error_line(ValueError(TYPE_MSG), {"rate_hz": "[1, 1000]"}) == \
        "rate_hz = 'abc' (string): wrong type, allowed: double in [1, 1000]"


def test_other_messages_pass_on_one_line() -> None:
    assert parameter_error_line(ValueError("mode = 'x':\n  allowed one of   a, b")) == "mode = 'x': allowed one of a, b"


def test_exit_bad_parameters_prints_one_line(capsys) -> None:
    assert exit_bad_parameters("sim_node", ValueError(RANGE_MSG)) == 2
    err = capsys.readouterr().err
    assert err == "sim_node: invalid parameters: torque_limit = 5.0: outside the allowed range [0.0, 0.2]\n"


def test_param_table_descriptors_and_allowed() -> None:
    table = (Param("rate", 25.0, "Hz", 1.0, 1000.0), Param("port", 5, "port", 0, 65535, read_only=True),
             Param("on", True, "flag"), Param("t", 0.5, "s", 0.1, 60.0, allowed="[0.1, 60.0]"))
    d = table[0].descriptor()
    assert d.description == "Hz" and not d.read_only
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (1.0, 1000.0)
    assert not d.integer_range
    d = table[1].descriptor()
    assert d.read_only and d.integer_range[0].to_value == 65535 and d.integer_range[0].step == 1
    assert not table[2].descriptor().floating_point_range and not table[2].descriptor().integer_range
    assert allowed_texts(table) == {"rate": "[1, 1000]", "port": "[0, 65535]", "t": "[0.1, 60.0]"}
    with pytest.raises(ValueError):
        Param("half", 1.0, "only a min", min=0.0)


def test_real_rclpy_errors_are_rephrased() -> None:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node

    from bihap_common.params import declare_parameters

    table = (Param("rate", 25.0, "Hz", 1.0, 1000.0),)
    for value, expected in (("5000.0", "rate = 5000.0: outside the allowed range [1.0, 1000.0]"),
                            ("abc", "rate = 'abc' (string): wrong type, allowed: double in [1, 1000]"),
                            ("30.0", None)):
        context = rclpy.Context()
        rclpy.init(args=["x", "--ros-args", "-p", f"rate:={value}"], context=context)
        node = Node("bihap_common_test", context=context)
        try:
            if expected is None:
                assert declare_parameters(node, table) == {"rate": 30.0}
            else:
                with pytest.raises((ValueError, ParameterException)) as info:
                    declare_parameters(node, table)
                assert parameter_error_line(info.value, allowed_texts(table)) == expected
        finally:
            node.destroy_node()
            context.try_shutdown()


# ------------------------------------------------------------------ run_node in a real process

NODE_SCRIPT = textwrap.dedent("""
    import sys
    from rclpy.node import Node
    from bihap_common.node_main import run_node
    from bihap_common.params import Param, declare_parameters

    MODE = sys.argv[1]

    class Probe(Node):
        def __init__(self):
            super().__init__("probe_node")
            values = declare_parameters(self, (Param("period", 0.01, "timer period (s)", 0.001, 1.0),))
            if MODE == "value_error":
                raise ValueError("period = 0.01: a core's own check, allowed: nothing")
            self.pub = self.create_publisher(__import__("std_msgs.msg").msg.Float64, "/bihap_common_probe", 10)
            self.create_timer(values["period"], self._tick)
            self.ticks = 0

        def _tick(self):
            self.ticks += 1
            if self.ticks == 1:
                print("READY", flush=True)
            if MODE == "crash" and self.ticks == 3:
                raise RuntimeError("a bug in a callback")
            if MODE == "callback_value_error" and self.ticks == 3:
                raise ValueError("bad input in a callback")
            self.pub.publish(__import__("std_msgs.msg").msg.Float64(data=float(self.ticks)))

    class ThreadedProbe(Node):
        # Publishes from its own thread from construction on (as the device bridge's link thread
        # does) and stops it in destroy_node, slowly: a context shut down before the node is
        # destroyed shows up as an error from the thread.

        def __init__(self):
            super().__init__("probe_node")
            import threading
            self.pub = self.create_publisher(__import__("std_msgs.msg").msg.Float64, "/bihap_common_probe", 10)
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()

        def _run(self):
            msg = __import__("std_msgs.msg").msg.Float64()
            while not self._stop.wait(0.001):
                if not self.context.ok():
                    print("CONTEXT SHUT DOWN UNDER A LIVE NODE", file=sys.stderr, flush=True)
                    return
                self.pub.publish(msg)

        def destroy_node(self):
            import time
            time.sleep(0.2)  # a slow stop (the bridge zeroes the device and joins two threads)
            self._stop.set()
            self._thread.join()
            super().destroy_node()

    if MODE == "thread_before_spin":
        import time
        import bihap_common.node_main as nm
        make = nm.make_executor

        def slow_make_executor(kind, node):  # the signal lands after construction, before the spin
            print("READY", flush=True)
            time.sleep(30)
            return make(kind, node)

        nm.make_executor = slow_make_executor
        sys.exit(run_node(ThreadedProbe, "probe_node", [sys.argv[0], "--ros-args", *sys.argv[2:]]))
    sys.exit(run_node(Probe, "probe_node", [sys.argv[0], "--ros-args", *sys.argv[2:]]))
""")


def _start(tmp_path, mode: str, *ros_args: str, executor: str = "events") -> subprocess.Popen:
    script = tmp_path / "probe_node.py"
    script.write_text(NODE_SCRIPT)
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "ROS_DOMAIN_ID": str(100 + os.getpid() % 100),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", EXECUTOR_ENV: executor}
    # restore_signals (default) + no preexec: the child starts with the default SIGINT disposition
    return subprocess.Popen([sys.executable, str(script), mode, *ros_args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def _wait_ready(proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.strip() == "READY":
            return
        if not line and proc.poll() is not None:
            break
    proc.kill()
    pytest.fail(f"probe node never ready: {proc.communicate()}")


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_cleanly_with_exit_0(tmp_path, sig, executor) -> None:
    proc = _start(tmp_path, "run", "-p", "period:=0.001", executor=executor)  # a busy timer: signals land in callbacks too
    _wait_ready(proc)
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "FATAL" not in err, err  # (no "Exception in 'timers' callback")


def test_a_signal_before_the_spin_destroys_the_node_before_the_context_shuts_down(tmp_path) -> None:
    """A node's own thread may publish before the spin begins (the device bridge's link thread
    does): a Ctrl-C in that window must still stop the node while its context is valid (a CI
    run failed on 'publisher's context is invalid' from the bridge's link thread)."""
    proc = _start(tmp_path, "thread_before_spin")
    _wait_ready(proc)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "CONTEXT SHUT DOWN" not in err and "Traceback" not in err, err


def test_range_error_at_construction_exits_2_with_one_line(tmp_path) -> None:
    proc = _start(tmp_path, "run", "-p", "period:=5.0")
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert err.strip().splitlines() == ["probe_node: invalid parameters: period = 5.0: outside the allowed "
                                        "range [0.001, 1.0]"]


def test_value_error_at_construction_exits_2(tmp_path) -> None:
    proc = _start(tmp_path, "value_error")
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert err.strip().splitlines() == ["probe_node: invalid parameters: period = 0.01: a core's own check, "
                                        "allowed: nothing"]


@pytest.mark.parametrize("executor", EXECUTORS)
@pytest.mark.parametrize("mode", ["crash", "callback_value_error"])
def test_exception_in_a_callback_is_a_crash_exit_1(tmp_path, mode, executor) -> None:
    """Only construction-time errors are bad parameters; a ValueError from a callback is a bug."""
    proc = _start(tmp_path, mode, executor=executor)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "Traceback" in err and "invalid parameters" not in err, err


def test_an_unknown_executor_is_a_bad_parameter_exit_2(tmp_path) -> None:
    proc = _start(tmp_path, "run", executor="multi")
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert err.strip().splitlines() == ["probe_node: invalid parameters: BIHAP_EXECUTOR='multi': use one of "
                                        "auto, events, single"]


def test_executor_kind_reads_the_environment() -> None:
    assert executor_kind({}) == "auto"
    assert executor_kind({EXECUTOR_ENV: " Single "}) == "single"
    with pytest.raises(ValueError, match="use one of auto, events, single"):
        executor_kind({EXECUTOR_ENV: "multi"})


def test_auto_executor_is_the_classic_one_for_a_node_paced_by_sim_time_timers() -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from bihap_common.node_main import make_executor

    class FakeNode:
        def __init__(self, sim: bool) -> None:
            self.sim = sim

        def get_parameter(self, _name: str):
            return type("P", (), {"value": self.sim})()

    class PacedNode(FakeNode):
        SIM_TIME_PACED = True

    rclpy.init(args=[])
    try:
        assert isinstance(make_executor("auto", PacedNode(True)), SingleThreadedExecutor)
        assert not isinstance(make_executor("auto", PacedNode(False)), SingleThreadedExecutor)
        assert not isinstance(make_executor("auto", FakeNode(True)), SingleThreadedExecutor)  # reacts only
        assert not isinstance(make_executor("auto", FakeNode(False)), SingleThreadedExecutor)
        assert not isinstance(make_executor("auto", object()), SingleThreadedExecutor)  # (no parameter)
        assert isinstance(make_executor("single", FakeNode(False)), SingleThreadedExecutor)
    finally:
        rclpy.try_shutdown()


# ------------------------------------------------------------------ diagnostics

def test_diagnostics_publisher_builds_statuses() -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node

    from bihap_common.diagnostics import ERROR, WARN, DiagnosticsPublisher

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = Node("bihap_common_diag_test", context=context)
    try:
        diag = DiagnosticsPublisher(node, "hw")
        st = diag.status("pkg: node", WARN, "2 problems", {"count": 2, "mode": "x"})
        assert (st.name, st.hardware_id, st.level, st.message) == ("pkg: node", "hw", DiagnosticStatus.WARN,
                                                                   "2 problems")
        assert [(kv.key, kv.value) for kv in st.values] == [("count", "2"), ("mode", "x")]
        assert diag.status("n", 2, "m", hardware_id="other").level == ERROR
        assert diag.status("n", 2, "m", hardware_id="other").hardware_id == "other"
        diag.publish(st, st)  # no subscriber needed
    finally:
        node.destroy_node()
        context.try_shutdown()


# ------------------------------------------------------------------ angles

def test_yaw_of_unit_and_non_unit_quaternions() -> None:
    for yaw in (0.0, 0.3, -1.2, 3.0, -3.0):
        x, y, z, w = yaw_to_quaternion(yaw)
        assert yaw_from_quaternion(x, y, z, w) == pytest.approx(yaw, abs=1e-12)
        for scale in (1e-5, 0.5, 3.0, 1e100):  # homogeneous: the scale does not matter
            assert yaw_from_quaternion(scale * x, scale * y, scale * z, scale * w) == pytest.approx(yaw, abs=1e-12)
    # a pitched quaternion: yaw of the z-y'-x'' decomposition
    half = 0.25
    assert yaw_from_quaternion(0.0, math.sin(half), 0.0, math.cos(half)) == pytest.approx(0.0, abs=1e-15)


def test_yaw_rejects_non_finite_and_zero_quaternions() -> None:
    for q in ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1e-7, 0.0), (math.nan, 0, 0, 1), (0, 0, math.inf, 1),
              (0.0, 0.0, 1e200, 1e200)):
        assert math.isnan(yaw_from_quaternion(*q)), q
    assert not math.isnan(yaw_from_quaternion(0.0, 0.0, 1e-7, 0.0, min_norm_sq=1e-18))
    assert yaw_from_quaternion(0.0, 0.0, 1.0, 0.0) == pytest.approx(math.pi)  # yaw pi: +-pi both fine


def test_wrap_angle_is_half_open_at_pi() -> None:
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi) == -math.pi
    assert -math.pi <= wrap_angle(math.nextafter(math.pi, 0.0)) < math.pi  # never +pi, even when a+pi rounds
    for a in (7.0, -7.0, 1e6, -1e6, 0.0):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert math.remainder(w - a, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(wrap_angle(math.nan)) and wrap_angle(math.inf) == math.inf


def test_unwrap_across_the_branch_cut() -> None:
    assert unwrap(3.1, -3.1) == pytest.approx(-3.1 + 2 * math.pi)
    assert unwrap(-3.1, 3.1) == pytest.approx(3.1 - 2 * math.pi)
    assert unwrap(10 * math.pi + 0.1, 0.2) == pytest.approx(10 * math.pi + 0.2)
    assert unwrap(0.0, 0.5) == 0.5
    assert math.isnan(unwrap(0.0, math.nan))
    # a stream of wrapped readings through +-pi becomes continuous
    ref, out = 0.0, []
    for k in range(40):
        ref = unwrap(ref, wrap_angle(0.3 * k))
        out.append(ref)
    assert out == pytest.approx([0.3 * k for k in range(40)], abs=1e-9)


def test_publish_unless_shutting_down_drops_only_during_a_shutdown() -> None:
    from types import SimpleNamespace

    from bihap_common.node_main import publish_unless_shutting_down

    class Pub:
        def __init__(self, fail: bool) -> None:
            self.fail, self.sent = fail, []

        def publish(self, msg: object) -> None:
            if self.fail:
                raise RuntimeError("context is invalid")
            self.sent.append(msg)

    up = SimpleNamespace(context=SimpleNamespace(ok=lambda: True))
    down = SimpleNamespace(context=SimpleNamespace(ok=lambda: False))
    ok = Pub(False)
    assert publish_unless_shutting_down(up, ok, 1) is True and ok.sent == [1]
    assert publish_unless_shutting_down(down, Pub(True), 2) is False  # a stop, not a crash
    with pytest.raises(RuntimeError):
        publish_unless_shutting_down(up, Pub(True), 3)  # while running: a real error


def test_code_state_and_short_revision_see_a_dirty_checkout(tmp_path) -> None:
    from bihap_common.provenance import code_state, sha256_file, short_revision

    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    git("init", "-q")
    (tmp_path / "a.txt").write_text("1\n")
    git("add", "a.txt")
    git("commit", "-q", "-m", "one")
    clean = code_state(tmp_path)
    assert clean["dirty"] is False and clean["diff_sha256"] is None and len(clean["revision"]) == 40
    assert short_revision(tmp_path) == clean["revision"][:12]
    (tmp_path / "a.txt").write_text("2\n")
    dirty = code_state(tmp_path)
    assert dirty["dirty"] is True and len(dirty["diff_sha256"]) == 64
    assert short_revision(tmp_path).endswith("-dirty")
    assert len(sha256_file(tmp_path / "a.txt")) == 64

    # a training run's files being rewritten are data, not code; asked from a subfolder, the
    # whole checkout still counts
    git("checkout", "-q", "a.txt")
    run = tmp_path / "bihap_policy" / "runs" / "r1"
    run.mkdir(parents=True)
    (run / "state.json").write_text("{}\n")
    (tmp_path / "bihap_policy" / "code.py").write_text("x = 1\n")
    git("add", ".")
    git("commit", "-q", "-m", "two")
    (run / "state.json").write_text('{"env_steps": 5}\n')
    assert code_state(tmp_path)["dirty"] is False and code_state(run)["dirty"] is False
    (tmp_path / "a.txt").write_text("3\n")
    assert code_state(run)["dirty"] is True
    git("checkout", "-q", "a.txt")
    (tmp_path / "bihap_policy" / "code.py").write_text("x = 2\n")
    assert code_state(tmp_path / "bihap_policy")["dirty"] is True


def test_stamps_as_integer_nanoseconds_and_float_seconds() -> None:
    from types import SimpleNamespace

    from bihap_common.stamps import stamp_to_ns, stamp_to_seconds

    stamp = SimpleNamespace(sec=1_700_000_000, nanosec=40_000_001)
    assert stamp_to_ns(stamp) == 1_700_000_000_040_000_001  # exact: no float on the way
    assert stamp_to_seconds(stamp) == pytest.approx(1_700_000_000.04, abs=1e-6)
    assert stamp_to_ns(SimpleNamespace(sec=0, nanosec=999_999_999)) == 999_999_999


def test_observation_key_is_episode_step_and_stamp_ns() -> None:
    from types import SimpleNamespace

    from bihap_common.stamps import observation_key

    def obs(episode, step, sec, nanosec):
        return SimpleNamespace(episode=episode, step=step, header=SimpleNamespace(stamp=SimpleNamespace(
            sec=sec, nanosec=nanosec)))

    assert observation_key(obs(2, 0, 4, 40_000_000)) == (2, 0, 4_040_000_000)
    assert observation_key(obs(2, 0, 4, 40_000_000)) == observation_key(obs(2, 0, 4, 40_000_000))
    assert observation_key(obs(2, 0, 4, 40_000_000)) != observation_key(obs(2, 0, 4, 80_000_000))
    assert observation_key(obs(2, 0, 4, 40_000_000)) != observation_key(obs(3, 0, 4, 40_000_000))


def test_tilt_is_zero_for_any_yaw_and_the_angle_of_a_roll_or_pitch():
    for yaw in (-3.0, 0.0, 1.2, math.pi):
        assert tilt_from_quaternion(*yaw_to_quaternion(yaw)) == pytest.approx(0.0, abs=1e-7)
    for angle in (0.3, math.pi / 2, 2.5):
        roll = (math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2))
        pitch = (0.0, 3 * math.sin(angle / 2), 0.0, 3 * math.cos(angle / 2))  # not normalised
        assert tilt_from_quaternion(*roll) == pytest.approx(angle, abs=1e-9)
        assert tilt_from_quaternion(*pitch) == pytest.approx(angle, abs=1e-9)
    assert math.isnan(tilt_from_quaternion(0.0, 0.0, 0.0, 0.0))
    assert math.isnan(tilt_from_quaternion(math.nan, 0.0, 0.0, 1.0))

