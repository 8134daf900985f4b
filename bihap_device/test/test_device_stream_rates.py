"""The emulator's stream rates (``torque_sensor_rate``, ``imu_rate``): samples on the ticks they name."""
from __future__ import annotations

import math

import pytest

from bihap_device import protocol as p
from bihap_device.device_emulator import build
from bihap_device.emulator import FIRMWARE_RATE_HZ, EmulatorOptions, ticks_per_sample
from bihap_device.params import EMULATOR_PARAMETERS, EmulatorSettings

STREAMS = {"torque_sensor_rate": p.TorqueSensorSample, "imu_rate": p.ImuSample}


def _stamps_us(setting: str, rate: float, seconds: float = 0.2) -> list[int]:
    emu, server = build(EmulatorSettings(pty_link="", **{setting: rate}))
    kind = STREAMS[setting]
    try:
        got: list[int] = []
        emu.on_message = lambda m: got.append(m.stamp_us) if isinstance(m, kind) else None
        for k in range(1, int(round(seconds / 0.04)) + 1):
            emu.advance_to(0.04 * k)       # lockstep steps of 40 ms
        return got
    finally:
        server.transport.close()


@pytest.mark.parametrize("setting", sorted(STREAMS))
@pytest.mark.parametrize("rate", [500.0, 200.0, 100.0, 25.0])
def test_samples_come_at_the_rate_and_one_lands_on_every_step_end(setting: str, rate: float):
    stamps = _stamps_us(setting, rate)
    assert len(stamps) == int(round(0.2 * rate))
    assert {b - a for a, b in zip(stamps, stamps[1:])} == {int(round(1e6 / rate))}
    assert {40_000 * k for k in range(1, 6)} <= set(stamps)   # the sample a lockstep reader uses


def test_imu_samples_at_25_hz_still_track_the_hand():
    """One sample a step still carries the hand's orientation at that step's end (fused quaternion)."""
    emu, server = build(EmulatorSettings(pty_link="", imu_rate=25.0))
    try:
        got: list[p.ImuSample] = []
        emu.on_message = lambda m: got.append(m) if isinstance(m, p.ImuSample) else None
        emu.advance_to(0.04)
        emu.set_hand_orientation(0.5)
        emu.advance_to(0.08)
        yaw = 2.0 * math.atan2(got[-1].quat_z, got[-1].quat_w)
        assert abs(yaw - 0.5) < 0.02, yaw
    finally:
        server.transport.close()


def test_the_defaults_are_the_rigs_500_hz_and_the_imus_200_hz():
    assert (EmulatorSettings().torque_sensor_rate, EmulatorSettings().imu_rate) == (500.0, 200.0)
    defaults = {q.name: q.default for q in EMULATOR_PARAMETERS}
    assert (defaults["torque_sensor_rate"], defaults["imu_rate"]) == (500.0, 200.0)
    assert EmulatorOptions().firmware_rate == FIRMWARE_RATE_HZ


@pytest.mark.parametrize("setting", sorted(STREAMS))
@pytest.mark.parametrize("bad", [0.0, -25.0, 300.0, 1500.0, float("nan"), float("inf")])
def test_a_rate_that_does_not_divide_the_firmware_rate_is_refused(setting: str, bad: float):
    with pytest.raises(ValueError, match=setting):
        EmulatorSettings(**{setting: bad}).validate()
    with pytest.raises(ValueError, match="does not divide"):
        ticks_per_sample(bad)


def test_ticks_per_sample():
    assert [ticks_per_sample(r) for r in (1000.0, 500.0, 200.0, 25.0, 1.0)] == [1, 2, 5, 40, 1000]
    assert ticks_per_sample(100.0, firmware_rate=2000.0) == 20
