"""The simulated operator (bihap_eval.simulated_operator.model): delays, stability, haptic cue, vibration, robustness.

"Perfect plant" below: the cube yaw is the hand yaw at each 25 Hz screen frame.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest

from bihap_eval.simulated_operator.model import (
    SUBJECTS,
    OperatorError,
    SimulatedOperator,
    SubjectParams,
    params_from_mapping,
    subject,
)

DT = 0.04       # screen frame / control step (s)
MS = 0.001      # device tick (s)


def _quiet(name: str, **changes) -> SubjectParams:
    """Subject ``name`` without any noise (deterministic responses)."""
    return subject(name, visual_noise=0.0, motor_noise=0.0, speed_noise=0.0, **changes)


def _run(op: SimulatedOperator, goal: Callable[[float], float], duration: float, *,
         torque: Callable[[float, float], float] | None = None,
         vibration: Callable[[float], float] | None = None,
         plant: Callable[[float], float] | None = None) -> dict[str, np.ndarray]:
    """Drive ``op`` for ``duration`` s; torque(t, object_yaw) per ms; the cube = plant(hand) (perfect)."""
    rec = {"t": [], "hand": [], "intent_rate": [], "error": [], "alerted": []}
    plant = plant or (lambda h: h)
    for k in range(int(round(duration / DT))):
        t = k * DT
        y = plant(op.hand_yaw)
        op.observe_visual(t, goal(t), y)
        if vibration is not None:
            op.observe_vibration(t, vibration(t))
        for j in range(40):
            tt = t + j * MS
            if torque is not None:
                op.observe_torque(tt, torque(tt, y))
            s = op.advance_to(tt + MS)
            rec["t"].append(s.t)
            rec["hand"].append(s.hand_yaw)
            rec["intent_rate"].append(s.intent_rate)
            rec["error"].append(goal(tt) - y)
            rec["alerted"].append(s.alerted)
    return {k: np.asarray(v) for k, v in rec.items()}


def _step(at: float, size: float) -> Callable[[float], float]:
    return lambda t: size if t >= at - 1e-9 else 0.0


def _strategy_torque(strategy, goal):
    """An ideal device rendering the feedback strategy's command (25 Hz, zero-order hold)."""
    last = {"k": -1, "tau": 0.0}

    def torque(t: float, y: float) -> float:
        k = int(math.floor(t / DT + 1e-9))
        if k != last["k"]:
            last["k"] = k
            last["tau"] = strategy.update(k * DT, goal(k * DT), y).torque
        return last["tau"]
    return torque


# --------------------------------------------------------------------------- subjects
def test_five_documented_subjects_that_differ():
    assert sorted(SUBJECTS) == ["A", "B", "C", "D", "E"]
    dicts = [SUBJECTS[k].as_dict() for k in "ABCDE"]
    for a in range(5):
        for b in range(a + 1, 5):
            diff = {k for k in dicts[a] if dicts[a][k] != dicts[b][k]} - {"name"}
            assert diff, f"subjects {dicts[a]['name']} and {dicts[b]['name']} are identical"
    for p in SUBJECTS.values():
        assert 0.15 <= p.visual_delay <= 0.3 and 0.05 <= p.haptic_delay <= 0.1
        assert p.haptic_delay < p.visual_delay
        assert 0.1 < p.hand_damping_ratio < 1.0 and 10.0 < p.hand_natural_frequency < 100.0
    assert subject("b") is SUBJECTS["B"]
    assert subject("C", gain=2.0).gain == 2.0


@pytest.mark.parametrize("changes, field", [
    ({"visual_delay": -0.1}, "visual_delay"),
    ({"gain": math.nan}, "gain"),
    ({"hand_inertia": 0.0}, "hand_inertia"),
    ({"integration_step": 0.01}, "integration_step"),
    ({"vibration_slowdown": 1.5}, "vibration_slowdown"),
    ({"hand_stiffness": 5000.0}, "integration_step"),   # too stiff for a 1 ms step
])
def test_invalid_parameters_are_rejected(changes, field):
    with pytest.raises(OperatorError, match=field):
        SubjectParams(**changes)
    with pytest.raises(OperatorError, match="subject must be one of"):
        subject("F")


def test_overrides_from_a_mapping_keep_nan_as_the_subject_value():
    base = SUBJECTS["D"]
    p = params_from_mapping(base, {"visual_delay": math.nan, "gain": 2.0, "subject": "D"})
    assert p.visual_delay == base.visual_delay and p.gain == 2.0


# --------------------------------------------------------------------------- delays
@pytest.mark.parametrize("name", list("ABCDE"))
def test_the_visual_reaction_delay(name):
    p = _quiet(name)
    op = SimulatedOperator(p, feedback_enabled=False)
    rec = _run(op, _step(1.0, 0.3), 2.0)
    t, hand = rec["t"], rec["hand"]
    start = 1.0 + p.visual_delay
    assert np.max(np.abs(hand[t < start - 1e-6])) == 0.0          # nothing before the delay
    moved = t[np.abs(hand) > 1e-4][0]
    assert start < moved < start + 0.06                           # then the hand moves (muscle lag)
    assert hand[-1] > 0.1                                          # toward the goal


def test_the_haptic_cue_acts_after_the_haptic_delay_and_only_with_feedback():
    p = _quiet("A")
    cue = lambda t, y: 0.02 if t >= 1.0 else 0.0                  # noqa: E731  (N·m, toward +)
    frozen = lambda h: 0.0                                        # noqa: E731  the cube stays: no visual error
    on = _run(SimulatedOperator(p, feedback_enabled=True), lambda t: 0.0, 1.6, torque=cue, plant=frozen)
    no_gain = _run(SimulatedOperator(p.replace(haptic_gain=0.0), feedback_enabled=True),
                   lambda t: 0.0, 1.6, torque=cue, plant=frozen)
    off = _run(SimulatedOperator(p, feedback_enabled=False), lambda t: 0.0, 1.6, torque=cue, plant=frozen)
    t = on["t"]
    assert np.all(off["hand"] == 0.0)                              # the ablation device: nothing felt
    # physically the torque deflects the hand at once, by about tau / K_n (here 0.0067 rad) ...
    assert no_gain["hand"][t < 1.0].max() == 0.0 and 0.0 < no_gain["hand"][t > 1.001][0]
    assert no_gain["hand"][-1] == pytest.approx(0.02 / p.hand_stiffness, rel=0.05)
    # ... and the operator follows it actively after the haptic delay (long before vision could act)
    rate = on["intent_rate"]
    assert np.all(rate[t < 1.0 + p.haptic_delay - 1e-6] == 0.0)
    assert rate[(t > 1.0 + p.haptic_delay + 0.02) & (t < 1.0 + p.visual_delay)].min() > 0.0
    assert on["hand"][-1] > 3 * no_gain["hand"][-1]


# --------------------------------------------------------------------------- stability
@pytest.mark.parametrize("name", list("ABCDE"))
def test_each_subject_is_stable_with_a_perfect_plant(name):
    p = _quiet(name)
    rec = _run(SimulatedOperator(p, feedback_enabled=False), _step(0.5, 0.4), 8.0)
    e, t = rec["error"], rec["t"]
    assert np.all(np.isfinite(rec["hand"])) and np.max(np.abs(rec["hand"])) < 0.8
    late = np.abs(e[t > 6.0])
    assert late.max() <= p.visual_deadband + 1e-3                 # settles inside its dead band
    assert np.ptp(rec["hand"][t > 7.0]) < 1e-3                    # and stays (no limit cycle)
    # with its noise too, the loop stays bounded and near the goal
    noisy = _run(SimulatedOperator(subject(name), seed=1, feedback_enabled=False), _step(0.5, 0.4), 12.0)
    assert np.sqrt(np.mean(noisy["error"][noisy["t"] > 4.0] ** 2)) < 0.03


def test_a_slow_target_is_pursued_with_a_small_lag():
    p = _quiet("B")
    goal = lambda t: 0.3 * math.sin(2 * math.pi * 0.1 * t)        # noqa: E731
    rec = _run(SimulatedOperator(p, feedback_enabled=False), goal, 20.0)
    err = rec["error"][rec["t"] > 5.0]
    assert np.sqrt(np.mean(err ** 2)) < 0.03                       # 0.19 rad/s peak target speed


# --------------------------------------------------------------------------- the haptic path
@pytest.mark.parametrize("name", ["A", "D"])
def test_the_feedback_strategys_torque_reaches_the_operator_with_its_sign_and_the_haptic_delay(name):
    """The mechanism, not a verdict: after a goal jump the strategy's torque points toward the goal,
    and the operator acts on it after the haptic delay, before vision could (whether that improves
    the score is what the game experiment measures)."""
    from bihap_feedback.strategy import FeedbackParams, FeedbackStrategy

    p, jump, size = _quiet(name), 0.5, 0.4
    goal = _step(jump, size)
    runs = {}
    for fb in (True, False):
        strategy = FeedbackStrategy(FeedbackParams())
        felt: list[tuple[float, float]] = []
        render = _strategy_torque(strategy, goal)

        def torque(t: float, y: float, render=render, felt=felt) -> float:
            tau = render(t, y)
            felt.append((t, tau))
            return tau

        runs[fb] = (_run(SimulatedOperator(p, feedback_enabled=fb), goal, jump + 0.6, torque=torque),
                    np.array(felt))
    rec, felt = runs[True]
    t_tau, tau = felt[:, 0], felt[:, 1]
    early = (t_tau > jump) & (t_tau < jump + p.visual_delay)
    assert np.any(tau[early] != 0.0) and np.all(tau[early] >= 0.0)  # toward the goal (+0.4 rad), never away
    t = rec["t"]
    first_on = t[(t > jump) & (rec["intent_rate"] > 0.0)][0]
    rec_off = runs[False][0]
    moving_off = (rec_off["t"] > jump) & (rec_off["intent_rate"] != 0.0)
    first_off = rec_off["t"][moving_off][0] if moving_off.any() else math.inf
    # with feedback the hand starts after the haptic delay (and the strategy's first command), not
    # the visual one; without feedback only vision moves it, after the visual delay
    assert first_on < jump + p.visual_delay <= first_off + 1e-9, (first_on, first_off)
    assert first_on >= jump + p.haptic_delay - 1e-9


# --------------------------------------------------------------------------- vibration
def test_vibration_makes_the_operator_slow_down():
    p = _quiet("A")
    goal = _step(0.2, 0.5)
    buzz = lambda t: 0.8 if 0.48 - 1e-9 <= t < 0.72 - 1e-9 else 0.0   # noqa: E731  (frames 0.48-0.68 s)
    plain = _run(SimulatedOperator(p, feedback_enabled=True), goal, 2.0)
    alerted = _run(SimulatedOperator(p, feedback_enabled=True), goal, 2.0, vibration=buzz)
    ignored = _run(SimulatedOperator(p, feedback_enabled=False), goal, 2.0, vibration=buzz)
    t = plain["t"]
    window = (t > 0.48 + p.haptic_delay + 0.001) & (t < 0.72 + p.haptic_delay)
    assert alerted["alerted"][window].all() and not plain["alerted"].any()
    ratio = alerted["intent_rate"][window] / plain["intent_rate"][window]
    assert np.allclose(ratio[:5], 1.0 - p.vibration_slowdown, atol=0.02)
    assert np.array_equal(ignored["hand"], plain["hand"])          # feedback off: not felt
    assert alerted["hand"][t < 0.9].max() < plain["hand"][t < 0.9].max()
    after = t > 0.72 + p.haptic_delay + p.alert_hold + 0.001
    assert not alerted["alerted"][after].any()


# --------------------------------------------------------------------------- robustness
def test_non_finite_inputs_are_dropped_and_counted():
    op = SimulatedOperator(_quiet("A"))
    assert not op.observe_visual(0.0, math.nan, 0.0)
    assert not op.observe_torque(0.0, math.inf)
    assert not op.observe_vibration(math.nan, 0.5)
    assert op.rejected == 3
    s = op.advance_to(1.0)
    assert s.hand_yaw == 0.0 and math.isfinite(s.intent)
    with pytest.raises(OperatorError):
        op.advance_to(math.nan)


def test_no_frames_means_holding_still():
    op = SimulatedOperator(_quiet("A"))
    op.observe_visual(0.0, 0.5, 0.0)                              # one frame, then the screen freezes
    s = op.advance_to(3.0)
    assert not s.vision                                           # visual_timeout: no more drive
    held = s.hand_yaw
    assert op.advance_to(5.0).hand_yaw == pytest.approx(held, abs=1e-6)


def test_same_seed_same_run_other_seed_other_run():
    def go(seed: int) -> np.ndarray:
        return _run(SimulatedOperator(subject("E"), seed=seed), _step(0.3, 0.3), 2.0)["hand"]
    a, b, c = go(5), go(5), go(6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_time_never_goes_backwards_and_steps_are_capped():
    op = SimulatedOperator(_quiet("A"))
    op.advance_to(0.5)
    op.advance_to(0.2)                                            # no-op
    assert op.t == pytest.approx(0.5)
    op.step(0.0405)
    assert op.t == pytest.approx(0.5405)


def test_inputs_are_buffered_within_a_bound_while_the_model_stands_still():
    op = SimulatedOperator(_quiet("A"))
    for k in range(30_000):                                       # 60 s of 500 Hz torque, never advanced
        op.observe_torque(k * 0.002, 0.001)
    assert len(op._torque_pending) <= 10_000 and len(op._haptic._buf) <= 10_000
    assert math.isfinite(op.advance_to(61.0).hand_yaw)
