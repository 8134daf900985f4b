"""Flywheel physics, firmware behaviour and the in-process emulator."""

import math

import numpy as np
import pytest

from bihap_device import protocol as p
from bihap_device.emulator import DeviceEmulator, EmulatorOptions
from bihap_device.firmware import DEFAULT_GAINS, FirmwareConfig, f32
from bihap_device.physics import FlywheelMotor, MotorParams


def _cmd(emu, torque, amp=0.0, freq=0.0):
    emu.receive(p.encode(p.TorqueCommand(torque=torque, vibration_amplitude=amp, vibration_frequency=freq)))


def _sensor(messages):
    return np.array([m.torque_z for m in messages if isinstance(m, p.TorqueSensorSample)])


@pytest.mark.parametrize("inductance", [0.0, 2e-3])
def test_motor_reaches_the_analytic_steady_speed(inductance):
    prm = MotorParams(inductance=inductance)
    motor = FlywheelMotor(prm)
    for _ in range(3000):
        motor.step(3.0, 1e-3)
    expected = (prm.kt * 3.0 / prm.resistance - prm.coulomb) / (prm.viscous + prm.kt * prm.ke / prm.resistance)
    assert motor.speed == pytest.approx(expected, rel=1e-3)
    assert abs(motor.body_torque) < 1e-5


def test_body_torque_is_minus_j_dw_dt():
    motor = FlywheelMotor(MotorParams())
    w0 = motor.speed
    motor.step(4.0, 1e-3)
    assert motor.body_torque == pytest.approx(-motor.params.inertia * (motor.speed - w0) / 1e-3)
    assert motor.body_torque < 0.0  # wheel spun up CCW -> body pushed CW


def test_cogging_ripples_the_body_torque_at_its_detent_frequency():
    """A wheel spinning at a constant voltage: no cogging, no ripple; with cogging c, the body
    feels a ripple of about c at n x the rotation frequency (the wheel's inertia cannot follow it)."""
    def spin(cogging: float) -> tuple[np.ndarray, float]:
        motor = FlywheelMotor(MotorParams(cogging=cogging, cogging_periods=14))
        for _ in range(20000):  # 2 s, 13 mechanical time constants: at the no-load speed
            motor.step(3.0, 1e-4)
        torques = []
        for _ in range(4000):  # 0.4 s
            motor.step(3.0, 1e-4)
            torques.append(motor.body_torque)
        return np.asarray(torques), motor.speed

    plain, _ = spin(0.0)
    assert np.ptp(plain) < 1e-6
    ripple, speed = spin(2e-3)
    amplitude = 0.5 * np.ptp(ripple)
    assert 0.5 * 2e-3 < amplitude < 1.1 * 2e-3, amplitude
    spectrum = np.abs(np.fft.rfft(ripple - ripple.mean()))
    freq = np.fft.rfftfreq(ripple.size, 1e-4)[int(np.argmax(spectrum))]
    assert freq == pytest.approx(14 * speed / (2 * math.pi), rel=0.05)
    with pytest.raises(ValueError, match="cogging"):
        FlywheelMotor(MotorParams(cogging=-1e-3))
    with pytest.raises(ValueError, match="cogging_periods"):
        FlywheelMotor(MotorParams(cogging_periods=0))


def test_motor_params_are_validated():
    with pytest.raises(ValueError):
        FlywheelMotor(MotorParams(resistance=-1.0))
    with pytest.raises(ValueError):
        FlywheelMotor(MotorParams(kt=float("nan")))


def test_commanded_torque_appears_with_its_sign_on_the_sensor():
    emu = DeviceEmulator(seed=3)
    for k in range(300):  # 0.3 s of +0.01 N*m commands at 200 Hz
        if k % 5 == 0:
            _cmd(emu, 0.01)
        emu.step(0.001)
    assert emu.motor.speed < -20.0  # the wheel accelerates the other way
    measured = _sensor(emu.pop_messages())[-50:]  # last 0.1 s
    assert measured.mean() == pytest.approx(0.01, rel=0.15)


def test_watchdog_zeroes_torque_after_200_ms_and_counts():
    emu = DeviceEmulator(seed=0)
    _cmd(emu, 0.01)
    emu.advance_to(0.195)
    assert emu.firmware.torque_command == pytest.approx(0.01) and emu.firmware.watchdog_trips == 0
    emu.advance_to(0.205)
    assert emu.firmware.torque_command == 0.0 and emu.firmware.watchdog_trips == 1
    emu.advance_to(0.31)  # next 10 Hz status
    status = [m for m in emu.pop_messages() if isinstance(m, p.Status)][-1]
    assert status.faults & p.FAULT_BITS["WATCHDOG"] and status.watchdog_trips == 1
    emu.advance_to(1.0)
    assert emu.firmware.watchdog_trips == 1  # one trip per loss, not per tick


def test_pings_keep_the_watchdog_fed():
    emu = DeviceEmulator(seed=0)
    _cmd(emu, 0.005)
    for k in range(20):
        emu.receive(p.encode(p.Ping(nonce=k)))
        emu.step(0.1)
    assert emu.firmware.watchdog_trips == 0 and emu.firmware.torque_command == pytest.approx(0.005)
    pongs = [m for m in emu.pop_messages() if isinstance(m, p.Pong)]
    assert [m.nonce for m in pongs] == list(range(20))


def test_speed_limit_is_respected_under_sustained_torque():
    emu = DeviceEmulator(seed=0)
    limit = emu.firmware.config.speed_limit
    speeds, faults = [], 0
    for k in range(3000):
        if k % 5 == 0:
            _cmd(emu, 0.05)
        emu.step(0.001)
        speeds.append(emu.motor.speed)
        assert abs(emu.firmware.speed_target) <= limit + 1e-9
    for m in emu.pop_messages():
        if isinstance(m, p.Status):
            faults |= m.faults
    assert max(abs(s) for s in speeds) <= 1.1 * limit
    assert faults & p.FAULT_BITS["SPEED_LIMIT"]


def test_nan_command_is_rejected_and_counted():
    emu = DeviceEmulator(seed=0)
    _cmd(emu, 0.01)
    _cmd(emu, float("nan"))
    _cmd(emu, float("inf"))
    _cmd(emu, 5.0)  # far beyond anything the device can do: rejected, not clamped
    emu.step(0.01)
    assert emu.firmware.rx_rejected == 3
    assert emu.firmware.torque_command == pytest.approx(0.01)


@pytest.mark.parametrize("bad", [dict(mode=7), dict(voltage_limit=30.0), dict(vel_p=float("nan")),
                                 dict(lpf_tf=0.0), dict(speed_limit=-1.0)])
def test_invalid_config_is_rejected(bad):
    emu = DeviceEmulator(seed=0)
    before = emu.firmware.config
    emu.receive(p.encode(p.Config(**{**FirmwareConfig().to_message().__dict__, **bad})))
    assert emu.firmware.config == before and emu.firmware.rx_rejected == 1
    assert any(isinstance(m, p.Status) and m.faults & p.FAULT_BITS["CMD_REJECTED"] for m in emu.pop_messages())


def test_config_switches_rendering_mode_and_is_acknowledged():
    emu = DeviceEmulator(seed=0)
    emu.receive(p.encode(FirmwareConfig.for_mode(p.MODE_FEEDFORWARD).to_message()))
    status = [m for m in emu.pop_messages() if isinstance(m, p.Status)]
    assert status and status[-1].mode == p.MODE_FEEDFORWARD
    assert emu.firmware.config.vel_i == f32(DEFAULT_GAINS[p.MODE_FEEDFORWARD][1]) != f32(DEFAULT_GAINS[p.MODE_VELOCITY_PID][1])


def test_vibration_shows_at_its_frequency():
    emu = DeviceEmulator(seed=1)
    for k in range(1000):
        if k % 5 == 0:
            _cmd(emu, 0.0, amp=1.0, freq=150.0)
        emu.step(0.001)
    x = _sensor(emu.pop_messages())
    spectrum = np.abs(np.fft.rfft(x - x.mean()))
    freqs = np.fft.rfftfreq(x.size, 1 / 500.0)
    assert freqs[np.argmax(spectrum)] == pytest.approx(150.0, abs=2.0)
    assert np.std(x) > 3e-3  # well above the 1 mN*m sensor noise


def test_imu_rate_and_hand_input():
    emu = DeviceEmulator(seed=2, operator=lambda t: (0.5 * t, 0.0, 0.0))  # 0.5 rad/s yaw
    emu.advance_to(2.0)
    imu = [m for m in emu.pop_messages() if isinstance(m, p.ImuSample)]
    assert len(imu) == 400
    assert np.diff([m.stamp_us for m in imu]).tolist() == [5000] * 399
    gz = np.array([m.gyro_z for m in imu[1:]])
    assert gz.mean() == pytest.approx(0.5 + emu.imu.bias[2], abs=2e-3)
    az = np.array([m.accel_z for m in imu])
    assert az.mean() == pytest.approx(9.80665, abs=0.01)
    last = imu[-1]
    assert last.quat_valid
    fused_yaw = math.atan2(2 * (last.quat_w * last.quat_z), 1 - 2 * last.quat_z ** 2)
    assert fused_yaw == pytest.approx(0.5 * 2.0, abs=0.02)


def test_recentre_resets_the_fused_yaw():
    emu = DeviceEmulator(seed=2)
    emu.set_hand_orientation(1.2)
    emu.step(0.1)
    emu.receive(p.encode(p.Recentre()))
    emu.pop_messages()
    emu.step(0.1)
    last = [m for m in emu.pop_messages() if isinstance(m, p.ImuSample)][-1]
    assert abs(2 * math.atan2(last.quat_z, last.quat_w)) < 0.01


def test_firmware_torque_estimate_tracks_the_sensor_in_steady_acceleration():
    emu = DeviceEmulator(seed=4)
    for k in range(400):
        if k % 5 == 0:
            _cmd(emu, 0.008)
        emu.step(0.001)
    assert emu.firmware.torque_estimate == pytest.approx(0.008, rel=0.3)


def test_emulator_advances_in_1ms_ticks_and_rejects_bad_rates():
    # its speed versus real time is a benchmark (bihap_device/scripts/bench_protocol.py), not a test
    emu = DeviceEmulator(seed=0)
    emu.advance_to(2.0)
    assert emu.stats.ticks == 2000
    with pytest.raises(ValueError):
        DeviceEmulator(EmulatorOptions(motor_state_rate=300.0))


def test_firmware_ignores_time_going_backwards_in_advance():
    emu = DeviceEmulator(seed=0)
    emu.advance_to(0.5)
    emu.advance_to(0.1)
    assert emu.time == pytest.approx(0.5)


def test_the_imu_saturates_at_its_range_so_a_jumping_hand_still_gives_a_valid_frame():
    """A hand put back to rest in one step (the game experiment between trials) turns ~1 rad in
    5 ms: the GY-95T's gyro clips at 2000 deg/s; a rate of 200 rad/s would be a frame the
    host rejects (|gyro| <= 40 rad/s), and the lockstep game lost that step's EF_t."""
    import random as _random

    from bihap_device import quaternion as qt
    from bihap_device.sensors import ImuModel

    imu = ImuModel(rng=_random.Random(3))
    imu.sample(qt.from_euler(1.0), 0.005)
    fields = imu.sample(qt.from_euler(0.0), 0.005)  # -1 rad in one sample: -200 rad/s
    assert fields["gyro_z"] == pytest.approx(-math.radians(2000.0))
    msg = p.ImuSample(seq=1, stamp_us=5000, **fields)
    assert msg.problem() is None
    got = p.StreamDecoder().feed(p.encode(msg))
    assert len(got) == 1 and got[0].gyro_z == pytest.approx(fields["gyro_z"], abs=1e-3)
