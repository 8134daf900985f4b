"""Scripted error trajectories drive each task state; sequences and outputs asserted.

Time step 0.04 s (the sim's control step). Goal and object yaw in rad.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fb_script import DT, compress, run_script

from bihap_feedback.states import OvershootDetector
from bihap_feedback.strategy import FeedbackParams, FeedbackStrategy, TaskState

R, N, F, O, X, U = (TaskState.REACHED, TaskState.NEAR, TaskState.FAR, TaskState.OVERSHOOT,
                    TaskState.FAILURE, TaskState.UNKNOWN)
P = FeedbackParams()


def states(outs):
    return compress(o.state for o in outs)


# ----------------------------------------------------------------------------- approach
def test_approach_far_near_reached_with_guiding_torque():
    # e(t) = 0.5 exp(-2t): a smooth approach without overshoot.
    outs = run_script(lambda t: 0.5, lambda t: 0.5 - 0.5 * math.exp(-2.0 * t), 4.0)
    assert states(outs) == [F, N, R]
    far = [o for o in outs if o.state is F]
    assert far[0].torque == pytest.approx(P.torque_limit)  # large error: saturated
    # K_e > 2 B_e here, so the law keeps the sign of e while approaching.
    assert all(o.torque >= 0.0 for o in far)
    assert all(o.torque_unlimited > 0.0 for o in far)
    assert all(o.torque == 0.0 for o in outs if o.state is not F)
    assert all(o.vibration_amplitude == 0.0 and o.vibration_frequency == 0.0 for o in outs)
    # Entering NEAR happens below theta_n in force, REACHED below theta_s in force.
    first_near = next(o for o in outs if o.state is N)
    assert abs(first_near.error) < first_near.theta_n
    first_reached = next(o for o in outs if o.state is R)
    assert abs(first_reached.error) < first_reached.theta_s


def test_negative_error_gives_negative_torque():
    outs = run_script(lambda t: -0.5, lambda t: -0.5 + 0.5 * math.exp(-2.0 * t), 1.0)
    far = [o for o in outs if o.state is F]
    assert far and far[0].torque == pytest.approx(-P.torque_limit)
    assert all(o.torque <= 0.0 for o in far)


def test_torque_sign_minus_one_reverses_the_torque():
    p = P.replace(torque_sign=-1.0)
    outs = run_script(lambda t: 0.5, lambda t: 0.5 - 0.5 * math.exp(-2.0 * t), 1.0, params=p)
    far = [o for o in outs if o.state is F]
    assert far[0].torque == pytest.approx(-P.torque_limit)


def test_fast_approach_is_braked_by_damping():
    # e = 0.5 exp(-5t): de/dt = -5e, so K_e e + B_e de/dt = e (K_e - 5 B_e) < 0.
    outs = run_script(lambda t: 0.5, lambda t: 0.5 - 0.5 * math.exp(-5.0 * t), 0.6,
                      params=P.replace(rate_filter_time_constant=0.0))
    far = [o for o in outs[2:] if o.state is F]
    assert far and all(o.torque_unlimited < 0.0 for o in far)
    assert all(o.torque <= 0.0 for o in far)


# ----------------------------------------------------------------------------- hold
def test_hold_on_target_stays_reached_without_feedback():
    outs = run_script(lambda t: 0.3, lambda t: 0.3 + 0.01 * math.sin(3.0 * t), 5.0)
    assert states(outs) == [R]
    assert all(o.torque == 0.0 and o.vibration_amplitude == 0.0 for o in outs)
    assert outs[-1].workload < 0.2  # a quiet task reads as low workload


def test_hysteresis_prevents_chatter_at_theta_n():
    p = P.replace(threshold_adaptation=0.0, gain_adaptation=0.0, stall_hold_time=100.0)
    tn, h = p.theta_n, p.hysteresis

    def error(t):
        if t < 1.0:
            return 0.99 * tn  # NEAR
        if t < 3.0:  # wander between 0.99 and 1.12 theta_n: inside the hysteresis band
            return tn * (1.055 + 0.065 * math.sin(5.0 * t))
        return tn * (1.0 + 1.5 * h)  # clearly out: FAR

    outs = run_script(lambda t: error(t), lambda t: 0.0, 4.0, params=p)
    assert states(outs) == [N, F]
    assert min(o.t for o in outs if o.state is F) >= 3.0


# ----------------------------------------------------------------------------- overshoot
def _damped(t):
    """Object approaching goal 0.5 with a damped oscillation: it overshoots once."""
    return 0.5 - 0.5 * math.exp(-t / 0.8) * math.cos(2.5 * t)


def test_overshoot_sequence_and_counter_torque():
    outs = run_script(lambda t: 0.5, _damped, 8.0)
    seq = states(outs)
    assert seq[:4] == [F, N, R, O]
    assert seq[-1] is R
    over = [o for o in outs if o.state is O]
    # The object went past the goal: e < 0 and growing; the counter-torque pulls back (sign of e).
    assert all(o.error < 0.0 and o.error_rate < 0.0 for o in over)
    assert all(o.torque < 0.0 for o in over)
    # OVERSHOOT starts inside theta_n: the only state that renders torque there.
    assert abs(over[0].error) < over[0].theta_n
    assert all(o.vibration_amplitude == 0.0 for o in over)  # torque only by default


def test_overshoot_inside_near_band_gives_torque_and_optional_vibration():
    # The object crosses the goal and stops at e = -0.045 (inside theta_n), then comes back.
    def obj(t):
        if t < 1.0:
            return 0.3 * (1.0 - t)          # approach at 0.3 rad/s: e goes 0.3 -> 0
        if t < 1.15:
            return 0.3 * (1.0 - t)          # keeps going: e -> -0.045
        return -0.045 + 0.045 * min(1.0, (t - 1.15) / 0.5)  # back to the goal

    p = P.replace(overshoot_vibration_amplitude=0.4, threshold_adaptation=0.0)
    outs = run_script(lambda t: 0.0, obj, 3.0, params=p)
    # goal 0, object obj(t): e = -obj(t)
    assert O in states(outs)
    over = [o for o in outs if o.state is O]
    assert all(abs(o.error) < p.theta_n for o in over)
    assert all(o.torque * o.error > 0.0 for o in over)  # sign of e
    assert all(o.vibration_amplitude == 0.4 and o.vibration_frequency == p.vibration_frequency
               for o in over)
    assert outs[-1].state is R


def test_goal_jump_is_not_an_overshoot_and_gives_no_derivative_kick():
    # On target, then the goal jumps by 0.5 rad across the object (e: -0.01 -> +0.49).
    outs = run_script(lambda t: 0.0 if t < 1.0 else 0.5, lambda t: 0.01, 2.0,
                      params=P.replace(stall_hold_time=100.0))
    assert O not in states(outs)
    after = [o for o in outs if o.t >= 1.0]
    assert after[0].state is F
    assert abs(after[0].error_rate) < 0.1  # no 12 rad/s kick from the jump


def test_goal_moving_across_a_still_object_is_not_an_overshoot():
    outs = run_script(lambda t: -0.1 + 0.1 * t, lambda t: 0.0, 3.0,
                      params=P.replace(stall_hold_time=100.0))
    assert O not in states(outs)
    assert states(outs) == [F, N, R, N, F]


def test_error_through_pi_is_not_a_zero_crossing():
    # Goal 0, the object turns from yaw 2.9 to 3.5: e = -yaw passes through -pi/+pi.
    outs = run_script(lambda t: 0.0, lambda t: 2.9 + 0.6 * t, 1.0,
                      params=P.replace(stall_hold_time=100.0))
    errors = [o.error for o in outs]
    assert max(errors) > 3.0 and min(errors) < -3.0
    assert O not in states(outs)


def test_overshoot_detector_ignores_the_wrap_at_pi():
    det = OvershootDetector()
    args = dict(reached=False, window=1.0, rate_threshold=0.05, hysteresis=0.15)
    det.update(0.0, -3.1, -0.6, 0.6, **args)
    det.update(0.04, 3.1, -0.6, 0.6, **args)   # -3.1 -> +3.1: through pi, not through 0
    assert det.last_crossing is None
    det.update(0.08, 0.01, -0.6, 0.6, **args)
    det.update(0.12, -0.01, -0.6, 0.6, **args)  # through 0: a crossing
    assert det.last_crossing == 0.12
    # e = -0.05 growing (de/dt < 0) with the object moving away (w > 0): overshoot
    assert det.update(0.16, -0.05, -0.6, 0.6, **args)
    # the object stops: no longer overshooting
    assert not det.update(0.20, -0.05, 0.0, 0.0, **args)
    # a crossing longer ago than the window does not start it
    assert not det.update(1.5, -0.06, -0.6, 0.6, **args)


# ----------------------------------------------------------------------------- stall
def test_stall_far_from_target_becomes_failure_after_hold_time():
    moving_after = 3.0

    def obj(t):  # stuck at 0 until 3 s, then turns toward the goal at 0.3 rad/s
        return 0.0 if t < moving_after else 0.3 * (t - moving_after)

    outs = run_script(lambda t: 0.4, obj, 4.0)
    seq = states(outs)
    assert seq[:3] == [F, X, F]
    first_fail = next(o for o in outs if o.state is X)
    assert first_fail.t == pytest.approx(P.stall_hold_time, abs=DT + 1e-9)
    fail = [o for o in outs if o.state is X]
    assert all(o.torque == 0.0 for o in fail)
    assert all(o.vibration_amplitude == P.failure_vibration_amplitude for o in fail)
    assert all(o.vibration_frequency == P.vibration_frequency for o in fail)
    assert max(o.t for o in fail) < moving_after + 0.2  # the alert stops once the cube moves


def test_stall_in_near_band_is_a_failure_too():
    outs = run_script(lambda t: 0.04, lambda t: 0.0, 2.0)
    assert states(outs) == [N, X]


def test_slow_but_moving_object_never_fails():
    # Object and goal move together at 0.1 rad/s: constant error 0.3 rad, no stall.
    outs = run_script(lambda t: 0.3 + 0.1 * t, lambda t: 0.1 * t, 4.0)
    assert states(outs) == [F]


# ----------------------------------------------------------------------------- drop
def test_drop_is_an_immediate_failure_with_vibration():
    drop_from, drop_to = 1.0, 2.0
    outs = run_script(
        lambda t: 0.5, lambda t: 0.5 - 0.5 * math.exp(-2.0 * t), 4.0,
        dropped=lambda t: drop_from <= t < drop_to)
    seq = states(outs)
    assert X in seq and seq[-1] is R
    for o in outs:
        if drop_from <= o.t < drop_to:
            assert o.state is X and o.dropped
            assert o.torque == 0.0
            assert o.vibration_amplitude == P.failure_vibration_amplitude
        else:
            assert o.state is not X


# ----------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_give_zero_output(bad):
    s = FeedbackStrategy()
    assert s.update(0.0, 0.5, 0.0).torque != 0.0
    for args in [(0.04, bad, 0.0), (0.04, 0.5, bad), (bad, 0.5, 0.0)]:
        o = s.update(*args)
        assert not o.inputs_valid and o.state is U
        assert o.torque == 0.0 and o.vibration_amplitude == 0.0 and o.vibration_frequency == 0.0
        assert all(math.isfinite(v) for v in (o.t, o.error, o.error_rate, o.workload, o.goal_yaw,
                                                o.object_yaw, o.theta_s, o.stiffness))
    o = s.update(0.08, 0.5, 0.0, flywheel_speed=bad)
    assert not o.inputs_valid and o.torque == 0.0
    o = s.update(0.12, 0.5, 0.0)
    assert o.inputs_valid and o.state is F and o.torque != 0.0


def test_time_going_backwards_resets():
    s = FeedbackStrategy()
    for k in range(40):  # 1.6 s stalled far away: FAILURE
        o = s.update(k * DT, 0.4, 0.0)
    assert o.state is X
    o = s.update(0.0, 0.4, 0.0)  # sim reset: the clock restarts
    assert o.state is F


def test_long_gap_restarts_the_stall_timer():
    s = FeedbackStrategy()
    for k in range(20):  # 0.8 s stalled
        s.update(k * DT, 0.4, 0.0)
    o = s.update(20 * DT + P.max_update_gap + 0.1, 0.4, 0.0)
    assert o.state is F
    o = s.update(o.t + 0.5, 0.4, 0.0)
    assert o.state is F  # 0.5 s since the restart < stall_hold_time


def test_reset_forgets_everything():
    s = FeedbackStrategy()
    for k in range(40):
        s.update(k * DT, 0.4, 0.0)
    s.reset()
    assert s.state is U
    assert s.update(10.0, 0.4, 0.0).state is F


def test_set_params_validates():
    s = FeedbackStrategy()
    with pytest.raises(ValueError, match="torque_limit"):
        s.set_params(FeedbackParams(torque_limit=-1.0))
    s.set_params(P.replace(torque_limit=0.01))
    assert s.update(0.0, 0.5, 0.0).torque == pytest.approx(0.01)


def test_repeated_and_tiny_time_steps_keep_rates_finite():
    s = FeedbackStrategy()
    s.update(0.0, 0.5, 0.0)
    o = s.update(5e-324, 0.5, 1.0)            # a denormal step: a repeat, it replaces the first
    assert math.isfinite(o.error_rate) and o.error_rate == 0.0
    o = s.update(0.04, 0.5, 0.04)              # differenced against the replaced sample (1.0 at t ~ 0)
    assert o.object_rate == pytest.approx((0.04 - 1.0) / 0.04 * (1 - math.exp(-0.04 / 0.06)))


def _fields(o):
    return (o.state, o.torque, o.vibration_amplitude, o.error, o.error_rate, o.object_rate, o.workload,
            o.theta_s, o.theta_n, o.stiffness, o.damping)


def test_a_repeated_stamp_replaces_its_step():
    """However many calls share a stamp, the output is the one a single call with the newest
    inputs gives (an event-driven node steps on a pose and again on the goal at the same stamp;
    the workload used to take the torque of the call before: 709 of 2,000 repeats differed)."""
    rng = np.random.default_rng(3)
    once, many = FeedbackStrategy(), FeedbackStrategy()
    goal = 0.0
    for k in range(2000):
        t = 0.04 * k
        if k % 50 == 0:
            goal = float(rng.uniform(-1.5, 1.5))
        obj = goal + float(rng.normal(scale=0.4))
        for _ in range(int(rng.integers(0, 3))):  # earlier calls at this stamp, other inputs
            many.update(t, float(rng.uniform(-1.5, 1.5)), float(rng.uniform(-1.5, 1.5)),
                        flywheel_speed=float(rng.normal(scale=50.0)))
        a = once.update(t, goal, obj, flywheel_speed=10.0)
        b = many.update(t, goal, obj, flywheel_speed=10.0)
        assert _fields(a) == _fields(b), k
