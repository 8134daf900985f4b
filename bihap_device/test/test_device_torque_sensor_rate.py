"""The emulator's torque-sensor rate (``torque_sensor_rate``): samples on the ticks it names."""
from __future__ import annotations

import pytest

from bihap_device import protocol as p
from bihap_device.device_emulator import build
from bihap_device.params import EMULATOR_PARAMETERS, EmulatorSettings


def _torque_stamps_us(rate: float, seconds: float = 0.2) -> list[int]:
    emu, server = build(EmulatorSettings(torque_sensor_rate=rate, pty_link=""))
    try:
        got: list[int] = []
        emu.on_message = lambda m: got.append(m.stamp_us) if isinstance(m, p.TorqueSensorSample) else None
        for k in range(1, int(round(seconds / 0.04)) + 1):
            emu.advance_to(0.04 * k)       # lockstep steps of 40 ms
        return got
    finally:
        server.transport.close()


@pytest.mark.parametrize("rate", [500.0, 100.0, 25.0])
def test_samples_come_at_the_rate_and_one_lands_on_every_step_end(rate: float):
    stamps = _torque_stamps_us(rate)
    assert len(stamps) == int(round(0.2 * rate))
    assert {b - a for a, b in zip(stamps, stamps[1:])} == {int(round(1e6 / rate))}
    assert {40_000 * k for k in range(1, 6)} <= set(stamps)   # the sample the lockstep operator uses


def test_the_default_is_the_rigs_500_hz():
    assert EmulatorSettings().torque_sensor_rate == 500.0
    assert next(q for q in EMULATOR_PARAMETERS if q.name == "torque_sensor_rate").default == 500.0


@pytest.mark.parametrize("bad", [0.0, 300.0, 1500.0, float("nan")])
def test_a_rate_that_does_not_divide_the_firmware_rate_is_refused(bad: float):
    with pytest.raises(ValueError, match="torque_sensor_rate"):
        EmulatorSettings(torque_sensor_rate=bad).validate()
