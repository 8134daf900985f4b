"""Who may command the device: handshake, device identity, HMAC-SHA256 sessions, replay, a second
TCP client, keys on disk, the firmware's hard limits (no ROS; real sockets where it matters)."""

import dataclasses
import os
import socket
import time

import pytest

from bihap_device import protocol as p
from bihap_device.bridge_core import BridgeConfig, BridgeCore
from bihap_device.emulator import DeviceEmulator, EmulatorOptions
from bihap_device.emulator_server import EmulatorServer, TcpTransport
from bihap_device.firmware import HARD_LIMITS, Firmware, FirmwareConfig, HardLimits, f32
from bihap_device.link import wait_for
from bihap_device.session import DeviceSessions, HostHandshake, KeyFileError, Session, load_key

KEY = bytes(range(32))
WRONG = bytes(range(1, 33))


class Mem:
    """DeviceSessions with its outputs and deliveries recorded (no transport)."""

    def __init__(self, key=None, device_id="cube-01", **kw):
        self.delivered, self.ended, self.refused = [], 0, 0
        self.dev = DeviceSessions(device_id, key, deliver=self.delivered.append,
                                  on_refused=self._refused, on_session_end=self._ended, **kw)

    def _refused(self):
        self.refused += 1

    def _ended(self):
        self.ended += 1

    def send(self, peer, msg, now=0.0, **kw):
        self.dev.receive(peer, p.encode(msg, **kw), now)
        return [p.decode_frame(p.encode(m)) for m in self.dev.take_output(peer)]

    def handshake(self, peer, host: HostHandshake, now=0.0) -> Session:
        out = self.send(peer, host.hello(), now)
        while True:
            step = None
            for m in out:
                step = host.on_message(m) or step
            assert step is not None and not step.error, step
            if step.session is not None:
                return step.session
            out = self.send(peer, step.send, now)


def test_keyless_session_first_come_first_served_and_ends_on_silence():
    m = Mem(session_timeout=1.0)
    m.dev.open(1, 0.0)
    assert [type(x) for x in m.dev.take_output(1)] == [p.Announce]
    m.dev.open(2, 0.0)
    m.dev.take_output(2)
    session = m.handshake(1, HostHandshake("cube-01"), now=0.1)
    assert not session.authenticated and m.dev.active == 1
    m.send(1, p.TorqueCommand(torque=0.01), 0.2)
    assert [type(x) for x in m.delivered] == [p.TorqueCommand]
    # peer 2 can neither command nor start a session while peer 1 is alive
    m.send(2, p.TorqueCommand(torque=0.2), 0.3)
    out = m.send(2, HostHandshake().hello(), 0.3)
    assert [(type(x), x.ok, x.reason) for x in out] == [(p.AuthResult, 0, 3)]  # busy
    assert m.dev.active == 1 and len(m.delivered) == 1 and m.dev.stats.rx_unauthenticated == 1
    assert m.dev.take_hangups() == [2] and m.refused == 2
    m.dev.poll(1.3)  # peer 1 silent for more than session_timeout: its session ends
    assert m.dev.active is None and m.ended == 1 and m.dev.stats.session_timeouts == 1


def test_keyed_session_macs_every_command_and_rejects_replays_and_forgeries():
    m = Mem(KEY)
    m.dev.open(1, 0.0)
    session = m.handshake(1, HostHandshake("cube-01", KEY))
    assert session.authenticated and m.dev.session.key == session.key
    frame = session.seal(p.TorqueCommand(torque=0.01))
    m.dev.receive(1, frame, 0.1)
    assert len(m.delivered) == 1
    m.dev.receive(1, frame, 0.2)  # the same frame again: a replay
    m.dev.receive(1, p.encode(p.TorqueCommand(torque=0.2)), 0.2)  # no MAC
    forged = p.encode(p.TorqueCommand(torque=0.2), mac_key=WRONG, counter=99)
    m.dev.receive(1, forged, 0.2)
    assert len(m.delivered) == 1
    st = m.dev.stats
    assert (st.replays, st.bad_mac, st.rx_unauthenticated) == (1, 1, 3)
    # a new handshake gives a new session key: frames of the old session do not verify
    m.handshake(1, HostHandshake("cube-01", KEY))
    m.dev.receive(1, session.seal(p.TorqueCommand(torque=0.2)), 0.3)
    assert len(m.delivered) == 1 and m.dev.stats.bad_mac == 2


def test_a_wrong_key_is_refused_on_both_ends_and_counted():
    m = Mem(KEY)
    m.dev.open(1, 0.0)
    m.dev.open(2, 0.0)
    host = HostHandshake("cube-01", WRONG)
    ack = [x for x in m.send(1, host.hello()) if isinstance(x, p.HelloAck)][0]
    assert "failed to prove the key" in host.on_message(ack).error  # the host refuses the device
    # an attacker that answers the challenge with the wrong key
    attacker = HostHandshake("", KEY)  # computes a proof with KEY, then we corrupt it
    ack = [x for x in m.send(2, attacker.hello()) if isinstance(x, p.HelloAck)][0]
    auth = attacker.on_message(ack).send
    out = m.send(2, dataclasses.replace(auth, proof=bytes(16)))
    assert [(type(x), x.ok, x.reason) for x in out if isinstance(x, p.AuthResult)] == [(p.AuthResult, 0, 1)]
    assert m.dev.stats.auth_failures == 1 and 2 in m.dev.take_hangups() and m.dev.active is None
    out = m.send(2, auth)  # the right proof, but the challenge was used up by the failed try
    assert [x.reason for x in out if isinstance(x, p.AuthResult)] == [2]
    assert m.dev.active is None and m.dev.stats.auth_failures == 2


def test_device_identity_and_downgrades_are_checked():
    m = Mem(None)
    m.dev.open(1, 0.0)
    out = m.send(1, HostHandshake("cube-02").hello())
    assert [(x.ok, x.reason) for x in out if isinstance(x, p.AuthResult)] == [(0, 4)]  # wrong device id
    host = HostHandshake("", KEY)  # a host with a key meets a keyless device: refused, not downgraded
    ack = [x for x in m.send(1, host.hello()) if isinstance(x, p.HelloAck)][0]
    assert "does not authenticate" in host.on_message(ack).error
    keyed = Mem(KEY)
    keyed.dev.open(1, 0.0)
    host = HostHandshake("")
    ack = [x for x in keyed.send(1, host.hello()) if isinstance(x, p.HelloAck)][0]
    assert "requires a key" in host.on_message(ack).error
    host = HostHandshake("cube-09", KEY)  # the host checks the id the device answers with, too
    ack = p.HelloAck(host_nonce=host.hello().host_nonce, device_id=p.encode_device_id("cube-01"))
    assert "wrong device" in host.on_message(ack).error


# ------------------------------------------------------------------------------ over TCP


class Client:
    """A raw TCP client of the emulated device (what another process on the host could do)."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.sock.settimeout(0.05)
        self.dec = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
        self.got: list[p.Message] = []
        self.closed = False

    def pump(self):
        try:
            data = self.sock.recv(65536)
        except socket.timeout:
            return
        except OSError:
            data = b""
        if not data:
            self.closed = True
            return
        self.got += self.dec.feed(data)

    def wait(self, pred, timeout=5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            self.pump()
        return pred()

    def of(self, cls):
        return [m for m in self.got if isinstance(m, cls)]

    def send(self, msg, **kw):
        self.sock.sendall(p.encode(msg, **kw))

    def close(self):
        self.sock.close()


@pytest.fixture
def tcp_device():
    made = []

    def make(key=KEY, device_id="cube-01", **options):
        emu = DeviceEmulator(EmulatorOptions(**options), seed=0)
        transport = TcpTransport("127.0.0.1", 0)
        server = EmulatorServer(emu, transport, key=key, device_id=device_id)
        server.start()
        made.append(server)
        return emu, server, f"socket://127.0.0.1:{transport.port}"
    yield make
    for server in made:
        server.stop()
        server.transport.close()


def test_second_tcp_client_can_neither_evict_the_bridge_nor_move_the_wheel(tcp_device):
    emu, server, url = tcp_device()
    core = BridgeCore(BridgeConfig(url=url, key=KEY, device_id="cube-01", command_timeout=60.0))
    core.start()
    try:
        assert wait_for(lambda: core.connected, 10.0)
        assert core.snapshot()["authenticated"] and core.set_command(0.01)  # held throughout
        assert wait_for(lambda: emu.firmware.torque_command == pytest.approx(0.01), 2.0)
        config_before = emu.firmware.config
        intruder = Client(server.transport.port)
        try:
            assert intruder.wait(lambda: intruder.of(p.Announce))  # it is told who is there, nothing more
            intruder.send(p.TorqueCommand(torque=0.2))
            intruder.send(dataclasses.replace(FirmwareConfig(torque_limit=0.2, vel_p=1.0).to_message()))
            intruder.send(p.TorqueCommand(torque=0.2), mac_key=WRONG, counter=1)
            assert wait_for(lambda: server.sessions.stats.rx_unauthenticated >= 3, 2.0)
            # without the key it cannot finish a handshake: the device hangs up and counts it
            intruder.send(p.Hello(host_nonce=os.urandom(16)))
            assert intruder.wait(lambda: intruder.of(p.HelloAck))
            ack = intruder.of(p.HelloAck)[-1]
            intruder.send(p.Auth(challenge=ack.challenge, proof=os.urandom(16)))
            assert intruder.wait(lambda: intruder.closed)
            assert [(r.ok, r.reason) for r in intruder.of(p.AuthResult)] == [(0, 1)]
            assert not intruder.of(p.ImuSample) and not intruder.of(p.MotorState)  # no telemetry either
        finally:
            intruder.close()
        assert server.sessions.stats.auth_failures == 1 and server.sessions.stats.takeovers == 0
        time.sleep(0.3)  # the bridge keeps commanding throughout
        assert core.connected and core.stats.link_losses == 0 and core.stats.handshakes == 1
        assert emu.firmware.torque_command == pytest.approx(0.01) and emu.firmware.config == config_before
        assert wait_for(lambda: core.snapshot()["device_auth_failures"] == 1, 2.0)  # reported to the host
        assert core.snapshot()["device_rx_unauthenticated"] >= 3
    finally:
        core.stop()


def test_keyless_tcp_device_keeps_its_first_host(tcp_device):
    emu, server, url = tcp_device(key=None)
    core = BridgeCore(BridgeConfig(url=url, command_timeout=60.0))  # the one command holds throughout
    core.start()
    try:
        assert wait_for(lambda: core.connected, 10.0)
        core.set_command(0.01)
        intruder = Client(server.transport.port)
        try:
            assert intruder.wait(lambda: intruder.of(p.Announce))
            intruder.send(p.Hello(host_nonce=os.urandom(16)))
            assert intruder.wait(lambda: intruder.closed)
            assert [(r.ok, r.reason) for r in intruder.of(p.AuthResult)] == [(0, 3)]  # busy
        finally:
            intruder.close()
        assert core.connected and core.stats.link_losses == 0
        # the first host still commands the wheel (wait for the command's frame to act)
        assert wait_for(lambda: emu.firmware.torque_command == pytest.approx(0.01), 5.0)
    finally:
        core.stop()


@pytest.mark.parametrize("host, device, reason", [
    (dict(key=WRONG), dict(), "failed to prove the key"),
    (dict(key=KEY, device_id="cube-02"), dict(), "wrong device id"),
    (dict(key=None), dict(), "requires a key"),
    (dict(key=KEY), dict(key=None), "does not authenticate"),
])
def test_bridge_refuses_the_wrong_device_or_key_and_sends_it_no_command(tcp_device, host, device, reason):
    emu, server, url = tcp_device(**device)
    core = BridgeCore(BridgeConfig(url=url, handshake_timeout=0.5, **host))
    core.start()
    try:
        assert wait_for(lambda: core.stats.handshake_failures >= 2, 10.0)
        assert core.set_command(0.01) and not core.connected
        assert reason in core.link_report()[2]
        assert emu.firmware.commands_received == 0 and emu.firmware.torque_request == 0.0
        assert core.stats.commands_sent == 0 and core.stats.writes_refused >= 1
    finally:
        core.stop()


# ------------------------------------------------------------------------------ hard limits


def _config_result(emu):
    return [m for m in emu.pop_messages() if isinstance(m, p.ConfigResult)][-1]


@pytest.mark.parametrize("field, value", [
    ("torque_limit", 0.3), ("vel_p", 1e9), ("speed_limit", 251.0), ("voltage_limit", 12.5),
    ("vel_i", float("inf")), ("output_ramp", 3e39), ("lpf_tf", 0.0),
])
def test_config_beyond_the_hard_limits_is_refused_whole_and_counted(field, value):
    emu = DeviceEmulator(seed=0)
    before = emu.firmware.config
    emu.handle(dataclasses.replace(FirmwareConfig(torque_limit=0.01).to_message(), **{field: value}, seq=5))
    res = _config_result(emu)
    assert (res.ok, res.field_name, res.config_seq) == (0, field, 5)
    assert emu.firmware.config == before  # nothing applied, not even the lower torque limit
    assert emu.firmware.config_rejected == 1 and emu.firmware.rx_rejected == 1
    with pytest.raises(ValueError, match=field):  # the host's check is the same function
        FirmwareConfig(**{field: value}).validate()


def test_limits_at_the_hard_maxima_are_accepted_in_float32():
    assert f32(0.2) > 0.2  # why a float64 comparison on the device would refuse 0.2
    emu = DeviceEmulator(seed=0)
    emu.receive(p.encode(FirmwareConfig(torque_limit=0.2, speed_limit=250.0, vel_p=2.0).to_message()))  # wire: f32
    assert _config_result(emu).ok == 1 and emu.firmware.config.torque_limit == f32(0.2)
    FirmwareConfig(torque_limit=0.2).validate()
    assert HARD_LIMITS.maximum["torque_limit"] == f32(0.2)


def test_bridge_device_torque_limit_of_0_2_reaches_the_device(tcp_device):
    emu, server, url = tcp_device()
    core = BridgeCore(BridgeConfig(url=url, key=KEY, device_config=FirmwareConfig(torque_limit=0.2)))
    core.start()
    try:
        assert wait_for(lambda: emu.firmware.config.torque_limit == f32(0.2), 10.0)
        assert wait_for(lambda: core.status is not None, 2.0) and core.config_error == ""
    finally:
        core.stop()


def test_a_config_the_device_refuses_is_reported_by_the_bridge(tcp_device):
    strict = HardLimits(maximum={**HARD_LIMITS.maximum, "torque_limit": f32(0.1)})  # an older, weaker device
    emu, server, url = tcp_device(limits=strict)
    core = BridgeCore(BridgeConfig(url=url, key=KEY, device_config=FirmwareConfig(torque_limit=0.15)))
    core.start()
    try:
        assert wait_for(lambda: core.config_error != "", 10.0)
        assert "torque_limit = 0.15" in core.config_error and "hard limit" in core.config_error
        assert emu.firmware.config.torque_limit == pytest.approx(0.05) and core.stats.config_rejected >= 1
    finally:
        core.stop()


def test_firmware_limits_cannot_be_raised_by_the_running_config():
    fw = Firmware()
    with pytest.raises(ValueError, match="hard limit"):
        fw.apply_config(FirmwareConfig(torque_limit=0.5))
    assert fw.config.torque_limit == pytest.approx(0.05)


# ------------------------------------------------------------------------------ key files


def test_key_files_hex_or_raw_owner_only(tmp_path):
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex() + "\n")
    hexfile.chmod(0o600)
    assert load_key(str(hexfile)) == KEY
    raw = tmp_path / "raw.key"
    raw.write_bytes(b"\xff" * 20)
    raw.chmod(0o400)
    assert load_key(str(raw)) == b"\xff" * 20
    hexfile.chmod(0o644)
    with pytest.raises(KeyFileError, match="chmod 600"):
        load_key(str(hexfile))
    short = tmp_path / "short.key"
    short.write_text("abcd")
    short.chmod(0o600)
    with pytest.raises(KeyFileError, match="needs >= 16"):
        load_key(str(short))
    with pytest.raises(KeyFileError, match="No such file"):
        load_key(str(tmp_path / "missing.key"))


def test_readme_test_vectors():
    """The worked handshake in bihap_device/PROTOCOL.md (the firmware authors' contract) is what the code does."""
    from cobs import cobs

    from bihap_device.session import device_proof, host_proof, session_key

    readme = open(os.path.join(os.path.dirname(__file__), "..", "PROTOCOL.md"), encoding="utf-8").read()
    host_nonce, challenge, did = bytes(range(16)), bytes(range(16, 32)), p.encode_device_id("cube-01")
    ping = p.encode(p.Ping(seq=1, stamp_us=1000, nonce=0x01020304))
    skey = session_key(KEY, host_nonce, challenge, did)
    command = p.encode(p.TorqueCommand(seq=2, stamp_us=2000, torque=0.01), mac_key=skey, counter=1)
    for value in (cobs.decode(ping[:-1]), ping, device_proof(KEY, host_nonce, challenge, did),
                  host_proof(KEY, challenge, host_nonce, did), skey, cobs.decode(command[:-1])):
        assert f"`{value.hex()}`" in readme
