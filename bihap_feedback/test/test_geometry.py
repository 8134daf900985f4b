"""wrap_angle, yaw_from_quaternion, YawUnwrapper."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bihap_feedback.geometry import YawUnwrapper, is_finite, wrap_angle, yaw_from_quaternion

angles = st.floats(-50.0, 50.0, allow_nan=False)


@given(angles)
def test_wrap_angle_range_and_congruence(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9


def test_wrap_angle_edges():
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(-math.pi)
    assert wrap_angle(0.0) == 0.0
    assert math.isnan(wrap_angle(math.nan))


@settings(max_examples=200)
@given(st.floats(-math.pi, math.pi), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(0.1, 10.0))
def test_yaw_matches_scipy_zyx(yaw, pitch, roll, scale):
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()  # scipy: (x, y, z, w)
    got = yaw_from_quaternion(scale * x, scale * y, scale * z, scale * w)
    assert abs(wrap_angle(got - yaw)) < 1e-9


def test_yaw_sign_convention_ccw_positive():
    half = 0.3 / 2
    assert yaw_from_quaternion(0.0, 0.0, math.sin(half), math.cos(half)) == pytest.approx(0.3)
    # q and -q are the same rotation
    assert yaw_from_quaternion(0.0, 0.0, -math.sin(half), -math.cos(half)) == pytest.approx(0.3)


@pytest.mark.parametrize("q", [(0, 0, 0, 0), (math.nan, 0, 0, 1), (0, 0, math.inf, 1)])
def test_yaw_rejects_bad_quaternions(q):
    assert math.isnan(yaw_from_quaternion(*q))


def test_unwrapper_follows_continuous_rotation():
    u = YawUnwrapper()
    truth = np.linspace(0.0, 20.0, 400)  # > 3 turns, steps of 0.05 rad
    got = [u(wrap_angle(a)) for a in truth]
    np.testing.assert_allclose(got, truth, atol=1e-9)
    assert math.isnan(u(math.nan))
    assert u(wrap_angle(20.05)) == pytest.approx(20.05)  # history kept across the NaN


def test_is_finite():
    assert is_finite(1.0, 2, -3.0)
    assert not is_finite(1.0, math.nan)
    assert not is_finite(math.inf)
    assert not is_finite(None)  # type: ignore[arg-type]
