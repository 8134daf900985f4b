"""The ``device_emulator`` executable without ROS: prints its address, serves, exits cleanly."""

import os
import signal
import subprocess
import sys

import pytest

from bihap_device.bridge_core import BridgeConfig, BridgeCore
from bihap_device.link import wait_for

PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _start(*args):
    env = dict(os.environ, PYTHONPATH=PKG_ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "bihap_device.device_emulator", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.parametrize("transport", ["pty", "tcp"])
def test_cli_serves_and_stops_on_sigint(tmp_path, transport):
    path_file = tmp_path / "pty_path"
    args = ["--transport", transport, "--tcp-port", "0", "--pty-path-file", str(path_file),
            "--pty-link", str(tmp_path / "dev")]
    proc = _start(*args)
    try:
        first = proc.stdout.readline().split()
        if transport == "pty":
            assert first[0] == "PTY" and first[1].startswith("/dev/")
            assert path_file.read_text().strip() == first[1]
            assert os.path.realpath(tmp_path / "dev") == first[1]
            url = str(tmp_path / "dev")
        else:
            assert first[0] == "TCP"
            url = f"socket://{first[1]}"
        n = []
        core = BridgeCore(BridgeConfig(url=url), on_imu=lambda e, s, t: n.append(t))
        core.start()
        try:
            assert wait_for(lambda: len(n) > 20, 5.0)
        finally:
            core.stop()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30.0) == 0  # a hang bound
        if transport == "pty":
            assert not os.path.lexists(tmp_path / "dev")  # link removed on exit
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_cli_rejects_bad_arguments():
    proc = _start("--transport", "carrier-pigeon")
    assert proc.wait(60.0) == 2  # a hang bound: the start-up imports alone take seconds on a busy machine
    proc.stdout.close()
    proc.stderr.close()
