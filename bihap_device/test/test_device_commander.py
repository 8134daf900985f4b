"""SimpleFOC Commander: the emulated board answers like the library (labels, 3 decimals, echo,
the 20-character buffer, monitoring lines), the host's parser reads every reply and counts what
it cannot place, and the host-side torque -> velocity path and watchdog."""

import logging
import math

import pytest

from bihap_device import commander as cmd
from bihap_device.firmware import Firmware, FirmwareConfig, speed_target_step
from bihap_device.physics import MotorParams
from bihap_device.simplefoc_link import SimpleFocConfig, SimpleFocDriver


def _ask(board, *lines):
    board.receive(b"".join(cmd.command_line(x) for x in lines))
    board.tick()
    return board.read().decode().split("\r\n")[:-1]


def test_board_replies_like_the_library():
    b = cmd.SimpleFocBoard(cmd.BoardOptions(monitor_downsample=0))
    assert _ask(b, "M10") == ["Target: 10.000"]
    assert _ask(b, "M-2.5 5") == ["Target: -2.500"] and b.voltage_limit == 5.0  # target + voltage limit
    assert _ask(b, "MVP0.3", "MVI", "MVD0", "MVR500", "MVL4", "MVF0.02") == [
        "PID vel| P: 0.300", "PID vel| I: 20.000", "PID vel| D: 0.000", "PID vel| ramp: 500.000",
        "PID vel| limit: 4.000", "PID vel| Tf: 0.020"]
    assert _ask(b, "MLU6", "MLV", "MLC1.5") == ["Limits| volt: 6.000", "Limits| vel: 250.000", "Limits| curr: 1.500"]
    assert _ask(b, "MC1", "MT0", "ME0", "ME1") == ["Motion:vel", "Torque: volt", "Status: 0", "Status: 1"]
    assert _ask(b, "MMS0100010", "MMD10", "MMG5") == ["Monitor | 0100010", "Monitor | downsample: 10",
                                                      "Monitor | vel: 0.000"]
    assert _ask(b, "MX1", "MVQ") == ["unknown cmd err", "PID vel| err"]
    assert _ask(b, "X12") == []  # no callback for 'X': the library prints nothing
    # a 20-character line is thrown away by the library's 20-byte buffer
    b.receive(b"M" + b"1" * 19 + b"\n")
    b.tick()
    assert b.read() == b"" and b.target == -2.5
    with pytest.raises(ValueError, match="at most 19"):
        cmd.command_line("M" + "1" * 19)


def test_monitoring_lines_and_echo():
    b = cmd.SimpleFocBoard(cmd.BoardOptions(monitor_downsample=5, echo=True))
    out = b"".join((b.receive(cmd.command_line("M20")), b.tick(), b.read())[2] for _ in range(1))
    assert out.startswith(b"M20\nTarget: 20.000\r\n")  # echo first, then the reply
    for _ in range(20):
        b.tick()
    lines = b.read().decode().split("\r\n")[:-1]
    assert len(lines) == 4 and all(len(x.split("\t")) == 4 for x in lines)  # target, Vq, velocity, angle
    assert all(len(v.split(".")[1]) == 4 for v in lines[-1].split("\t"))  # monitor_decimals 4
    p = cmd.CommanderParser()
    p.expect_echo("M20")
    replies = p.feed(out + "\r\n".join(lines).encode() + b"\r\n")
    kinds = [r.kind for r in replies]
    assert kinds == ["echo", "target", "monitor", "monitor", "monitor", "monitor"]
    assert replies[1].number == 20.0 and replies[-1].values["target"] == 20.0
    assert set(replies[-1].values) == {"target", "voltage_q", "velocity", "angle"}


def test_unparsed_replies_are_logged_and_counted(caplog):
    p = cmd.CommanderParser(monitor_variables=cmd.MON_VOLT_Q | cmd.MON_VEL)
    with caplog.at_level(logging.WARNING, logger="bihap_device.commander"):
        replies = p.feed(b"1.0000\t2.0000\r\nTarget: 3.000\r\n%%garbage\r\n1.0\t2.0\t3.0\r\nMOT: Ready.\r\nMonitor | 1100010\r\n")
    assert [r.kind for r in replies] == ["monitor", "target", "unparsed", "unparsed", "info", "monitor_set"]
    assert p.stats.unparsed == 2 and p.stats.monitor == 1 and p.last_unparsed == "1.0\t2.0\t3.0"
    assert "%%garbage" in caplog.text
    assert p.monitor_variables == cmd.MON_TARGET | cmd.MON_VOLT_Q | cmd.MON_VEL  # follows MMS replies
    assert p.feed(b"x" * 300) == [] and p.stats.overlong == 1  # no end of line: cut, counted
    for junk in (bytes(range(256)), b"\r\n" * 5, b"\xff\xfe\n", b"Target: abc\n"):
        p.feed(junk)  # never raises


def test_board_velocity_mode_reaches_its_target():
    b = cmd.SimpleFocBoard(cmd.BoardOptions(monitor_downsample=0))
    b.receive(b"M50\n")
    b.advance_to(1.0)
    assert b.shaft_velocity == pytest.approx(50.0, abs=2.0)
    assert abs(b.voltage_q) <= b.voltage_limit


def test_host_torque_to_velocity_is_the_firmwares_path():
    """The host's speed target for a torque series is the firmware's own (one function)."""
    c = SimpleFocConfig(command_timeout=10.0)
    drv = SimpleFocDriver(c, clock=lambda: 0.0)
    fw = Firmware(FirmwareConfig())
    t = 0.0
    drv.tick(0.0)
    for k in range(1, 400):
        torque = 0.01 * math.sin(k / 20.0) + (0.02 if k > 300 else 0.0)
        drv._torque, drv._torque_time = torque, k * 0.005
        drv.tick(k * 0.005)
        # the firmware's speed target for the same step
        step = speed_target_step(fw.speed_target, torque, 0.005, inertia=MotorParams().inertia,
                                 torque_limit=0.05, speed_limit=120.0, washout_tau=0.5, washout_deadband=50.0)
        fw.speed_target = step.target
        t += 0.005
        assert drv.state.speed_target == pytest.approx(step.target, abs=1e-9)
    assert drv.state.speed_target < -50.0  # positive body torque: the wheel accelerates the other way


@pytest.mark.parametrize("stale_decel", [0.0, 200.0])
def test_host_watchdog_sends_the_zero_target_within_the_watchdog_time(stale_decel):
    """The ROS side goes quiet at full wheel speed: the target ramps to zero no harder than the
    torque limit (default) or ``stale_decel``, and ``M0`` is on the link within watchdog_time."""
    now = [0.0]
    c = SimpleFocConfig(command_timeout=0.5, stale_decel=stale_decel)
    drv = SimpleFocDriver(c, clock=lambda: now[0])
    sent = []
    drv.link.write = lambda data: sent.append((now[0], data)) or True
    drv.link._port = object()  # "connected" for the test: writes go to ``sent``
    drv.tick(0.0)
    k = 0
    while drv.state.speed_target < c.speed_limit:  # -0.04 N*m until the wheel target is at its limit
        k += 1
        now[0] = k * 0.005
        drv.set_torque(-0.04)
        drv.tick()
        assert k < 2000
    last_fresh = now[0]
    assert not drv.state.stale and drv.stats.stale == 0
    targets, torques = [], []
    while now[0] < last_fresh + 2.0:  # the feedback node went quiet
        k += 1
        now[0] = k * 0.005
        drv.tick()
        if drv.state.stale:
            targets.append(drv.state.speed_target)
            torques.append(drv.state.torque_command)
    assert drv.state.stale and drv.stats.stale == 1 and drv.stats.stale_since == last_fresh
    # the zero target, once, within the watchdog time, and re-sent while stale
    zero_at = drv.stats.zero_sent_at
    assert zero_at is not None and zero_at - last_fresh <= c.watchdog_time + 1e-9
    assert sent[-1][1] == b"M0\n" and min(t for t, d in sent if d == b"M0\n" and t > last_fresh) == zero_at
    assert c.watchdog_time == pytest.approx(0.5 + c.speed_limit / c.stop_decel + c.command_period)
    # a ramp, not a step: the hand feels at most J * stop_decel (the torque limit by default)
    assert targets[0] > 0.5 * c.speed_limit and targets[-1] == 0.0
    steps = [a - b for a, b in zip(targets, targets[1:])]
    assert min(steps) >= 0.0 and max(steps) <= c.stop_decel * 0.005 + 1e-9
    assert max(abs(t) for t in torques) <= c.inertia * c.stop_decel + 1e-12
    if stale_decel == 0.0:
        assert c.inertia * c.stop_decel == pytest.approx(c.torque_limit)
    drv.set_torque(0.0)  # fresh again
    now[0] += 0.005
    drv.tick()
    assert not drv.state.stale
    drv.link._port = None


def test_a_negative_stale_decel_is_refused():
    with pytest.raises(ValueError, match="stale_decel"):
        SimpleFocConfig(stale_decel=-1.0).validate()
