"""The bridge stops on SIGINT under use_sim_time even when /clock has stopped (a stopped
lockstep graph): its timers are on the node clock, so a wait without a wall-clock timeout never
returned and the graph runner had to SIGKILL it (exit -9 in the game experiment)."""
from __future__ import annotations

from pathlib import Path


def test_bridge_on_sim_time_without_clock_stops_cleanly_on_sigint(launch_node, tmp_path: Path) -> None:
    link = tmp_path / "bihap_device"
    emu = launch_node("bihap_device", "device_emulator", args=["--transport", "pty", "--pty-link", str(link)])
    emu.wait_for_output(r"PTY /dev/\S+", timeout=30.0)
    bridge = launch_node("bihap_device", "device_bridge", params={"url": str(link), "use_sim_time": True})
    bridge.wait_for_output(r"device link up", timeout=60.0)  # running, no /clock anywhere
    assert bridge.stop(timeout=20.0) == 0
