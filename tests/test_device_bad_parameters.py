"""One rule for bad parameters in every node of the workspace: a value out of its range, of the
wrong type or non-finite stops the node at start-up with exit code 2 and exactly one line on
stderr that names the parameter, its value and what is allowed (no traceback).

(In this file because the rule came with the device-link issue; it covers every ``*_node``
executable: device bridge and emulator, sim, policy, feedback, game, simulated operator,
reference generator, recorder, player.) The 30 starts run a few at a time.
"""
from __future__ import annotations

import os
import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest
from harness import resolve_executable

#: (package, executable, {kind: (parameter, value as given on the command line, value as printed)})
NODES = [
    ("bihap_device", "device_bridge", {"range": ("torque_limit", "5.0", "5.0"),
                                       "type": ("torque_limit", "abc", "abc"),
                                       "nonfinite": ("link_timeout", ".nan", "nan")}),
    ("bihap_device", "device_emulator", {"range": ("tcp_port", "70000", "70000"),
                                         "type": ("session_timeout", "abc", "abc"),
                                         "nonfinite": ("session_timeout", ".inf", "inf")}),
    ("bihap_sim", "sim_node", {"range": ("control_period", "5.0", "5.0"),
                               "type": ("control_period", "abc", "abc"),
                               "nonfinite": ("initial_yaw", ".inf", "inf")}),
    ("bihap_policy", "policy_node", {"range": ("target_timeout", "100.0", "100.0"),
                                     "type": ("target_timeout", "abc", "abc"),
                                     "nonfinite": ("target_wait", ".nan", "nan")}),
    ("bihap_feedback", "feedback_node", {"range": ("theta_s", "7.0", "7.0"),
                                         "type": ("rate_hz", "abc", "abc"),
                                         "nonfinite": ("input_timeout", ".inf", "inf")}),
    ("bihap_eval", "game", {"range": ("trial_duration", "1.0e9", "1000000000.0"),
                            "type": ("theta_s", "abc", "abc"),
                            "nonfinite": ("warmup", ".nan", "nan")}),
    ("bihap_eval", "simulated_operator", {"range": ("rate", "5000.0", "5000.0"),
                                          "type": ("rate", "abc", "abc"),
                                          "nonfinite": ("gain", ".inf", "inf")}),
    ("bihap_eval", "reference_generator", {"range": ("rate", "5000.0", "5000.0"),
                                           "type": ("amplitude", "abc", "abc"),
                                           "nonfinite": ("omega", ".inf", "inf")}),
    ("bihap_eval", "recorder", {"range": ("poll_period", "100.0", "100.0"),
                                "type": ("qos_depth", "abc", "abc"),
                                "nonfinite": ("flush_period", ".nan", "nan")}),
    ("bihap_eval", "player", {"range": ("rate", "1000.0", "1000.0"),
                              "type": ("rate", "abc", "abc"),
                              "nonfinite": ("start_offset", ".inf", "inf")}),
]
KINDS = ("range", "type", "nonfinite")


def _start(package: str, executable: str, name: str, value: str, cwd) -> subprocess.CompletedProcess:
    """Run the node with one bad parameter; a node that does not exit is killed (a hang bound)."""
    argv = [str(resolve_executable(package, executable)), "--ros-args", "-p", f"{name}:={value}"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        err += "\n(still running after 90 s: killed)"
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


@pytest.fixture(scope="module")
def results(tmp_path_factory, ros_domain_module):
    cases = [(pkg, exe, kind, *spec[kind]) for pkg, exe, spec in NODES for kind in KINDS]
    cwd = tmp_path_factory.mktemp("bad_parameters")
    with ThreadPoolExecutor(max_workers=4) as pool:
        futures = {(pkg, exe, kind): pool.submit(_start, pkg, exe, name, value, cwd)
                   for pkg, exe, kind, name, value, _shown in cases}
        return {key: f.result() for key, f in futures.items()}


@pytest.fixture(scope="module")
def ros_domain_module():
    """A ROS domain of its own for the module (the starts never reach the graph, but still)."""
    from harness import DomainLease

    lease = DomainLease()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(lease.domain_id)
    try:
        yield lease.domain_id
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        lease.release()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("package, executable, spec", NODES, ids=[exe for _pkg, exe, _s in NODES])
def test_bad_parameter_exits_2_with_one_line(results, package, executable, spec, kind):
    proc = results[(package, executable, kind)]
    name, _given, shown = spec[kind]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    print(f"{executable} {name}:={_given} -> exit {proc.returncode}: {lines}")
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert line.startswith(f"{executable}: invalid parameters: ") or \
        line.startswith(f"{executable.removesuffix('_node')}: invalid parameters: "), line
    assert name in line and shown in line.lower(), line
    assert any(word in line for word in ("allowed", "must", "one of")), line  # what would be accepted
