"""The paper-calibrated emulated device (bihap_device.calibration) and its record."""

import json
from pathlib import Path

import pytest

from bihap_device import calibration
from bihap_device import protocol as p
from bihap_device.emulator import DeviceEmulator
from bihap_device.firmware import Firmware, FirmwareConfig, FirmwareConstants

RECORD = Path(__file__).resolve().parents[2] / "doc" / "calibration" / "device_calibration.json"


def test_the_paper_device_options_carry_the_fitted_values():
    o = calibration.paper_emulator_options(p.MODE_VELOCITY_PID)
    assert o.plant.resistance == calibration.PAPER_RESISTANCE and o.plant.kt == o.plant.ke == calibration.PAPER_KT
    assert o.config.voltage_limit == calibration.PAPER_VOLTAGE_LIMIT
    assert o.constants.torque_slew == calibration.PAPER_TORQUE_SLEW > 0.0
    assert o.torque_sensor_params.noise == calibration.PAPER_SENSOR_NOISE
    assert o.config.vel_p == 0.2 and o.config.vel_i == 20.0  # the paper's gains in its own mode
    assert o.firmware_model.resistance == pytest.approx(1.1 * o.plant.resistance)  # the usual model error
    DeviceEmulator(o, seed=0)  # a valid device (the config within the firmware's hard limits)


def test_the_fitted_values_are_the_committed_record_s():
    rec = json.loads(RECORD.read_text())
    fitted = rec["fitted"]
    assert fitted["resistance"] == calibration.PAPER_RESISTANCE and fitted["kt"] == calibration.PAPER_KT
    assert fitted["coulomb"] == calibration.PAPER_COULOMB
    assert fitted["voltage_limit"] == calibration.PAPER_VOLTAGE_LIMIT
    assert fitted["torque_slew"] == calibration.PAPER_TORQUE_SLEW
    assert fitted["link_delay_s"] == calibration.WIFI_MEAN_DELAY_S
    assert calibration.WIFI_DELAY_S + calibration.WIFI_JITTER_S == pytest.approx(calibration.WIFI_MEAN_DELAY_S)
    assert fitted["sensor_noise"] == calibration.PAPER_SENSOR_NOISE
    assert rec["validation"]["residuals"] and rec["sensitivity"]


@pytest.mark.parametrize("mode", [p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD])
def test_the_torque_slew_acts_in_the_paper_s_mode_only(mode):
    fw = Firmware(FirmwareConfig.for_mode(mode), constants=FirmwareConstants(torque_slew=0.2))
    fw.handle(p.TorqueCommand(torque=0.02), now=0.0)
    seen = []
    for k in range(200):
        fw.tick(now=(k + 1) * 1e-3, dt=1e-3, raw_velocity=0.0)
        seen.append(fw.torque_command)
    if mode == p.MODE_VELOCITY_PID:  # 0.2 N*m/s: 0.02 N*m after 100 ms, linearly
        assert seen[49] == pytest.approx(0.01, rel=0.03) and seen[99] == pytest.approx(0.02, rel=0.01)
        assert all(b - a <= 0.2e-3 + 1e-12 for a, b in zip(seen, seen[1:]))
    else:  # our feed-forward firmware has no such path
        assert seen[0] == pytest.approx(0.02)
