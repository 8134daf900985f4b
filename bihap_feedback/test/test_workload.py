"""Workload estimate (Eq. 1 with a bias) and its monotone mapping."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bihap_feedback.params import FeedbackParams
from bihap_feedback.workload import WorkloadEstimator, adapt, logistic

P = FeedbackParams()


def test_logistic_is_safe_and_symmetric():
    assert logistic(0.0) == 0.5
    assert logistic(800.0) == 1.0 and logistic(-800.0) == 0.0  # no overflow
    assert logistic(2.0) == pytest.approx(1.0 - logistic(-2.0))


def test_reference_workload_gives_the_papers_values():
    a = adapt(P, P.workload_reference)
    assert (a.theta_s, a.theta_n, a.stiffness, a.damping) == pytest.approx((0.028, 0.056, 2.5, 1.0))


@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_mapping_is_monotone(l1, l2):
    lo, hi = sorted((l1, l2))
    a, b = adapt(P, lo), adapt(P, hi)
    assert b.theta_s <= a.theta_s and b.theta_n <= a.theta_n        # tighter
    assert b.stiffness >= a.stiffness and b.damping >= a.damping    # more sensitive
    assert 0.0 < b.theta_s < b.theta_n


def test_no_adaptation_gives_fixed_values():
    p = P.replace(threshold_adaptation=0.0, gain_adaptation=0.0)
    for ell in (0.0, 0.3, 1.0):
        assert adapt(p, ell).theta_n == 0.056 and adapt(p, ell).stiffness == 2.5


def test_equation_one_with_smoothing():
    p = P.replace(workload_weight_error=2.0, workload_weight_error_rate=0.0,
                  workload_weight_torque=0.0, workload_weight_vibration=0.0,
                  workload_weight_success=1.0, workload_bias=0.5, workload_smoothing=0.25)
    w = WorkloadEstimator()
    first = w.update(p, 0.4, 0.0, 0.0, 0.0, success=False)
    assert first == pytest.approx(logistic(2.0 * 0.4 - 0.5))  # phi_{t-1} := phi_t at start
    second = w.update(p, 0.1, 0.0, 0.0, 0.0, success=True)
    x = 0.25 * (2.0 * 0.4) + 0.75 * (2.0 * 0.1 + 1.0)
    assert second == pytest.approx(logistic(x - 0.5))


def test_workload_rises_with_error():
    w = WorkloadEstimator()
    quiet = w.update(P, 0.0, 0.0, 0.0, 0.0, False)
    w.reset()
    busy = w.update(P, 0.5, 1.0, 0.03, 0.8, False)
    assert quiet == pytest.approx(logistic(-P.workload_bias))
    assert busy > 0.9 > 0.2 > quiet
    assert math.isfinite(busy)
