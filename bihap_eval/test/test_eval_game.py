"""The telemanipulation game core (bihap_eval.game.rules) on scripted yaw traces."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_eval import metrics
from bihap_eval.game.rules import (
    FIT_TOLERANCE_RAD,
    ContinuousTarget,
    Game,
    GameConfig,
    GameError,
    Region,
    discrete_targets,
    play,
    region_of,
    wrap_angle,
)

DT = 0.04


def _times(n: int, t0: float = 0.0) -> list[float]:
    return [t0 + k * DT for k in range(n)]


def test_constants_match_the_metrics_module():
    assert FIT_TOLERANCE_RAD == metrics.FIT_TOLERANCE_RAD == pytest.approx(math.radians(1.6))
    assert GameConfig().hold_time == metrics.HOLD_TIME_S == 1.6
    assert [int(r) for r in Region] == [0, 1, 2]  # bihap_msgs/GameScore REGION_WHITE/BLUE/GREEN


def test_regions_at_the_paper_thresholds():
    ts, tn = 0.028, 0.056
    assert region_of(0.0, ts, tn) is Region.WHITE
    assert region_of(0.0279, ts, tn) is Region.WHITE
    assert region_of(-0.028, ts, tn) is Region.BLUE     # |e| < theta_s is strict
    assert region_of(0.0559, ts, tn) is Region.BLUE
    assert region_of(0.056, ts, tn) is Region.GREEN
    assert region_of(-3.0, ts, tn) is Region.GREEN


def test_a_trial_has_duration_over_dt_scored_steps_after_the_warmup():
    cfg = GameConfig(trial_duration=60.0, warmup=2.0)
    steps = play(cfg, 0, _times(2000), [0.0] * 2000)
    assert steps[-1].finished
    scored = [s for s in steps if s.scoring]
    assert len(scored) == 1500                          # 60 s at 25 Hz
    assert not any(s.scoring for s in steps[:50])       # 2 s warm-up: 50 steps
    assert steps[50].scoring and steps[50].elapsed == pytest.approx(0.0, abs=1e-9)
    assert len(steps) == 50 + 1500 + 1                  # the finishing step is returned, not scored
    assert all(s.goal == cfg.center for s in steps[:50])


def test_perfect_tracking_scores_every_step_and_completes_targets_every_hold():
    cfg = GameConfig(trial_duration=20.0, warmup=0.0)
    game = Game(cfg, seed=1)
    y = game.goal
    steps = []
    for t in _times(600):
        s = game.update(t, y)
        steps.append(s)
        y = s.next_goal          # the cube lands on the goal one step after it is shown
        if s.finished:
            break
    scored = [s for s in steps if s.scoring]
    assert len(scored) == 500
    # the cube is on each new target from the step after the jump: 41 samples (40 intervals) a hold
    completions = [i for i, s in enumerate(scored) if s.completed_now]
    assert len(completions) == scored[-1].targets_completed == 12
    assert completions[0] == 41 and np.all(np.diff(completions) == 41)
    misses = [s for s in scored if not s.in_fit]
    assert len(misses) == 1 and misses[0].region is Region.GREEN   # the first target: >= 0.15 rad away
    assert scored[-1].fit_count == sum(s.in_fit for s in scored) == 499
    goals = {s.goal for s in scored}
    assert len(goals) == 13


def test_fit_count_and_completions_match_the_offline_metrics_on_a_scripted_trace():
    cfg = GameConfig(scene="continuous", trial_duration=30.0, warmup=0.0)
    game = Game(cfg, seed=4)
    rng = np.random.default_rng(0)
    times = np.asarray(_times(800))
    # a cube that follows the goal with a wobble whose size comes and goes: in and out of the band
    wobble = 0.07 * np.sin(2 * np.pi * 0.15 * times) * (0.5 + 0.5 * np.sin(2 * np.pi * 0.04 * times))
    wobble += rng.normal(0.0, 0.002, size=times.size)
    errors, steps = [], []
    for t, w in zip(times, wobble):
        s = game.update(t, game.goal_at_elapsed(t) - w)
        if s.finished:
            break
        steps.append(s)
        errors.append(s.error)
    e = np.asarray(errors)
    tt = np.asarray([s.t for s in steps])
    assert steps[-1].fit_count == metrics.fit_count(e) > 0
    assert steps[-1].fit_count < len(steps)             # the wobble does leave the band
    assert steps[-1].targets_completed == metrics.count_completions(tt, e) >= 1
    assert {s.region for s in steps} == {Region.WHITE, Region.BLUE, Region.GREEN}


def test_holds_break_when_the_error_leaves_the_band():
    cfg = GameConfig(scene="continuous", continuous_amplitude=0.0, trial_duration=100.0, warmup=0.0,
                     hold_time=1.6)
    game = Game(cfg, 0)
    # 30 steps inside, 1 outside, 41 inside (completes), 10 inside (no second completion), out, 41 in
    pattern = [0.0] * 30 + [0.05] + [0.01] * 41 + [0.0] * 10 + [0.1] + [-0.02] * 41
    steps = [game.update(t, y) for t, y in zip(_times(len(pattern)), pattern)]
    done = [i for i, s in enumerate(steps) if s.completed_now]
    assert done == [30 + 1 + 40, 30 + 1 + 41 + 10 + 1 + 40]
    assert steps[-1].targets_completed == 2
    assert steps[-1].fit_count == len(pattern) - 2
    assert steps[30].held_for == 0.0 and steps[31 + 40].held_for == pytest.approx(1.6)


def test_discrete_targets_jump_after_completion_or_timeout():
    cfg = GameConfig(trial_duration=100.0, warmup=0.0, target_timeout=5.0)
    game = Game(cfg, seed=7)
    t0_target = game.target(0)
    first = game.update(0.0, 0.0)
    assert first.goal == t0_target and first.target_index == 0
    # never on target: the target changes every 5 s (timeout), no completions
    goals = [game.update(t, 1.5).goal for t in _times(400)[1:]]
    changes = [i for i in range(1, len(goals)) if goals[i] != goals[i - 1]]
    assert len(changes) == 3 and np.allclose(np.diff(changes), 125)
    assert game.targets_completed == 0


@given(seed=st.integers(0, 2**31 - 1))
@settings(max_examples=50, deadline=None)
def test_discrete_schedule_stays_in_range_and_jumps_enough(seed):
    cfg = GameConfig()
    targets = discrete_targets(cfg, seed, 40)
    assert targets == discrete_targets(cfg, seed, 40)   # seeded
    assert all(abs(x - cfg.center) <= cfg.target_range + 1e-12 for x in targets)
    prev = [cfg.center] + targets[:-1]
    jumps = np.abs(np.subtract(targets, prev))
    assert np.all(jumps >= cfg.min_jump - 1e-12) and np.all(jumps <= cfg.max_jump + 1e-12)


def test_target_i_does_not_depend_on_how_the_operator_plays():
    cfg = GameConfig(warmup=0.0)
    a, b = Game(cfg, 11), Game(cfg, 11)
    assert [a.target(i) for i in range(5)] == discrete_targets(cfg, 11, 5) == [b.target(i) for i in range(5)]
    assert discrete_targets(cfg, 11, 5) != discrete_targets(cfg, 12, 5)


def test_continuous_target_is_bounded_smooth_and_seeded():
    cfg = GameConfig(scene="continuous")
    target = ContinuousTarget.make(cfg, 3)
    t = np.arange(0.0, 600.0, DT)
    theta = np.array([target(x) for x in t])
    assert np.max(np.abs(theta - cfg.center)) <= cfg.continuous_amplitude + 1e-12
    assert np.max(np.abs(np.diff(theta))) / DT < 0.45             # rad/s: smooth, no jumps
    rate = np.array([target.rate(x) for x in t[:200]])
    assert np.allclose(rate[1:-1], np.gradient(theta[:200], DT)[1:-1], atol=2e-3)
    assert ContinuousTarget.make(cfg, 3) == target != ContinuousTarget.make(cfg, 4)
    game = Game(cfg, 3)
    assert game.start_goal == pytest.approx(target(0.0))


def test_bad_samples_are_dropped_or_scored_as_misses():
    cfg = GameConfig(scene="continuous", continuous_amplitude=0.0, warmup=0.0)
    game = Game(cfg, 0)
    assert game.update(0.0, 0.0).fit_count == 1
    assert game.update(0.0, 0.0) is None               # repeated time
    assert game.update(-1.0, 0.0) is None              # backwards
    assert game.update(math.nan, 0.0) is None
    assert game.update("x", 0.0) is None               # type: ignore[arg-type]
    assert game.rejected == 4
    s = game.update(0.04, math.nan)                    # a step without a point
    assert not s.valid and not s.in_fit and s.region is Region.GREEN and math.isnan(s.error)
    assert s.fit_count == 1 and game.invalid_steps == 1
    assert game.update(0.08, 0.0).fit_count == 2


def test_wrapped_and_unwrapped_yaws_score_the_same():
    cfg = GameConfig(scene="continuous", continuous_amplitude=0.0, center=math.pi - 0.01, warmup=0.0)
    s = Game(cfg, 0).update(0.0, -math.pi + 0.005)     # 0.015 rad away across the wrap
    assert s.in_fit and s.error == pytest.approx(-0.015)
    s2 = Game(cfg, 0).update(0.0, math.pi + 0.005 + 4 * math.pi)
    assert s2.error == pytest.approx(wrap_angle(-0.015))


def test_after_the_end_every_update_returns_the_final_step():
    cfg = GameConfig(trial_duration=0.4, warmup=0.0)
    game = Game(cfg, 0)
    steps = [game.update(t, 0.0) for t in _times(20)]
    final = steps[10]
    assert final.finished and game.finished and all(s is final for s in steps[10:])
    game.reset()
    assert not game.finished and game.update(5.0, 0.0).elapsed == 0.0


@pytest.mark.parametrize("changes, field", [
    ({"scene": "square"}, "scene"),
    ({"theta_s": 0.06}, "theta_s"),
    ({"trial_duration": 0.0}, "trial_duration"),
    ({"warmup": math.nan}, "warmup"),
    ({"min_jump": 0.7}, "min_jump"),
    ({"max_jump": 2.0}, "max_jump"),
    ({"target_timeout": 1.0}, "target_timeout"),
    ({"continuous_amplitude": 2.0}, "continuous_amplitude"),
    ({"hold_time": True}, "hold_time"),
])
def test_invalid_configs_are_rejected_with_the_field_named(changes, field):
    with pytest.raises(GameError, match=field):
        GameConfig(**changes)


def test_config_from_mapping_ignores_unknown_keys():
    cfg = GameConfig.from_mapping({"scene": "continuous", "rate": 25.0, "trial_duration": 30})
    assert cfg.scene == "continuous" and cfg.trial_duration == 30.0 and isinstance(cfg.trial_duration, float)


def test_the_game_graphs_start_up_warm_up_holds_the_goal_at_the_start_goal(tmp_path):
    """The warm-up before the first trial keeps the goal at the start goal for as long as the game
    allows (the parameter's maximum): a start-up that waits for the device must not show the
    simulated operator a target the cube cannot follow (its hand wound up to +1.5 rad in a run
    whose device data came late, and the bridge took its zero there)."""
    from bihap_eval.experiments.game.over_graph import WARM_UP_HOLD_S, WARM_UP_TRIAL, graph_specs
    from bihap_eval.game.params import PARAMETERS

    game = next(s for s in graph_specs(tmp_path, tmp_path / "bag", "", 0) if s.executable == "game")
    assert game.params["trial"] == WARM_UP_TRIAL
    longest = next(p for p in PARAMETERS if p.name == "warmup")
    assert game.params["warmup"] == WARM_UP_HOLD_S == longest.max
