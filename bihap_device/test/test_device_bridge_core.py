"""Bridge core against the emulator over a real pty / TCP socket / loop://, in real time."""

import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from bihap_device import protocol as p
from bihap_device.bridge_core import BridgeConfig, BridgeCore
from bihap_device.emulator import DeviceEmulator
from bihap_device.emulator_server import EmulatorServer, PtyTransport, TcpTransport
from bihap_device.link import wait_for

PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Device:
    """An emulator served on a pty symlink, in a background thread."""

    def __init__(self, link: str, seed: int = 0):
        self.emu = DeviceEmulator(seed=seed)
        self.transport = PtyTransport(link)
        self.server = EmulatorServer(self.emu, self.transport)
        self.server.start()

    def close(self):
        self.server.stop()
        self.transport.close()


class Recorder:
    def __init__(self):
        self.imu, self.torque, self.links = [], [], []
        self.lock = threading.Lock()

    def on_imu(self, est, sample, t):
        with self.lock:
            self.imu.append((t, est))

    def on_torque(self, sample, t):
        with self.lock:
            self.torque.append((t, sample.torque_z))

    def on_link(self, up, reason):
        self.links.append((time.monotonic(), up, reason))


def _core(url, rec, **kw):
    cfg = BridgeConfig(url=url, **kw)
    return BridgeCore(cfg, on_imu=rec.on_imu, on_torque=rec.on_torque, on_link=rec.on_link)


@pytest.fixture
def link_path(tmp_path):
    return str(tmp_path / "bihap_device")


def test_imu_at_200hz_and_commanded_torque_on_the_sensor(link_path):
    dev = Device(link_path)
    rec = Recorder()
    core = _core(link_path, rec)
    core.start()
    try:
        assert wait_for(lambda: len(rec.imu) >= 300, 5.0)
        t = np.array([x[0] for x in rec.imu])
        rate = (len(t) - 1) / (t[-1] - t[0])
        print(f"IMU: {rate:.1f} Hz of mapped stamps, {core.snapshot()['frames_lost']} frames lost")
        assert float(np.median(np.diff(t))) == pytest.approx(0.005, rel=0.02)
        # the device's 5 ms spacing survives the mapping onto the host clock (a busy machine may
        # cost samples, skipped to stay real time, but never jitters the stamps)
        assert np.mean(np.abs(np.diff(t) - 0.005) < 0.001) > 0.9
        # the first test of a cold CI run can stall the process past the device's 200 ms
        # watchdog before the link settles; keep-alive is judged from here on
        trips0 = dev.emu.firmware.watchdog_trips
        assert core.set_command(0.012)

        def settled():
            with rec.lock:
                recent = [v for _, v in rec.torque[-60:]]
            return dev.emu.firmware.torque_command == pytest.approx(0.012) and \
                len(recent) == 60 and abs(np.mean(recent) - 0.012) < 0.002
        assert wait_for(settled, 2.0)
        snap = core.snapshot()
        assert snap["connected"] and snap["frames_corrupt"] == 0 and snap["commands_sent"] >= 1
        assert dev.emu.firmware.watchdog_trips == trips0  # keep-alive works
        # measured from Ping/Pong over the pty: positive and far below the link timeout (0.5 s);
        # its size on a loaded machine is scheduling, so this bounds plausibility, not speed
        assert 0.0 < snap["rtt_s"] < 0.4
    finally:
        core.stop()
        dev.close()


def test_link_loss_zeroes_the_command_and_reconnects_to_a_restarted_device(link_path):
    dev = Device(link_path)
    rec = Recorder()
    core = _core(link_path, rec)
    core.start()
    try:
        assert wait_for(lambda: core.connected and len(rec.imu) > 10, 5.0)
        core.set_command(0.01)
        dev.close()  # device gone
        assert wait_for(lambda: not core.connected, 1.0)
        assert core.last_command.torque == 0.0 and core.stats.link_losses == 1
        time.sleep(0.3)  # the bridge retries with backoff meanwhile
        dev = Device(link_path, seed=1)  # a restarted device: a new pty behind the same link
        assert wait_for(lambda: core.connected, 5.0)  # backoff capped at 1 s, plus the handshake
        n = len(rec.imu)
        assert wait_for(lambda: len(rec.imu) > n + 20, 2.0)
        assert dev.emu.firmware.commands_received >= 1  # config + zero command on reconnect
        assert dev.emu.firmware.torque_command == 0.0  # the stale 0.01 N*m is not resumed
        assert core.snapshot()["reconnects"] >= 1
    finally:
        core.stop()
        dev.close()


def test_silent_device_counts_as_link_loss_and_reopening_the_port_does_not_bring_it_back(link_path):
    dev = Device(link_path)
    rec = Recorder()
    core = _core(link_path, rec, link_timeout=0.2, handshake_timeout=0.2)
    core.start()
    try:
        assert wait_for(lambda: core.connected and len(rec.imu) > 5, 5.0)
        dev.server.stop()  # pty stays open, nothing arrives any more
        assert wait_for(lambda: core.stats.silent_losses >= 1, 2.0)
        assert wait_for(lambda: any(up is False for _, up, _r in rec.links), 1.0)
        assert "device silent" in [r for _, up, r in rec.links if not up][0]
        opens = core.link.stats.connects
        # the port reopens again and again (the pty is there) but nobody answers: down throughout
        deadline = time.monotonic() + 10.0
        while core.link.stats.connects < opens + 3 and time.monotonic() < deadline:
            assert not core.connected
            time.sleep(0.01)
        assert core.link.stats.connects >= opens + 3 and not core.connected
        state, detail, cause, down_for = core.link_report()
        assert state != "up" and "device silent" in cause and down_for > 0.4
        assert [up for _, up, _r in rec.links] == [True, False]
        dev.server = EmulatorServer(dev.emu, dev.transport)
        dev.server.start()  # the device talks again: a new handshake, and the reason clears
        assert wait_for(lambda: core.connected, 5.0)
        assert core.link_report()[2] == "" and core.stats.handshakes == 2
    finally:
        core.stop()
        dev.close()


def test_a_device_that_lost_the_session_is_noticed_at_once_and_rejoined(link_path):
    dev = Device(link_path)
    rec = Recorder()
    core = _core(link_path, rec, link_timeout=5.0)  # long: silence is not what tells here
    core.start()
    try:
        assert wait_for(lambda: core.connected and len(rec.imu) > 5, 5.0)
        dev.server.stop()  # the device reboots its link layer: no session any more, it announces again
        dev.server = EmulatorServer(dev.emu, dev.transport)
        dev.server.start()
        assert wait_for(lambda: core.stats.handshakes == 2 and core.connected, 5.0)
        assert [up for _, up, _r in rec.links] == [True, False, True]
        assert "dropped our session" in [r for _, up, r in rec.links if not up][0]
        core.set_command(0.01)
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.01), 2.0)
    finally:
        core.stop()
        dev.close()


def test_a_pty_that_is_not_a_device_is_opened_but_never_written_to(link_path):
    master, slave = os.openpty()  # some other program's pty behind the path (no emulator lock)
    os.symlink(os.ttyname(slave), link_path)
    core = _core(link_path, Recorder(), handshake_timeout=0.2)
    core.start()
    try:
        assert wait_for(lambda: core.link.stats.connects >= 3, 10.0)  # opened, listened, reopened
        os.set_blocking(master, False)
        try:
            got = os.read(master, 4096)
        except BlockingIOError:
            got = b""
        assert got == b"" and core.link.stats.bytes_tx == 0 and not core.connected
    finally:
        core.stop()
        os.close(master)
        os.close(slave)


def test_a_dead_emulators_link_is_not_opened(link_path):
    env = dict(os.environ, PYTHONPATH=PKG_ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "bihap_device.device_emulator", "--transport", "pty",
                             "--pty-link", link_path], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().startswith("PTY ")
        core = _core(link_path, Recorder())
        core.start()
        try:
            assert wait_for(lambda: core.connected, 10.0)
            proc.send_signal(signal.SIGKILL)  # no handler runs: the link (and its lock file) stay
            proc.wait()
            assert os.path.islink(link_path)
            assert wait_for(lambda: "stale pty link" in core.link_report()[1], 5.0)
            opens = core.link.stats.connects
            time.sleep(0.3)  # a few reconnect attempts' worth
            assert core.link.stats.connects == opens and not core.connected
        finally:
            core.stop()
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()


def test_bad_commands_are_rejected_and_never_sent(link_path):
    dev = Device(link_path)
    core = _core(link_path, Recorder(), torque_limit=0.02)
    core.start()
    try:
        assert wait_for(lambda: core.connected, 5.0)
        assert not core.set_command(float("nan"))
        assert not core.set_command(0.01, float("inf"), 100.0)
        assert core.stats.commands_rejected == 2 and core.last_command.torque == 0.0  # the zero keeps going
        core.set_command(1.0)  # clamped to the host limit
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.02), 1.0)
        assert dev.emu.firmware.rx_rejected == 0
    finally:
        core.stop()
        dev.close()


def test_a_slewed_reversal_finishes_at_its_slew_time_not_at_the_next_supervisor_period(link_path):
    """A reversal under the host slew limit is sent in steps; the last step goes out when the slew
    is due (0.06 N*m at 0.6 N*m/s: 100 ms), not on the supervisor's next period (here 0.5 s,
    so a supervisor that only stepped on its period would finish at a uniform 0..0.5 s)."""
    dev = Device(link_path)
    core = _core(link_path, Recorder(), torque_rate_limit=0.6, supervisor_rate=0.5, command_timeout=10.0)
    sent: list[tuple[float, float]] = []
    send = core._send

    def recording_send(msg):
        if isinstance(msg, p.TorqueCommand):
            sent.append((time.monotonic(), msg.torque))
        return send(msg)

    core._send = recording_send
    core.start()
    try:
        assert wait_for(lambda: core.connected, 5.0)
        torque = 0.03
        core.set_command(torque)
        assert wait_for(lambda: core.last_command.torque == 0.03, 2.0)
        finish = []
        for _ in range(5):
            t0 = time.monotonic()  # (before the limiter's clock starts: a stall here only lengthens f)
            core.set_command(torque)  # the limiter's clock starts now: the reversal is a slew
            torque = -torque
            core.set_command(torque)
            assert wait_for(lambda want=torque: core.last_command.torque == want, 2.0)
            finish.append(next(t for t, tau in sent if t >= t0 and tau == torque) - t0)
        print("reversal finished after", [round(f, 3) for f in finish], "s")
        # 0.06 N*m at 0.6 N*m/s is 0.1 s; a jump would finish at once, a supervisor-paced slew
        # only at its next period (2 s): 0.4 s leaves a late-waking thread its margin
        assert all(0.08 <= f <= 0.4 for f in finish), finish
    finally:
        core.stop()
        dev.close()


def test_stale_feedback_command_is_replaced_by_zero(link_path):
    dev = Device(link_path)
    core = _core(link_path, Recorder(), command_timeout=0.3)
    core.start()
    try:
        assert wait_for(lambda: core.connected, 5.0)
        trips0 = dev.emu.firmware.watchdog_trips  # (a cold start's stall may trip it while connecting)
        core.set_command(0.01)
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.01), 2.0)
        assert wait_for(lambda: dev.emu.firmware.torque_command == 0.0, 2.0)
        assert dev.emu.firmware.watchdog_trips == trips0  # zeroed by the bridge, the link stayed fed
    finally:
        core.stop()
        dev.close()


def test_killed_bridge_process_zeroes_the_device_torque_within_200ms(link_path):
    dev = Device(link_path)
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {PKG_ROOT!r})
        from bihap_device import protocol as p
        from bihap_device.bridge_core import BridgeConfig, BridgeCore
        core = BridgeCore(BridgeConfig(url={link_path!r}))
        core.start()
        while not core.connected:
            time.sleep(0.01)
        core.set_command(0.01)
        print("READY", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.01), 2.0)
        trips0 = dev.emu.firmware.watchdog_trips  # (a cold start's stall may trip it while connecting)
        time.sleep(0.3)  # pings keep it fed meanwhile
        assert dev.emu.firmware.watchdog_trips == trips0
        kill_time = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        assert wait_for(lambda: dev.emu.firmware.torque_command == 0.0, 1.0)
        assert dev.emu.firmware.watchdog_trips == trips0 + 1
        zeroed = dev.server.device_to_monotonic(dev.emu.firmware.watchdog_trip_time) - kill_time
        fw = dev.emu.firmware
        assert 0.2 <= fw.watchdog_trip_time - fw.last_host_time <= 0.2 + 0.0015  # 200 ms after the last frame, 1 ms ticks
        # that frame was sent before the kill and read by the pump (this process's thread) a few ms
        # later; 150 ms of slack for a pump thread that a loaded machine wakes late (0.224 s seen
        # beside a lockstep experiment); the exact 200 ms is the device-time bound above
        assert 0.0 < zeroed <= 0.2 + 0.15
    finally:
        proc.kill()
        proc.wait()
        dev.close()


def test_tcp_transport_with_nagle_off():
    emu = DeviceEmulator(seed=0)
    transport = TcpTransport("127.0.0.1", 0)
    server = EmulatorServer(emu, transport)
    server.start()
    rec = Recorder()
    core = _core(f"socket://127.0.0.1:{transport.port}", rec)
    core.start()
    try:
        assert wait_for(lambda: len(rec.imu) > 20, 5.0)
        sock = core.link._port._socket
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        core.set_command(0.005)
        assert wait_for(lambda: emu.firmware.torque_command == pytest.approx(0.005), 1.0)
    finally:
        core.stop()
        server.stop()
        transport.close()


def test_a_port_without_a_device_is_never_written_to():
    rec = Recorder()
    core = _core("loop://", rec, handshake_timeout=0.2)  # loop:// would echo anything sent
    core.start()
    try:
        assert wait_for(lambda: core.link.stats.connects >= 3, 5.0)  # opened, nobody announced, reopened
        assert core.set_command(0.01)  # accepted, but there is no session to send it on
        assert core.link.stats.bytes_tx == 0 and core.decoder.stats.frames == 0
        assert not core.connected and not rec.imu and not rec.links
        assert core.stats.commands_sent == 0 and core.stats.writes_refused >= 1
        assert "no Bi-Hap device announced itself" in core.link_report()[2]
    finally:
        core.stop()


def test_unreachable_device_backs_off_without_raising(tmp_path):
    core = _core(str(tmp_path / "nothing_here"), Recorder(), backoff_initial=0.01, backoff_max=0.08)
    core.start()
    try:
        assert wait_for(lambda: core.link.stats.open_failures >= 4, 2.0)
        assert not core.connected and not core.set_command(float("nan"))
        assert core.set_command(0.01)  # accepted, not deliverable: nothing raises
    finally:
        core.stop()


def test_a_reader_that_fell_behind_skips_to_the_newest_data():
    from bihap_device.link import SerialLink, _waiting

    server = socket.create_server(("127.0.0.1", 0))
    got, skipped = [], []
    starved = threading.Event()  # the reader's process gets no CPU until this is set

    def on_bytes(data):
        got.append(data)
        starved.wait(5.0)

    link = SerialLink(f"socket://127.0.0.1:{server.getsockname()[1]}", on_bytes=on_bytes,
                      on_skip=skipped.append, max_backlog=8192, keep_backlog=1024)
    link.start()
    peer, _ = server.accept()
    try:
        assert wait_for(lambda: link.connected, 5.0)  # opened (and its stale input flushed)
        peer.sendall(b"first")
        assert wait_for(lambda: got, 2.0)  # the reader is now stuck in its callback
        stream = bytes(range(256)) * 80  # 20480 bytes queue up meanwhile: ~0.7 s of device telemetry
        peer.sendall(stream)
        assert wait_for(lambda: link._port is not None and _waiting(link._port) == len(stream), 2.0)
        starved.set()
        assert wait_for(lambda: sum(map(len, got)) - 5 + sum(skipped) == len(stream), 2.0)
        assert skipped == [len(stream) - 1024] and link.stats.skips == 1
        assert b"".join(got[1:]) == stream[-1024:]  # the newest bytes, in order
    finally:
        starved.set()
        link.stop()
        peer.close()
        server.close()


def test_config_validation():
    with pytest.raises(ValueError):
        BridgeConfig(keepalive_period=0.3).validate()
    with pytest.raises(ValueError):
        BridgeConfig(backoff_initial=2.0, backoff_max=1.0).validate()
    with pytest.raises(ValueError):
        BridgeConfig(url="").validate()


def test_the_command_is_restored_after_a_watchdog_trip(link_path):
    dev = Device(link_path)
    core = _core(link_path, Recorder(), command_timeout=60.0)
    core.start()
    try:
        assert wait_for(lambda: core.connected, 5.0)
        core.set_command(0.01)
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.01), 2.0)
        # the host stalls for 300 ms (its threads get no CPU): the device's watchdog zeroes the torque
        with core._lock:
            assert wait_for(lambda: dev.emu.firmware.watchdog_trips == 1, 2.0)
            assert dev.emu.firmware.torque_command == 0.0
        # the host runs again: the unchanged command is re-sent within a keep-alive period
        assert wait_for(lambda: dev.emu.firmware.torque_command == pytest.approx(0.01), 1.0)
    finally:
        core.stop()
        dev.close()


def test_an_unread_torque_stream_is_counted_not_decoded_and_decoded_again_once_read(link_path):
    """torque_wanted False: no on_torque calls, the samples still counted (diagnostics' rate)
    and the link kept alive; True again: samples flow at once."""
    dev = Device(link_path)
    rec = Recorder()
    wanted = threading.Event()
    cfg = BridgeConfig(url=link_path)
    core = BridgeCore(cfg, on_imu=rec.on_imu, on_torque=rec.on_torque, on_link=rec.on_link,
                      torque_wanted=wanted.is_set)
    core.start()
    try:
        assert wait_for(lambda: len(rec.imu) >= 200, 5.0)  # ~1 s of a connected device
        assert rec.torque == []
        snap = core.snapshot()
        assert snap["connected"] and snap["torque_samples"] >= 200  # 500 Hz, counted though skipped
        # the same frames, counted by the decoder and by the core (read while the link thread runs: a burst apart)
        assert abs(core.decoder.stats.skipped - snap["torque_samples"]) <= 20
        assert snap["frames_corrupt"] == 0  # (the sequence across skipped frames: test_device_protocol)
        wanted.set()
        assert wait_for(lambda: len(rec.torque) >= 100, 5.0)
        assert [link[1] for link in rec.links] == [True]  # never dropped
    finally:
        core.stop()
        dev.close()


def test_a_write_goes_to_the_ports_descriptor_and_falls_back_to_pyserial_when_it_is_full():
    """SerialLink._write: one os.write on the port's descriptor when it takes the frame; when the
    descriptor's buffer is full (non-blocking, as pyserial opens it) the frame goes through
    pyserial's write, which waits for room, so nothing is lost either way."""
    from bihap_device.link import SerialLink  # noqa: PLC0415 - beside the other link test's import

    class Port:
        def __init__(self) -> None:
            self.written: list[bytes] = []

        def write(self, data: bytes) -> int:
            self.written.append(bytes(data))
            return len(data)

    r, w = os.pipe()
    try:
        os.set_blocking(w, False)
        link = SerialLink("loop://", on_bytes=lambda _data: None)
        port = Port()
        link._write_fd = w
        link._write(port, b"frame-1\x00")
        assert os.read(r, 100) == b"frame-1\x00" and port.written == []
        while True:  # fill the pipe
            try:
                os.write(w, b"x" * 4096)
            except BlockingIOError:
                break
        link._write(port, b"frame-2\x00")
        assert port.written == [b"frame-2\x00"]
        link._write_fd = None  # a socket or loop:// port: pyserial only
        link._write(port, b"frame-3\x00")
        assert port.written == [b"frame-2\x00", b"frame-3\x00"]
    finally:
        os.close(r)
        os.close(w)
