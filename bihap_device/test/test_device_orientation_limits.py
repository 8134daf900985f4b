"""Host-side orientation estimation and command limits."""

import math

import pytest

from bihap_device import protocol as p
from bihap_device import quaternion as qt
from bihap_device.emulator import DeviceEmulator, EmulatorOptions
from bihap_device.limits import CommandLimiter, LimitedCommand
from bihap_device.orientation import OrientationEstimator
from bihap_device.sensors import ImuParams


def _imu_stream(fused, operator, duration, seed=5):
    emu = DeviceEmulator(EmulatorOptions(imu=ImuParams(fused=fused)), seed=seed, operator=operator)
    emu.advance_to(duration)
    return emu, [m for m in emu.pop_messages() if isinstance(m, p.ImuSample)]


def test_gyro_mode_calibrates_bias_at_rest_then_tracks_yaw():
    # still for 1.5 s, then 1 rad/s for 1 s, then still
    yaw = lambda t: 0.0 if t < 1.5 else min(t - 1.5, 1.0)
    emu, samples = _imu_stream(False, lambda t: (yaw(t), 0.0, 0.0), 4.0)
    est = OrientationEstimator(calibration_time=1.0)
    out = [est.update(s) for s in samples]
    assert not out[100].calibrated and out[250].calibrated
    assert est.bias[2] == pytest.approx(emu.imu.bias[2], abs=1e-3)
    final = out[-1]
    assert final.source == "gyro" and final.drifting
    assert final.yaw == pytest.approx(1.0, abs=0.02)


def test_uncalibrated_gyro_would_drift_but_calibrated_does_not():
    emu, samples = _imu_stream(False, lambda t: (0.0, 0.0, 0.0), 11.0, seed=9)
    est = OrientationEstimator(calibration_time=1.0)
    for s in samples:
        e = est.update(s)
    raw_drift = abs(emu.imu.bias[2]) * 10.0  # what 10 s of uncorrected bias would give
    assert abs(e.yaw) < max(0.2 * raw_drift, 0.01)


def test_moving_during_calibration_restarts_it():
    emu, samples = _imu_stream(False, lambda t: (2.0 * t if t < 0.8 else 1.6, 0.0, 0.0), 2.5)
    est = OrientationEstimator(calibration_time=1.0)
    out = [est.update(s) for s in samples]
    assert not out[int(1.7 * 200)].calibrated  # still calibrating: it moved until 0.8 s
    assert out[-1].calibrated
    assert est.bias[2] == pytest.approx(emu.imu.bias[2], abs=2e-3)


def test_fused_mode_recentre_and_unwrapped_yaw():
    # three full turns in 3 s: yaw must unwrap to 6 pi
    _, samples = _imu_stream(True, lambda t: (2 * math.pi * t, 0.0, 0.0), 3.0)
    est = OrientationEstimator()
    out = [est.update(s) for s in samples]
    assert out[0].source == "fused" and out[0].calibrated and not out[0].drifting
    assert out[-1].yaw - out[0].yaw == pytest.approx(2 * math.pi * (len(samples) - 1) / 200.0, abs=0.05)
    est.recentre()
    assert est.update(samples[-1]).yaw == pytest.approx(0.0, abs=1e-9)


def test_recentre_keeps_tilt():
    _, samples = _imu_stream(True, lambda t: (1.0, 0.2, 0.0), 0.5)
    est = OrientationEstimator()
    e = [est.update(s) for s in samples][-1]
    assert e.yaw == pytest.approx(0.0, abs=1e-3)
    up = qt.rotate(e.orientation, (1.0, 0.0, 0.0))
    assert up[2] == pytest.approx(-math.sin(0.2), abs=0.01)  # pitch survives recentring


def test_nan_imu_sample_is_rejected():
    est = OrientationEstimator()
    assert est.update(p.ImuSample(gyro_z=float("nan"))) is None
    assert est.rejected == 1


def test_limiter_clamps_rejects_and_slews():
    lim = CommandLimiter(torque_limit=0.05, torque_rate_limit=5.0, max_vibration_frequency=400.0)
    assert lim.target(float("nan"), 0, 0) is None and lim.target(0.0, float("inf"), 0) is None
    assert lim.rejected == 2
    t = lim.target(0.2, 2.0, 900.0)
    assert t == LimitedCommand(0.05, 1.0, 400.0) and lim.clamped == 1
    assert lim.slew(t, 0.0).torque == 0.0  # first call: no time elapsed, no slew budget
    assert lim.slew(t, 0.004).torque == pytest.approx(0.02)
    assert lim.slew(t, 0.008).torque == pytest.approx(0.04)
    assert lim.slew(t, 0.012).torque == pytest.approx(0.05)
    assert lim.slew(LimitedCommand(-0.05, 0, 0), 0.013).torque == pytest.approx(0.045)
    with pytest.raises(ValueError):
        CommandLimiter(torque_limit=0.0)
