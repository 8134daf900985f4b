"""The lockstep pump sleeps while the device's time stands still, and wakes at once for a
new time, host bytes or stop (it used to poll the transport every 1 ms regardless)."""

from __future__ import annotations

import os
import time

import pytest

from bihap_device import emulator_server
from bihap_device.emulator import DeviceEmulator
from bihap_device.emulator_server import EmulatorServer, PtyTransport
from bihap_device.link import wait_for


@pytest.fixture
def served():
    transport = PtyTransport()
    server = EmulatorServer(DeviceEmulator(seed=0), transport, lockstep=True)
    yield server, transport
    server.stop()
    transport.close()


def test_an_idle_lockstep_pump_sleeps(served):
    server, _ = served
    t0 = time.monotonic()
    server.start()
    time.sleep(0.4)  # the quantity under test is what the pump does while nothing happens
    wakes = server.wakes
    idle = time.monotonic() - t0  # (a loaded machine oversleeps: bound by the time that passed)
    # at most one wake per LOCKSTEP_IDLE_WAIT (0.02 s) and a few for the start; the old
    # 1 ms pump made ~400 here
    assert wakes <= idle / emulator_server.LOCKSTEP_IDLE_WAIT + 5, (wakes, idle)
    assert server.emulator.time == 0.0  # no time given, none passed


def test_new_time_host_bytes_and_stop_wake_the_pump_at_once(served, monkeypatch):
    server, transport = served
    monkeypatch.setattr(emulator_server, "LOCKSTEP_IDLE_WAIT", 30.0)  # only a wake-up can end a wait
    server.start()
    assert wait_for(lambda: server.wakes >= 1, 2.0)
    server.set_time(0.25)
    assert wait_for(lambda: server.emulator.time >= 0.25, 2.0), server.emulator.time
    slave = os.open(transport.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(slave, b"\x00\x01\x02\x00")
        assert wait_for(lambda: transport.stats.bytes_in >= 4, 2.0), transport.stats.bytes_in
    finally:
        os.close(slave)
    t0 = time.monotonic()
    server.stop()
    assert not server.running()
    assert time.monotonic() - t0 < 2.0


def test_the_wake_pipe_is_closed_on_stop_and_made_again_on_start(served):
    server, _ = served
    server.start()
    server.stop()
    assert server._wake_r == server._wake_w == -1
    server.set_time(0.1)  # no pump: nothing to wake, no error
    server.start()
    assert server._wake_r >= 0
    server.set_time(0.1)
    assert wait_for(lambda: server.emulator.time >= 0.1, 2.0)
