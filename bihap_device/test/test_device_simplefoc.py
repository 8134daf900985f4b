"""SimpleFOC building blocks against hand-computed steps."""

import pytest

from bihap_device.simplefoc import LowPassFilter, PIDController


def test_pid_matches_hand_computed_simplefoc_steps():
    pid = PIDController(P=0.2, I=20.0, D=0.0, output_ramp=1000.0, limit=6.0)
    # e = 10 rad/s, Ts = 1 ms:
    # k1: P 2.0 + I 0 + 20*0.001/2*(10+0) = 2.1 -> ramp: 0 + 1000*0.001 = 1.0
    assert pid(10.0, 0.001) == pytest.approx(1.0)
    assert pid.integral_prev == pytest.approx(0.1)
    # k2: 2.0 + 0.1 + 0.2 = 2.3 -> ramp: 1.0 + 1.0 = 2.0
    assert pid(10.0, 0.001) == pytest.approx(2.0)
    # k3: 2.0 + 0.5 = 2.5, rate 500 V/s < 1000: unramped
    assert pid(10.0, 0.001) == pytest.approx(2.5)
    assert pid.integral_prev == pytest.approx(0.5)


def test_pid_integral_and_output_clamped_to_limit():
    pid = PIDController(P=0.2, I=20.0, D=0.0, output_ramp=0.0, limit=6.0)
    assert pid(1000.0, 0.001) == 6.0
    for _ in range(100):
        pid(1000.0, 0.001)
    assert pid.integral_prev == 6.0
    # 6 + 20*0.001/2*(-10 + 1000) = 15.9 -> clamped to 6; output P*(-10) + 6
    assert pid(-10.0, 0.001) == pytest.approx(4.0)
    assert pid.integral_prev == 6.0


def test_pid_derivative_and_bad_ts_guard():
    pid = PIDController(P=0.0, I=0.0, D=0.01, output_ramp=0.0, limit=100.0)
    assert pid(1.0, 0.001) == pytest.approx(10.0)
    assert pid(1.0, -1.0) == pytest.approx(0.0)  # Ts <= 0 -> 1 ms, no change in error


def test_lowpass_alpha_is_tf_over_tf_plus_dt():
    lpf = LowPassFilter(Tf=0.01)
    alpha = 0.01 / 0.011
    assert lpf(1.0, 0.001) == pytest.approx(1.0 - alpha)
    assert lpf(1.0, 0.001) == pytest.approx(alpha * (1.0 - alpha) + (1.0 - alpha))
    assert lpf(5.0, 0.5) == 5.0  # gap > 0.3 s resets to the input
