"""Our feed-forward rendering mode: its back-EMF term follows where the wheel will be
(bihap_device.firmware.CurrentLagModel), not the speed target, so a torque step does not overshoot."""

import dataclasses
import math

import pytest

from bihap_device import calibration
from bihap_device import protocol as p
from bihap_device.emulator import DeviceEmulator
from bihap_device.firmware import DEFAULT_GAINS, CurrentLagModel
from bihap_device.physics import MotorParams

STEP = 0.01  # N*m


def _torque_step_peak(options) -> tuple[float, float]:
    """Hold +STEP for 0.3 s, then -STEP for 0.3 s; (largest |torque| after the reversal, mean over
    its last 0.1 s), N*m, from the noise-free rig torque sensor."""
    emu = DeviceEmulator(options, seed=0)
    seq = p.Sequencer()
    after: list[tuple[float, float]] = []
    for k in range(120):  # 200 Hz commands
        t = k * 5e-3
        tau = STEP if t < 0.3 else -STEP
        emu.receive(p.encode(seq.stamp(p.TorqueCommand(torque=tau), t * 1e6)))
        emu.advance_to(t + 5e-3)
        for m in emu.pop_messages():
            if isinstance(m, p.TorqueSensorSample) and m.stamp >= 0.3:
                after.append((m.stamp, m.torque_z))
    peak = max(abs(v) for _, v in after)
    tail = [v for s, v in after if s >= 0.5]
    return peak, sum(tail) / len(tail)


#: a low-resistance motor on which the winding's L/R (2 ms) matters: R 1 ohm, KV ~103 rpm/V (the
#: paper-calibrated device's motor, bihap_device.calibration), 12 V, no slew
LOW_R_MOTOR = dataclasses.replace(MotorParams(), resistance=1.0, kt=0.0927, ke=0.0927, coulomb=1.06e-3)


def _device(exact_model: bool, gains: tuple[float, float]):
    o = calibration.device_options(LOW_R_MOTOR, 12.0, 0.0, p.MODE_FEEDFORWARD, sensor_noise=0.0)
    o = dataclasses.replace(o, config=dataclasses.replace(o.config, vel_p=gains[0], vel_i=gains[1]))
    return dataclasses.replace(o, firmware_model=o.plant) if exact_model else o


def test_a_torque_step_does_not_overshoot_with_an_exact_model():
    # the pure feed-forward path (no correction loop): compensating the target's back-EMF gave a
    # peak of 1.41 x the step on this motor; the wheel's own (lagged) speed gives 1.12 x
    peak, settled = _torque_step_peak(_device(True, (0.0, 0.0)))
    assert settled == pytest.approx(-STEP, rel=0.03)
    assert peak < 1.2 * STEP


def test_the_default_correction_loop_keeps_the_step_overshoot_small_with_the_usual_model_error():
    # R +10 %, Kt -5 % (believed_model) and the mode's default gains: 1.32 x; the target's back-EMF
    # with the former gains (0.2, 2.0) peaked at 1.95 x
    peak, settled = _torque_step_peak(_device(False, DEFAULT_GAINS[p.MODE_FEEDFORWARD][:2]))
    assert settled == pytest.approx(-STEP, rel=0.1)
    assert peak < 1.4 * STEP


def test_current_lag_model_is_the_exact_first_order_step():
    lag = CurrentLagModel(tau=0.002, speed=0.0)
    assert lag(10.0, 0.002) == pytest.approx(10.0 * (1.0 - math.exp(-1.0)))
    for _ in range(50):
        lag(10.0, 0.001)
    assert lag.speed == pytest.approx(10.0, abs=1e-6)
    assert CurrentLagModel(tau=0.0)(3.0, 0.001) == 3.0  # no inductance: the target itself
