"""The emulated link's delay model (bihap_device.link_model) and the emulator's link settings."""

import math
import time

import pytest

from bihap_device.bridge_core import BridgeConfig, BridgeCore
from bihap_device.emulator import DeviceEmulator, EmulatorOptions
from bihap_device.emulator_server import EmulatorServer, TcpTransport
from bihap_device.link import wait_for
from bihap_device.link_model import LinkDelay
from bihap_device.params import EmulatorSettings


def test_arrivals_are_in_order_delayed_and_jittered_with_the_given_mean():
    link = LinkDelay(0.012, 0.003, seed=4)
    sent = [k * 0.005 for k in range(4000)]
    arr = [link.arrival(t) for t in sent]
    assert all(b >= a for a, b in zip(arr, arr[1:]))  # nothing overtakes (TCP, a UART)
    extra = [a - t for a, t in zip(arr, sent)]
    assert min(extra) >= 0.012 - 1e-12
    # in-order queueing adds a little to the exponential jitter's mean, never takes away
    assert 0.003 <= sum(extra) / len(extra) - 0.012 < 0.0045
    assert LinkDelay(0.012, 0.003, seed=4).arrival(0.0) == arr[0]  # seeded
    assert not LinkDelay().enabled and LinkDelay().arrival(1.0) == 1.0  # a wire


@pytest.mark.parametrize("bad", [-0.001, math.nan, math.inf, 2.0])
def test_a_bad_delay_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="delay_s"):
        LinkDelay(bad)
    with pytest.raises(ValueError, match="link_jitter"):
        EmulatorSettings(link_jitter=bad).validate()


def test_an_unknown_plant_is_refused():
    with pytest.raises(ValueError, match="plant = 'motor9'"):
        EmulatorSettings(plant="motor9").validate()


def test_a_command_reaches_the_emulated_device_no_earlier_than_the_link_delay():
    delay = 0.04
    emu = DeviceEmulator(EmulatorOptions(), seed=0)
    server = EmulatorServer(emu, TcpTransport("127.0.0.1", 0), link=LinkDelay(delay))
    server.start()
    core = BridgeCore(BridgeConfig(url=f"socket://127.0.0.1:{server.transport.port}", command_timeout=60.0))
    core.start()
    try:
        assert wait_for(lambda: core.connected, 10.0)
        for torque in (0.01, -0.01, 0.02):
            sent = time.monotonic()
            assert core.set_command(torque)
            assert wait_for(lambda t=torque: emu.firmware.torque_request == pytest.approx(t), 5.0)
            # the bytes sat in the link model for the delay (a machine under load only adds to it)
            assert time.monotonic() - sent >= delay - 0.002
    finally:
        core.stop()
        server.stop()
        server.transport.close()
