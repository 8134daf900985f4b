"""Washout and flywheel-speed taper (the momentum budget)."""

from __future__ import annotations

import math

import pytest
from fb_script import DT, run_script
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_feedback.momentum import TorqueWashout, momentum_scale
from bihap_feedback.strategy import FeedbackParams, FeedbackStrategy, TaskState

P = FeedbackParams()
LIMIT = P.torque_limit
WMAX = P.flywheel_speed_limit


def _constant_far_error(t):
    """Goal and object turn together at 0.1 rad/s, 0.3 rad apart: FAR, no stall, no rate."""
    return 0.3 + 0.1 * t, 0.1 * t


def test_washout_decays_a_sustained_command_exponentially():
    T = P.washout_time_constant
    outs = run_script(lambda t: _constant_far_error(t)[0], lambda t: _constant_far_error(t)[1], 4.0)
    assert all(o.state is TaskState.FAR for o in outs)
    assert all(o.torque_saturated == pytest.approx(LIMIT) for o in outs[3:])
    for o in outs[5:]:
        expected = LIMIT * math.exp(-o.t / T)
        assert o.torque == pytest.approx(expected, rel=0.1, abs=2e-4)
    assert outs[-1].torque < 0.05 * LIMIT


def test_washout_off_keeps_the_torque():
    p = P.replace(washout_time_constant=0.0)
    outs = run_script(lambda t: _constant_far_error(t)[0], lambda t: _constant_far_error(t)[1], 4.0,
                      params=p)
    assert outs[-1].torque == pytest.approx(LIMIT)


def test_washout_gives_no_opposite_kick_when_the_command_stops():
    w = TorqueWashout()
    for k in range(50):
        assert w.step(0.02, k * DT, 1.0) >= 0.0
    assert w.sustained > 0.01
    assert w.step(0.0, 50 * DT, 1.0) == 0.0           # command gone: zero, not -sustained
    assert w.step(-0.02, 51 * DT, 1.0) == -0.02        # reversal: full, never beyond the input
    assert w.step(0.02, 52 * DT, 1.0) <= 0.02


@settings(max_examples=200)
@given(st.lists(st.floats(-0.05, 0.05), min_size=1, max_size=60), st.floats(0.01, 5.0))
def test_washout_output_has_the_input_sign_and_is_never_larger(cmds, T):
    w = TorqueWashout()
    for k, c in enumerate(cmds):
        y = w.step(c, k * DT, T)
        assert min(0.0, c) <= y <= max(0.0, c)


def test_taper_values():
    # tau > 0 drives the wheel toward -omega_max (tau = -J domega/dt).
    assert momentum_scale(LIMIT, None, P) == 1.0
    assert momentum_scale(LIMIT, 0.0, P) == 1.0
    assert momentum_scale(LIMIT, -0.99 * WMAX, P) == 0.0
    assert momentum_scale(LIMIT, -WMAX, P) == 0.0
    assert momentum_scale(LIMIT, +0.99 * WMAX, P) == 1.0   # desaturating: never reduced
    assert momentum_scale(-LIMIT, +0.99 * WMAX, P) == 0.0
    assert momentum_scale(-LIMIT, -0.99 * WMAX, P) == 1.0
    mid = momentum_scale(LIMIT, -0.75 * WMAX, P)
    assert 0.0 < mid < 1.0


@given(st.floats(-0.1, 0.1).filter(lambda x: x != 0.0), st.floats(-2 * WMAX, 2 * WMAX),
       st.floats(0.0, 50.0))
def test_taper_is_monotone_in_the_push_direction_speed(tau, omega, extra):
    push = -math.copysign(1.0, tau)
    a = momentum_scale(tau, omega, P)
    b = momentum_scale(tau, omega + push * extra, P)  # further toward saturation
    assert 0.0 <= b <= a <= 1.0


def test_strategy_applies_the_taper():
    s = FeedbackStrategy()
    assert s.update(0.0, 0.5, 0.0, flywheel_speed=-0.99 * WMAX).torque == 0.0
    s = FeedbackStrategy()
    o = s.update(0.0, 0.5, 0.0, flywheel_speed=+0.99 * WMAX)
    assert o.torque == pytest.approx(LIMIT) and o.momentum_scale == 1.0


def _simulate_wheel(errors, params, omega0=0.0, dt=DT):
    """Ideal device: omega += -tau dt / J. Returns the speeds."""
    s = FeedbackStrategy(params)
    omega, speeds = omega0, []
    for k, e in enumerate(errors):
        t = k * dt
        # object turns at 0.2 rad/s so it never stalls; goal = object + e
        out = s.update(t, 0.2 * t + e, 0.2 * t, flywheel_speed=omega)
        omega += -out.torque * dt / params.flywheel_inertia
        speeds.append(omega)
    return speeds


def test_sustained_torque_does_not_saturate_the_wheel_without_washout():
    p = P.replace(washout_time_constant=0.0)
    speeds = _simulate_wheel([0.5] * 500, p)  # 20 s of full-scale demand
    assert min(speeds) >= -WMAX
    assert min(speeds) < -0.5 * WMAX  # the torque was rendered until the budget ran out


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=150),
       st.floats(-0.9 * WMAX, 0.9 * WMAX), st.floats(0.0, 3.0))
def test_wheel_speed_stays_within_the_limit(errors, omega0, washout):
    """With update period <= momentum_lookahead the commanded torque never pushes |omega|
    past the limit (from inside it) on an ideal device."""
    p = P.replace(washout_time_constant=washout)
    speeds = _simulate_wheel(errors, p, omega0=omega0)
    assert all(abs(w) <= WMAX + 1e-9 for w in speeds)
