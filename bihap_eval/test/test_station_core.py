"""The operator station's rclpy-free core: validation, rate limit, control, the dot, the study."""
from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bihap_eval.game.rules import GameConfig, Region, region_of, wrap_angle
from bihap_eval.station import core
from bihap_eval.station.core import Limits, Rejected, Study, StudySettings, parse_message


def reason(raw, limits=Limits()):  # noqa: B008 - the default limits, once
    with pytest.raises(Rejected) as exc:
        parse_message(raw, limits)
    return exc.value.reason


# ------------------------------------------------------------------ validation
def test_valid_messages_are_returned_as_plain_values():
    assert parse_message('{"type": "input", "yaw": 0.25, "seq": 3}') == {"type": "input", "yaw": 0.25, "seq": 3}
    assert parse_message(b'{"type": "input", "yaw": -1}') == {"type": "input", "yaw": -1.0}
    assert parse_message('{"type": "claim"}') == {"type": "claim"}
    assert parse_message('{"type": "study", "action": "configure", "subject": "P-07", "condition": "off", '
                         '"scene": "continuous", "trials": 3}')["trials"] == 3
    assert parse_message('{"type": "study", "action": "next"}') == {"type": "study", "action": "next"}
    assert parse_message('{"type": "ping", "t": 12.5}') == {"type": "ping", "t": 12.5}


@pytest.mark.parametrize("raw, why", [
    ("", "malformed"), ("{", "malformed"), ("[]", "malformed"), ("3", "malformed"), (b"\xff", "malformed"),
    ("[" * 100000 + "]" * 100000, "oversized"),
    ('{"type": 1}', "schema"), ('{"type": "nope"}', "schema"), ('{"type": "claim", "x": 1}', "schema"),
    ('{"type": "input"}', "schema"), ('{"type": "input", "yaw": true}', "schema"),
    ('{"type": "input", "yaw": [0]}', "schema"), ('{"type": "input", "yaw": 0, "seq": 1.5}', "schema"),
    ('{"type": "input", "yaw": NaN}', "non_finite"), ('{"type": "input", "yaw": Infinity}', "non_finite"),
    ('{"type": "input", "yaw": 1e400}', "non_finite"), ('{"type": "input", "yaw": 0, "seq": NaN}', "non_finite"),
    ('{"type": "input", "yaw": 1.6}', "out_of_range"), ('{"type": "input", "yaw": 0, "seq": -2}', "out_of_range"),
    ('{"type": "study", "action": "go"}', "out_of_range"), ('{"type": "study"}', "schema"),
    ('{"type": "study", "action": "start", "subject": "A"}', "schema"),
    ('{"type": "study", "action": "configure", "subject": "a b"}', "out_of_range"),
    ('{"type": "study", "action": "configure", "subject": ""}', "out_of_range"),
    ('{"type": "study", "action": "configure", "subject": 5}', "schema"),
    ('{"type": "study", "action": "configure", "trials": 101}', "out_of_range"),
    ('{"type": "study", "action": "configure", "condition": "maybe"}', "out_of_range"),
    ('{"type": "ping"}', "schema"),
    ('{"type": "study", "action": "configure", "trial_duration": 0.5}', "out_of_range"),
    ('{"type": "study", "action": "configure", "trial_duration": NaN}', "non_finite"),
    ('{"type": "study", "action": "configure", "trial_duration": "60"}', "schema"),
])
def test_bad_messages_are_rejected_with_a_reason(raw, why):
    assert reason(raw) == why


def test_size_and_yaw_limits_are_configurable():
    assert reason('{"type": "input", "yaw": 0.5}', Limits(yaw_limit=0.4)) == "out_of_range"
    assert reason('{"type": "claim"}' + " " * 100, Limits(max_message_bytes=64)) == "oversized"


@given(st.one_of(st.text(max_size=300), st.binary(max_size=300),
                 st.recursive(st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=10),
                              lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
                              max_leaves=12).map(json.dumps),
                 st.builds(lambda y, extra: json.dumps({"type": "input", "yaw": y, **extra}),
                           st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.text(max_size=3),
                           st.dictionaries(st.sampled_from(["seq", "x", "type"]), st.integers(), max_size=2))))
def test_anything_a_page_sends_is_accepted_or_rejected_never_raised(raw):
    try:
        msg = parse_message(raw)
    except Rejected as exc:
        assert exc.reason in core.REJECT_REASONS
        return
    assert msg["type"] in ("claim", "release", "input", "study", "ping")
    if msg["type"] == "input":
        assert math.isfinite(msg["yaw"]) and abs(msg["yaw"]) <= math.pi / 2


# ------------------------------------------------------------------ rate limit, control, source
def test_token_bucket_lets_the_rate_through_after_a_burst():
    t = [0.0]
    b = core.TokenBucket(rate=10.0, burst=3, clock=lambda: t[0])
    assert [b.allow() for _ in range(5)] == [True, True, True, False, False]
    t[0] = 0.1
    assert b.allow() and not b.allow()
    t[0] = 10.0
    assert sum(b.allow() for _ in range(10)) == 3     # never more than the burst


def test_the_first_page_to_claim_controls_the_others_watch():
    a = core.ControlArbiter()
    assert a.claim("p1") and a.claim("p1") and not a.claim("p2")
    assert a.is_controller("p1") and not a.is_controller("p2")
    assert not a.release("p2") and a.controller == "p1"
    assert a.release("p1") and a.controller is None and a.claim("p2")


def test_input_source_is_one_at_a_time():
    assert core.input_source(False, "") == core.SOURCE_PAGE
    assert core.input_source(False, "/bihap/operator/hand_yaw") == core.SOURCE_PAGE
    assert core.input_source(True, "/bihap/operator/hand_yaw") == core.SOURCE_EMULATED_HAND
    assert core.input_source(True, "") == core.SOURCE_DEVICE


# ------------------------------------------------------------------ the game screen
def test_regions_are_sized_from_the_games_thresholds():
    cfg = GameConfig()
    g = core.game_geometry(cfg)
    assert g["theta_s"] == cfg.theta_s and g["theta_n"] == cfg.theta_n
    assert g["blue_radius"] == pytest.approx(core.NEAR_RADIUS)
    assert g["white_radius"] == pytest.approx(cfg.theta_s / (cfg.theta_s + g["a0"]))
    wide = core.game_geometry(cfg.replace(theta_s=0.05, theta_n=0.1))
    assert wide["white_radius"] / wide["blue_radius"] == pytest.approx((0.05 / (0.05 + wide["a0"])) / core.NEAR_RADIUS)


@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_the_dot_is_in_the_white_disc_exactly_when_the_game_says_white(goal, yaw):
    cfg = GameConfig()
    g = core.game_geometry(cfg)
    dot = core.dot_of(goal, yaw, cfg)
    r = abs(dot["x"])
    want = region_of(wrap_angle(goal - yaw), cfg.theta_s, cfg.theta_n)
    assert dot["region"] == want.name.lower()
    if abs(abs(wrap_angle(goal - yaw)) - cfg.theta_s) > 1e-4:   # away from the rounding of x
        assert (r < g["white_radius"]) == (want is Region.WHITE)
    if abs(abs(wrap_angle(goal - yaw)) - cfg.theta_n) > 1e-4:
        assert (r < g["blue_radius"]) == (want in (Region.WHITE, Region.BLUE))
    assert -1.0 < dot["x"] < 1.0


def test_page_state_is_strict_json_even_without_data():
    live = core.LiveState()
    s = core.page_state(live, GameConfig(), now=1.0, control={}, study={}, counters={})
    json.dumps(s, allow_nan=False)
    assert s["dot"]["x"] is None and s["score"] is None
    live.goal_yaw, live.object_yaw = 0.5, 0.45
    live.score = {"fit_count": 3, "targets_completed": 0, "elapsed": float("nan"), "finished": False, "trial": 2,
                  "scene": "discrete", "region": 9, "error": float("inf")}
    live.feedback_state = {"state": 3, "error": 0.05, "error_rate": 0.0, "workload": 0.5, "theta_s": 0.028,
                           "theta_n": 0.056, "torque": 0.01, "vibration_amplitude": 0.0, "inputs_valid": True}
    s = core.page_state(live, GameConfig(), now=1.0, control={}, study={}, counters={})
    json.dumps(s, allow_nan=False)
    assert s["dot"]["region"] == "blue" and s["score"]["region"] is None and s["feedback"]["state"] == "FAR"


# ------------------------------------------------------------------ the study
def make_study(trials=2, countdown=3.0):
    return Study(StudySettings("S07", "off", "continuous", trials, trial_duration=5.0), GameConfig(),
                 countdown=countdown, seed_base=100, first_game_trial=40)


def kinds(actions):
    return [a.kind for a in actions]


def test_a_session_runs_its_trials_with_countdown_recording_and_paired_seeds():
    s = make_study()
    acts = s.start(now=10.0)
    assert kinds(acts) == ["apply_condition", "open_bag"] and acts[0].args["condition"] == "off"
    run = acts[1].args["run"]
    assert (run.session_trial, run.game_trial, run.seed) == (1, 40, 100) and s.phase == core.COUNTDOWN
    assert s.tick(12.9, recorder_ready=True) == []                  # countdown not over
    assert s.tick(13.0, recorder_ready=False) == [] and s.phase == core.COUNTDOWN   # waits for the recorder
    (go,) = s.tick(13.1, recorder_ready=True)
    assert go.kind == "start_game" and go.args["seed"] == 100 and go.args["game_trial"] == 40
    assert go.args["config"].scene == "continuous" and go.args["config"].trial_duration == 5.0
    s.on_score(trial=39, finished=True, fit_count=9, targets_completed=0, now=14.0)   # the previous trial's
    assert s.phase == core.RUNNING
    s.on_score(trial=40, finished=False, fit_count=5, targets_completed=0, now=15.0)
    assert s.phase == core.RUNNING
    s.on_score(trial=40, finished=True, fit_count=7, targets_completed=1, now=20.0)
    assert s.phase == core.FINISHING and s.current.fit_count == 7
    assert kinds(s.on_bag_has_final()) == ["close_bag"] and s.phase == core.TRIAL_DONE
    meta = s.metadata(s.current, "abc123")
    assert meta["subject"] == "S07" and meta["condition"] == "off" and meta["scene"] == "continuous"
    assert meta["trial"] == 1 and meta["game_trial"] == 40 and meta["git_revision"] == "abc123"
    assert meta["operators"] == "people" and GameConfig.from_mapping(meta["game_config"]).trial_duration == 5.0
    acts = s.next(now=30.0)
    assert acts[1].args["run"].seed == 101 and acts[1].args["run"].game_trial == 41
    s.tick(34.0, True)
    s.on_score(41, True, 3, 0, 40.0)
    s.on_bag_has_final()
    assert s.phase == core.DONE and [r["fit_count"] for r in s.view(41.0)["done"]] == [7, 3]
    with pytest.raises(ValueError):
        s.next(now=42.0)


def test_stop_aborts_a_trial_and_configure_waits_for_the_session():
    s = make_study()
    s.start(0.0)
    with pytest.raises(ValueError):
        s.configure(subject="S08")
    with pytest.raises(ValueError):
        s.start(1.0)
    acts = s.stop(1.0)
    assert kinds(acts) == ["close_bag"] and acts[0].args["outcome"] == "aborted" and s.phase == core.DONE
    assert s.current.outcome == "aborted"
    s.configure(subject="S08", trials=1, trial_duration=12.5)
    assert s.phase == core.IDLE and s.settings.subject == "S08" and s.game_config().trial_duration == 12.5
    with pytest.raises(ValueError):
        s.configure(subject="no/slash")
    with pytest.raises(ValueError):
        s.stop(2.0)
    assert s.view(0.0)["countdown"] is None
