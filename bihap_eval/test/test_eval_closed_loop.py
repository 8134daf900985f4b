"""The in-process closed loop: simulated operator <-> DeviceEmulator <-> stand-in plant <-> feedback <-> game.

Numbers here come from a simulated operator and a stand-in plant (see bihap_eval.experiments.game.in_process).
"""
from __future__ import annotations

import numpy as np
import pytest

from bihap_eval import metrics
from bihap_eval.experiments.game.in_process import FirstOrderPlant, LoopConfig, PlantParams, run_trial, sweep, table
from bihap_eval.game.rules import GameConfig

SHORT = GameConfig(scene="discrete", trial_duration=20.0)


@pytest.fixture(scope="module")
def d_on_off():
    """Subject D (aggressive, relies on touch), discrete, 20 s, seed 0: feedback on and off."""
    return {fb: run_trial(LoopConfig(scene="discrete", subject="D", feedback_enabled=fb, seed=0, game=SHORT))
            for fb in (True, False)}


def test_a_trial_is_scored_like_the_offline_metrics(d_on_off):
    res = d_on_off[True]
    tr = res.trace
    scored = tr["scoring"].astype(bool)
    assert res.steps == scored.sum() == 500                       # 20 s at 25 Hz
    assert res.fit_count == metrics.fit_count(tr["error"][scored]) > 0
    assert res.fit_count == int(tr["in_fit"].sum())
    assert res.targets_completed >= 1
    # the device's IMU yaw (EF_t) follows the hand, the cube follows EF_t
    assert np.max(np.abs(tr["end_effect_target"] - tr["hand_yaw"])) < 0.02
    summary = res.summary()
    assert summary["source"].startswith("simulated operator") and "stand-in" in summary["source"]


def test_the_device_renders_the_feedback_torque_onto_the_hand(d_on_off):
    tr = d_on_off[True].trace
    cmd, sensed = tr["torque_command"][:-1], tr["sensor_torque"][1:]   # sensor: mean over the next step
    active = cmd != 0.0
    assert active.mean() > 0.05
    assert np.corrcoef(cmd, sensed)[0, 1] > 0.5
    assert np.mean(np.sign(sensed[active]) == np.sign(cmd[active])) > 0.8
    assert np.max(np.abs(tr["felt_torque"])) > 0.005


def test_feedback_on_changes_the_operators_behaviour(d_on_off):
    on, off = d_on_off[True], d_on_off[False]
    # the ablation: the strategy still commands torque, but the operator feels nothing
    assert np.any(off.trace["torque_command"] != 0.0) and np.all(off.trace["felt_torque"] == 0.0)
    # same targets (paired seeds) ...
    assert on.trace["goal"][:60].tolist() == off.trace["goal"][:60].tolist()
    # ... different play: the hand paths differ well beyond noise. Whether the score improves is
    # the game experiment's question (with its intervals), not a test's.
    n = min(len(on.trace["hand_yaw"]), len(off.trace["hand_yaw"]))
    assert np.max(np.abs(on.trace["hand_yaw"][:n] - off.trace["hand_yaw"][:n])) > 0.05


def test_same_seed_same_trial():
    cfg = LoopConfig(scene="continuous", subject="B", seed=3, game=GameConfig(scene="continuous",
                                                                            trial_duration=4.0))
    a, b = run_trial(cfg), run_trial(cfg)
    for key in ("hand_yaw", "object_yaw", "torque_command", "sensor_torque"):
        assert np.array_equal(a.trace[key], b.trace[key]), key
    assert a.fit_count == b.fit_count


def test_the_stand_in_plant_is_a_rate_limited_lag():
    plant = FirstOrderPlant(PlantParams(jitter=0.0))
    plant.reset(0.0)
    ys = [plant.step(1.0)[0] for _ in range(50)]
    assert np.all(np.diff(ys) <= 2.0 * 0.04 + 1e-12)              # max_rate 2 rad/s
    assert ys[-1] == pytest.approx(1.0, abs=1e-3)
    t90 = (np.argmax(np.asarray(ys) >= 0.9) + 1) * 0.04
    assert 0.4 < t90 < 0.7                                         # paper Table II: 0.54 s for a 1 rad step


def test_sweep_rows_and_table():
    rows = sweep("A", ("discrete",), (True, False), 1, trial_duration=2.0)
    assert [r["feedback"] for r in rows] == ["on", "off"]
    text = table(rows)
    assert "| discrete | on |" in text and "| discrete | off |" in text


def test_the_real_hand_can_stand_in_for_the_plant():
    pytest.importorskip("mujoco")
    pytest.importorskip("gymnasium_robotics")
    from bihap_eval.experiments.game.in_process import HandSimPlant

    calls = []

    def policy(obs, goal):
        calls.append((obs.shape, goal.shape))
        return np.zeros(20)

    plant = HandSimPlant(policy, seed=0)
    try:
        res = run_trial(LoopConfig(subject="A", seed=0, game=GameConfig(trial_duration=0.4, warmup=0.2)), plant)
    finally:
        plant.sim.close()
    assert calls and calls[0] == ((61,), (7,))
    assert res.steps == 10 and res.summary()["source"] == "simulated operator, HandSimPlant"
    assert np.all(np.isfinite(res.trace["object_yaw"]))
