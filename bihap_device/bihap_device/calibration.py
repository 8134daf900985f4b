"""The paper-calibrated emulated device (rclpy-free): the paper's hardware, as its Tables IV and V
describe it, for ``device_emulator plant:=paper`` and the ``device-torque`` experiment.

The paper gives the flywheel (J = 4.8e-5 kg·m²), the velocity PID (P 0.2, I 20, D 0, Tf 0.01 s),
a 12 V battery and a Wi-Fi link, nothing about the motor or how a torque command becomes a speed
target. The values below were fitted so that those gains reproduce the paper's velocity-PID rows
(:mod:`bihap_eval.experiments.device_calibration`; the record of the fit, with the procedure,
residuals, validation on a disjoint seed block and the sensitivity, is
``doc/calibration/device_calibration.json``; ``bihap_device/README.md`` summarises it).

- :data:`PAPER_PLANT`: R, Kt = Ke and the bearing friction of the BLDC (the rest as
  :class:`~bihap_device.physics.MotorParams`).
- :data:`PAPER_VOLTAGE_LIMIT` (V), :data:`PAPER_TORQUE_SLEW` (N·m/s, the slew of the commanded
  torque before it becomes the wheel's acceleration, in the paper's velocity-PID mode only: Table
  V's rise time grows in proportion to the step; our feed-forward mode is another firmware path
  and has none), the firmware's speed limit at its hard limit and no momentum washout.
- :data:`PAPER_SENSOR_NOISE` (N·m rms): the rig torque sensor's noise (Eq. 9 takes the raw peak).
- A global search over the same parameters (``doc/calibration/device_calibration_global_2789174.json``)
  found a cheaper fit, a KV-40 gimbal-class motor at its 12 V limit without a slew (cost 6.83 against
  11.87, Table IV 4 of 8 values within tolerance): it is not used, because its square response
  contradicts the paper's description of its Fig. 8(b) ("rounded edges at transitions", a brief
  overshoot after each step): at the voltage limit it renders no torque for 80–200 ms after each
  edge and then jumps to the full step (``bihap_device/README.md``).
- :data:`WIFI_MEAN_DELAY_S`, the mean one-way host -> device delay of the paper's link (fitted
  as a constant delay), emulated as :data:`WIFI_DELAY_S` + an exponential jitter of mean
  :data:`WIFI_JITTER_S` (an assumption: a quarter of the mean; the paper reports no spread).
"""

from __future__ import annotations

import dataclasses

from .emulator import EmulatorOptions, believed_model
from .firmware import FirmwareConfig, FirmwareConstants
from .physics import MotorParams
from .sensors import TorqueSensorParams

# fitted (doc/calibration/device_calibration.json, "fitted"); test_calibration checks they agree
PAPER_RESISTANCE = 0.9999888248954568
PAPER_KT = 0.09265601174532047
PAPER_COULOMB = 0.0010573743206571506
PAPER_VOLTAGE_LIMIT = 12.0
PAPER_TORQUE_SLEW = 0.1716784779907787
WIFI_MEAN_DELAY_S = 0.01013622232628084
PAPER_SENSOR_NOISE = 0.0006402046590405975

WIFI_JITTER_S = WIFI_MEAN_DELAY_S / 4.0
"""s: mean of the link's exponential extra delay (an assumption: the paper reports no spread)."""
WIFI_DELAY_S = WIFI_MEAN_DELAY_S - WIFI_JITTER_S
"""s: the link's constant part, so that its mean one-way delay is the fitted WIFI_MEAN_DELAY_S."""
PAPER_SPEED_LIMIT = 250.0
"""rad/s: the firmware's hard limit (the A = 0.02 N·m square swings the wheel by 262 rad/s)."""
PAPER_WASHOUT_DEADBAND = 250.0
"""rad/s: no momentum washout below the speed limit (the paper describes none)."""

PAPER_PLANT = dataclasses.replace(MotorParams(), resistance=PAPER_RESISTANCE, kt=PAPER_KT, ke=PAPER_KT,
                                  coulomb=PAPER_COULOMB)


def device_options(plant: MotorParams, voltage_limit: float, torque_slew: float, mode: int, *,
                   sensor_noise: float) -> EmulatorOptions:
    """EmulatorOptions of a device built like the paper's (speed limit, no washout) from ``plant``,
    its phase-voltage limit (V), torque slew (N·m/s) and rig torque-sensor noise (N·m rms), in
    rendering ``mode`` (its own gains)."""
    config = FirmwareConfig.for_mode(mode, voltage_limit=voltage_limit, speed_limit=PAPER_SPEED_LIMIT,
                                     washout_deadband=PAPER_WASHOUT_DEADBAND)
    return EmulatorOptions(plant=plant, firmware_model=believed_model(plant), config=config,
                           constants=FirmwareConstants(torque_slew=torque_slew),
                           torque_sensor_params=dataclasses.replace(TorqueSensorParams(), noise=sensor_noise))


def paper_emulator_options(mode: int) -> EmulatorOptions:
    """EmulatorOptions of the paper-calibrated device in rendering ``mode``."""
    return device_options(PAPER_PLANT, PAPER_VOLTAGE_LIMIT, PAPER_TORQUE_SLEW, mode,
                          sensor_noise=PAPER_SENSOR_NOISE)


def describe() -> dict:
    """The paper device's values, for a result's JSON (what an emulated-device number was measured on)."""
    return {"emulated": True, "plant": "paper (fitted to the paper's Tables IV/V, bihap_device.calibration)",
            "resistance_ohm": PAPER_RESISTANCE, "kt_nm_per_a": PAPER_KT, "coulomb_nm": PAPER_COULOMB,
            "voltage_limit_v": PAPER_VOLTAGE_LIMIT, "torque_slew_nm_per_s": PAPER_TORQUE_SLEW,
            "speed_limit_rad_s": PAPER_SPEED_LIMIT, "washout_deadband_rad_s": PAPER_WASHOUT_DEADBAND,
            "sensor_noise_nm": PAPER_SENSOR_NOISE, "link_mean_delay_s": WIFI_MEAN_DELAY_S,
            "link_delay_s": WIFI_DELAY_S, "link_jitter_s": WIFI_JITTER_S,
            "calibration_record": "doc/calibration/device_calibration.json"}
