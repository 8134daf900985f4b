"""Unit tests of the reference waveforms (no ROS)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bihap_common.angles import yaw_from_quaternion, yaw_to_quaternion
from bihap_eval.reference.waveforms import (
    CONTROL_PERIOD,
    PAPER_POLICY_SINE,
    PAPER_POLICY_SQUARE,
    ReferenceConfig,
    ReferenceConfigError,
    reference_yaw,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
times = st.floats(0.0, 1e4, allow_nan=False, allow_infinity=False)


def test_sine_per_step_at_control_instants_is_a_sin_omega_k():
    cfg = ReferenceConfig(waveform="sine", amplitude=0.25, omega=0.1, time_base="step")
    k = np.arange(0, 200)
    np.testing.assert_allclose(reference_yaw(k * CONTROL_PERIOD, cfg), 0.25 * np.sin(0.1 * k),
                               atol=1e-12)


def test_sine_per_second_uses_omega_in_rad_per_s():
    cfg = ReferenceConfig(waveform="sine", amplitude=0.5, omega=2.0, time_base="second")
    t = np.linspace(0, 10, 101)
    np.testing.assert_allclose(reference_yaw(t, cfg), 0.5 * np.sin(2.0 * t), atol=1e-12)
    assert cfg.omega_rad_per_s == 2.0
    assert cfg.period == pytest.approx(math.pi)


def test_step_time_base_period():
    cfg = ReferenceConfig(omega=0.1, time_base="step")  # 0.1 rad per 0.04 s = 2.5 rad/s
    assert cfg.omega_rad_per_s == pytest.approx(2.5)
    assert cfg.period == pytest.approx(2 * math.pi / 2.5)


def test_square_levels_and_edges():
    cfg = ReferenceConfig(waveform="square", amplitude=0.5, omega=math.pi, time_base="second")
    assert reference_yaw(0.5, cfg) == pytest.approx(0.5)
    assert reference_yaw(1.5, cfg) == pytest.approx(-0.5)
    assert reference_yaw(0.0, cfg) == 0.0  # sgn(0) = 0 as in the formula


@given(t=times, a=st.floats(0.0, 3.0), w=st.floats(0.0, 10.0), phase=finite)
def test_square_is_a_times_sign_of_the_sine(t, a, w, phase):
    sq = ReferenceConfig(waveform="square", amplitude=a, omega=w, phase=phase, time_base="second")
    sn = sq.with_(waveform="sine")
    assert reference_yaw(t, sq) == a * np.sign(math.sin(w * t + phase))
    assert abs(reference_yaw(t, sn)) <= a + 1e-12


def test_constant_step_offset_phase():
    assert reference_yaw(3.0, ReferenceConfig(waveform="constant", amplitude=0.3, offset=0.1)) \
        == pytest.approx(0.4)
    step = ReferenceConfig(waveform="step", amplitude=0.5, step_time=2.0, offset=-0.1)
    assert reference_yaw(1.99, step) == pytest.approx(-0.1)
    assert reference_yaw(2.0, step) == pytest.approx(0.4)
    ph = ReferenceConfig(waveform="sine", amplitude=1.0, omega=1.0, phase=math.pi / 2,
                         time_base="second")
    assert reference_yaw(0.0, ph) == pytest.approx(1.0)


def test_array_in_array_out_scalar_in_float_out():
    cfg = ReferenceConfig()
    assert isinstance(reference_yaw(0.3, cfg), float)
    out = reference_yaw([0.0, 0.04, float("nan")], cfg)
    assert out.shape == (3,) and math.isnan(out[2])


@pytest.mark.parametrize("bad", [
    {"waveform": "triangle"}, {"time_base": "minute"}, {"amplitude": float("nan")},
    {"omega": float("inf")}, {"control_period": 0.0}, {"control_period": -0.04},
    {"phase": "x"},
])
def test_invalid_configs_are_rejected(bad):
    with pytest.raises(ReferenceConfigError):
        ReferenceConfig(**bad)


def test_from_mapping_ignores_unknown_keys_and_validates():
    cfg = ReferenceConfig.from_mapping({"waveform": "square", "amplitude": 0.5, "rate": 25.0})
    assert cfg.waveform == "square" and cfg.amplitude == 0.5
    with pytest.raises(ReferenceConfigError):
        ReferenceConfig.from_mapping({"waveform": "saw"})


def test_describe_names_the_time_base():
    assert "rad/step" in ReferenceConfig(time_base="step").describe()
    assert "rad/s" in ReferenceConfig(time_base="second").describe()


def test_paper_test_sets():
    assert PAPER_POLICY_SINE == ((0.25, 0.1), (0.25, 0.05), (0.5, 0.1), (0.5, 0.05))
    assert PAPER_POLICY_SQUARE == ((0.25, 0.1), (0.5, 0.1))


def test_reference_config_error_does_not_shadow_the_builtin():
    assert issubclass(ReferenceConfigError, ValueError) and ReferenceConfigError is not ReferenceError


@given(t=times)
def test_published_quaternion_round_trips_the_reference_yaw(t):
    """What the node publishes (bihap_common.angles) reads back as the formula's yaw."""
    cfg = ReferenceConfig(waveform="sine", amplitude=0.5, omega=0.1)
    yaw = reference_yaw(t, cfg)
    q = yaw_to_quaternion(yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
    assert yaw_from_quaternion(*q) == pytest.approx(yaw, abs=1e-9)
