"""The device link tells the truth in every fault phase (real processes, a real pty or TCP socket).

The emulator runs as its own process, so it can be frozen (SIGSTOP: a hung device, its port
still open) and killed (SIGKILL: a dead device, its pty symlink left dangling). Ground truth
is the test's own record of when it did what; every /bihap/device/state message and every
/diagnostics link status stamped inside a phase must agree with it:

    phase   device                      DeviceState.connected   /diagnostics link
    up      running, session            true                    OK  "connected to ..."
    silent  SIGSTOPped (port open)      false (after link_timeout, however often the port reopens)
                                                                ERROR "... device silent ..."
    back    SIGCONTed                   true again, and stays   OK, the silence reason gone
    dead    SIGKILLed                   false                   ERROR (pty: "stale pty link")
    foreign (pty) another process got the freed /dev/pts/N: it receives no byte at all (the bridge
            sees that nobody holds the link's lock any more and does not open it; and were it
            opened, the bridge would send nothing before a device announced itself)
    back    restarted                   true                    OK

TCP runs with a shared key (the Wi-Fi case: an HMAC-SHA256 session).
"""
from __future__ import annotations

import os
import re
import signal
import time

import pytest
from harness import stamp_to_seconds

LINK_TIMEOUT = 0.5
KEEPALIVE_HZ = 20.0  # device_bridge.STATE_KEEPALIVE_HZ: DeviceState while the device is silent
MARGIN = 0.75  # detection: at most link_timeout of unread backlog (then the bridge skips) + scheduling
STATUS = "bihap_device: link"
OK, ERROR = 0, 2


def _level(status) -> int:
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def _start_emulator(launch_node, transport: str, link, port: int, key_file) -> tuple[object, int]:
    args = ["--transport", transport]
    if transport == "pty":
        args += ["--pty-link", str(link)]
    else:
        args += ["--tcp-port", str(port), "--key-file", str(key_file)]
    emu = launch_node("bihap_device", "device_emulator", args=args)
    m = emu.wait_for_output(r"(PTY (/dev/\S+)|TCP 127\.0\.0\.1:(\d+))", timeout=30.0)
    return emu, int(m.group(3) or 0)


class Record:
    """DeviceState and link diagnostics with the bridge's stamps (wall clock, like time.time())."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray

        from bihap_msgs.msg import DeviceState

        self.states = probe.subscribe("/bihap/device/state", DeviceState, qos=2000)
        self.diags = probe.subscribe("/diagnostics", DiagnosticArray, qos=200)

    def states_in(self, t0: float, t1: float):
        return [m for m in self.states.snapshot() if t0 <= stamp_to_seconds(m.header.stamp) <= t1]

    def links_in(self, t0: float, t1: float):
        return [s for a in self.diags.snapshot() if t0 <= stamp_to_seconds(a.header.stamp) <= t1
                for s in a.status if s.name == STATUS]

    def wait_state(self, predicate, after: float, timeout: float):
        return self.states.wait_for(1, timeout, lambda m: stamp_to_seconds(m.header.stamp) > after
                                    and predicate(m))[0]

    def wait_link(self, predicate, after: float, timeout: float):
        def match(a):
            return stamp_to_seconds(a.header.stamp) > after and any(
                s.name == STATUS and predicate(s) for s in a.status)
        arr = self.diags.wait_for(1, timeout, match)[0]
        return next(s for s in arr.status if s.name == STATUS and predicate(s))

    def wait_phase(self, t0: float, duration: float) -> None:
        """Until the record holds ``duration`` s of DeviceState and a link status after ``t0``."""
        self.wait_state(lambda m: True, t0 + duration, 10.0 + duration)
        self.wait_link(lambda s: True, t0 + 0.05, 10.0)

    def check(self, name: str, t0: float, t1: float, connected: bool, level: int, words: str = "",
              min_states: int = 20) -> None:
        states = self.states_in(t0, t1)
        wrong = [stamp_to_seconds(m.header.stamp) - t0 for m in states if m.connected != connected]
        print(f"{name}: {len(states)} DeviceState in {t1 - t0:.2f} s, "
              f"{len(states) - len(wrong)} with connected={connected}")
        assert len(states) >= min_states, f"{name}: the bridge stopped publishing DeviceState"
        assert not wrong, f"{name}: connected != {connected} at {wrong[:5]} s into the phase"
        links = self.links_in(t0, t1)
        for s in links:
            print(f"  /diagnostics {['OK', 'WARN', 'ERROR'][_level(s)]}: {s.message}")
        assert links, f"{name}: no link diagnostics in the phase"
        for s in links:
            assert _level(s) == level, f"{name}: diagnostics level {_level(s)} != {level}: {s.message}"
            assert re.search(words, s.message), f"{name}: /{words}/ not in {s.message!r}"


def _foreign_pty(number: str):
    """Open ptys until one gets ``number`` (the kernel hands out the lowest free one);
    (master, slave) of that one, or None."""
    held, got = [], None
    for _ in range(64):
        master, slave = os.openpty()
        if os.ttyname(slave) == number:
            got = (master, slave)
            break
        held.append((master, slave))
    for fds in held:
        for fd in fds:
            os.close(fd)
    return got


@pytest.mark.parametrize("transport", ["pty", "tcp"])
def test_link_state_agrees_with_the_device_in_every_fault_phase(launch_node, probe, tmp_path, transport):
    link = tmp_path / "bihap_device"
    key_file = tmp_path / "device.key"
    key_file.write_text(os.urandom(32).hex() + "\n")
    key_file.chmod(0o600)
    emu, port = _start_emulator(launch_node, transport, link, 0, key_file)
    params = {"url": str(link) if transport == "pty" else f"socket://127.0.0.1:{port}",
              "link_timeout": LINK_TIMEOUT, "handshake_timeout": 1.0}
    if transport == "tcp":
        params["key_file"] = str(key_file)
    rec = Record(probe)
    launch_node("bihap_device", "device_bridge", params=params)
    stopped = False
    try:
        # up
        first = rec.wait_state(lambda m: m.connected, 0.0, 60.0)
        t_up = stamp_to_seconds(first.header.stamp)
        rec.wait_phase(t_up, 1.0)
        t_stop = time.time()
        rec.check("up", t_up + 0.05, t_stop, True, OK,
                  "connected to 'bihap-emulator'" + (".*HMAC-SHA256" if transport == "tcp" else ""))

        # silent: the device hangs with its port open; the bridge reopens it again and again
        emu.process.send_signal(signal.SIGSTOP)
        stopped = True
        time.sleep(2.6)  # a fixed fault duration (not a wait for an event)
        t_cont = time.time()
        emu.process.send_signal(signal.SIGCONT)
        stopped = False
        # (while the device is silent DeviceState comes from the bridge's 20 Hz keep-alive, not
        # the device's 100 Hz reports: a third of it proves that it still publishes)
        t_from = t_stop + LINK_TIMEOUT + MARGIN
        rec.check("silent", t_from, t_cont, False, ERROR, "device silent",
                  min_states=int(KEEPALIVE_HZ / 3 * (t_cont - t_from)))

        # back: a new handshake, and the reason is gone
        back = rec.wait_state(lambda m: m.connected, t_cont, 15.0)
        t_back = stamp_to_seconds(back.header.stamp)
        rec.wait_phase(t_back, 1.0)
        t_kill = time.time()
        rec.check("back", t_back + 0.05, t_kill, True, OK, "^connected to")
        assert back.reconnects >= 1

        # dead
        emu.expected_exit = frozenset({-signal.SIGKILL})
        emu.process.send_signal(signal.SIGKILL)
        emu.stop()
        foreign = None
        if transport == "pty":
            number = os.readlink(link)  # the dangling symlink a killed emulator leaves behind
            foreign = _foreign_pty(number)
        t_dead_end = time.time() + 2.5
        try:
            if transport == "pty":  # the link dangles to a number that is someone else's now
                rec.wait_link(lambda s: "stale pty link" in s.message, t_kill + LINK_TIMEOUT, 15.0)
            while time.time() < t_dead_end:
                time.sleep(0.1)  # a fixed observation window
            t_dead = time.time()
            t_from = t_kill + LINK_TIMEOUT + MARGIN
            rec.check("dead", t_from, t_dead, False, ERROR, "link down",
                      min_states=int(KEEPALIVE_HZ / 3 * (t_dead - t_from)))
            if foreign is not None:
                os.set_blocking(foreign[0], False)
                try:
                    got = os.read(foreign[0], 65536)
                except BlockingIOError:
                    got = b""
                print(f"foreign process on {number}: received {len(got)} bytes")
                assert got == b"", "the bridge wrote to a pty that is not a Bi-Hap device"
            elif transport == "pty":
                print("foreign pty: the freed number was taken by another process; not checked")
        finally:
            if foreign is not None:
                for fd in foreign:
                    os.close(fd)

        # back after a restart (the pty link is replaced, the TCP port reused)
        _start_emulator(launch_node, transport, link, port, key_file)
        again = rec.wait_state(lambda m: m.connected, t_dead, 30.0)
        rec.wait_link(lambda s: _level(s) == OK and s.message.startswith("connected to"),
                      stamp_to_seconds(again.header.stamp), 10.0)
    finally:
        if stopped:
            emu.process.send_signal(signal.SIGCONT)


def test_a_clean_stop_logs_no_link_loss_and_no_traceback(launch_node, probe, tmp_path):
    from bihap_msgs.msg import DeviceState

    link = tmp_path / "bihap_device"
    emu, _ = _start_emulator(launch_node, "pty", link, 0, None)
    bridge = launch_node("bihap_device", "device_bridge", params={"url": str(link)})
    probe.wait_for_messages("/bihap/device/state", DeviceState, 1, 60.0, lambda m: m.connected)
    assert bridge.stop() == 0
    out = bridge.output()
    assert "device link up" in out
    for bad in ("link lost", "Traceback", "context is invalid", "ERROR"):
        assert bad not in out, out
    assert emu.stop() == 0
    assert not os.path.lexists(link)  # the emulator removed its link on SIGINT


def test_emulator_removes_a_stale_link_at_start_and_its_own_on_sigterm(launch_node, tmp_path):
    link = tmp_path / "bihap_device"
    os.symlink("/dev/pts/999999", link)  # left behind by a killed emulator
    emu, _ = _start_emulator(launch_node, "pty", link, 0, None)
    path = emu.wait_for_output(r"PTY (/dev/\S+)").group(1)
    assert os.readlink(link) == path
    emu.process.send_signal(signal.SIGTERM)
    assert emu.wait(30.0) == 0  # a hang bound
    emu.stopped = True
    assert not os.path.lexists(link) and "Traceback" not in emu.output()
