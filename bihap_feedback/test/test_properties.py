"""Property tests of FeedbackStrategy over random inputs and random valid parameters.

Asserted at every step (tau: output torque, e: error, theta_*: thresholds in force,
h: hysteresis, s: torque_sign, law = K_e e + B_e de/dt in force):

* every output field is finite; the state is a TaskState;
* |tau| <= torque_limit; vibration amplitude in [0, 1]; frequency is 0 exactly when
  the amplitude is 0, otherwise vibration_frequency (in [100, 300] Hz);
* invalid inputs -> tau = 0, no vibration, state UNKNOWN;
* tau != 0 only in FAR or OVERSHOOT; in particular |e| < theta_n and state !=
  OVERSHOOT -> tau = 0 (FAR implies |e| >= theta_n);
* band consistency: REACHED -> |e| < theta_s (1+h); NEAR -> theta_s <= |e| < theta_n (1+h);
* FAR: tau has the sign of s*law and is no larger than torque_scale*|law|; when the
  error is not shrinking (e de/dt >= 0) tau has the sign of s*e (toward the goal);
* OVERSHOOT: tau has the sign of s*e (the counter-torque pulls back toward the goal);
* FAILURE: tau = 0 and the vibration is on when failure_vibration_amplitude > 0;
* momentum: with a flywheel speed at or past the limit in the direction tau would
  push it (-sign(tau) omega >= omega_max), tau = 0;
* workload in [0, 1], 0 < theta_s < theta_n.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bihap_feedback.params import FeedbackParams, param_specs
from bihap_feedback.strategy import FeedbackOutput, FeedbackStrategy, TaskState

_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
_YAW = st.one_of(st.floats(-10.0, 10.0), st.floats(-1e6, 1e6), _ANY_FLOAT)
_FLYWHEEL = st.one_of(st.none(), st.floats(-1000.0, 1000.0), _ANY_FLOAT)
_DT = st.one_of(st.sampled_from([0.04, 0.005, 0.0, 5e-324, 1e-9, -1e-9]), st.floats(-1.0, 2.0))

step = st.tuples(_DT, _YAW, _YAW, st.booleans(), _FLYWHEEL)
# Mostly "physical" steps: small changes of goal and object.
smooth_step = st.tuples(
    st.sampled_from([0.04, 0.02, 0.01]), st.floats(-0.3, 0.3), st.floats(-0.2, 0.2),
    st.sampled_from([False] * 19 + [True]), st.one_of(st.none(), st.floats(-400.0, 400.0)))


@st.composite
def valid_params(draw) -> FeedbackParams:
    """Random parameters inside the documented ranges (those that pass validate())."""
    base = FeedbackParams()
    changes = {}
    for spec in param_specs():
        if spec.name == "torque_sign":
            changes[spec.name] = draw(st.sampled_from([-1.0, 1.0]))
            continue
        if not draw(st.booleans()):
            continue
        hi = min(spec.high, spec.default * 4 + 1.0)
        lo = spec.low
        value = draw(st.floats(lo, hi, exclude_min=spec.low_open, exclude_max=spec.high_open))
        changes[spec.name] = value
    p = dataclasses.replace(base, **changes)
    try:
        return p.validate()
    except ValueError:
        return base


def _check(o: FeedbackOutput, p: FeedbackParams, flywheel) -> None:
    for f in dataclasses.fields(o):
        v = getattr(o, f.name)
        if isinstance(v, float):
            assert math.isfinite(v), f.name
    assert isinstance(o.state, TaskState)
    lim = p.torque_limit
    assert abs(o.torque) <= lim
    assert 0.0 <= o.vibration_amplitude <= 1.0
    if o.vibration_amplitude == 0.0:
        assert o.vibration_frequency == 0.0
    else:
        assert o.vibration_frequency == p.vibration_frequency
        assert 100.0 <= o.vibration_frequency <= 300.0
    assert 0.0 <= o.workload <= 1.0
    assert 0.0 < o.theta_s < o.theta_n
    if not o.inputs_valid:
        assert o.state is TaskState.UNKNOWN and o.torque == 0.0 and o.vibration_amplitude == 0.0
        return
    a, h, s = abs(o.error), p.hysteresis, p.torque_sign
    assert -math.pi <= o.error < math.pi
    if o.state not in (TaskState.FAR, TaskState.OVERSHOOT):
        assert o.torque == 0.0
    if a < o.theta_n and o.state is not TaskState.OVERSHOOT:
        assert o.torque == 0.0
    if o.state is TaskState.REACHED:
        assert a < o.theta_s * (1 + h)
    if o.state is TaskState.NEAR:
        assert o.theta_s <= a < o.theta_n * (1 + h)
    law = o.stiffness * o.error + o.damping * o.error_rate
    if o.state is TaskState.FAR:
        assert a >= o.theta_n
        assert o.torque * s * law >= 0.0
        assert abs(o.torque) <= p.torque_scale * abs(law) * (1 + 1e-12)
        if o.error * o.error_rate >= 0.0:
            assert o.torque * s * o.error >= 0.0
    if o.state is TaskState.OVERSHOOT:
        assert o.torque * s * o.error >= 0.0
    if o.state is TaskState.FAILURE:
        assert o.torque == 0.0
        assert (o.vibration_amplitude > 0.0) == (p.failure_vibration_amplitude > 0.0)
    if flywheel is not None and o.torque != 0.0:
        assert -math.copysign(1.0, o.torque) * flywheel < p.flywheel_speed_limit


def _run(p: FeedbackParams, steps, start_goal=0.0, start_obj=0.0, absolute=False):
    s = FeedbackStrategy(p)
    t, goal, obj = 0.0, start_goal, start_obj
    for dt, g, ob, dropped, fw in steps:
        t = t + dt if math.isfinite(dt) else dt
        if absolute:
            goal, obj = g, ob
        else:
            goal, obj = goal + g, obj + ob
        o = s.update(t, goal, obj, dropped=dropped, flywheel_speed=fw)
        _check(o, p, fw)
        if not math.isfinite(t):
            t = 0.0


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(step, min_size=1, max_size=40))
def test_invariants_hold_for_arbitrary_inputs(steps):
    _run(FeedbackParams(), steps, absolute=True)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid_params(), st.floats(-3.0, 3.0), st.lists(smooth_step, min_size=1, max_size=120))
def test_invariants_hold_on_smooth_trajectories_with_random_params(p, e0, steps):
    _run(p, steps, start_goal=e0)


@settings(max_examples=100, deadline=None)
@given(valid_params(), st.lists(step, min_size=1, max_size=30))
def test_invariants_hold_for_arbitrary_inputs_and_params(p, steps):
    _run(p, steps, absolute=True)


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-100.0, 100.0))
def test_first_step_in_far_pushes_toward_the_goal(e, offset):
    """From rest (de/dt = 0), the torque has the sign of e = goal - object."""
    p = FeedbackParams()
    o = FeedbackStrategy(p).update(0.0, offset + e, offset)
    err = o.error
    if abs(err) >= o.theta_n:
        assert o.state is TaskState.FAR
        assert o.torque * err > 0.0
        expected = min(p.torque_limit, p.torque_scale * o.stiffness * abs(err))
        assert abs(o.torque) == pytest.approx(expected, rel=1e-12)
    else:
        assert o.torque == 0.0
