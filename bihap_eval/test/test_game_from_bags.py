"""``./bihap experiment game --from-bags``: recorded trials -> Table III, labelled by who played.

Synthetic bags written like the operator station and the game node write them (wall-clock
stamps near 1.8e9 s, where a double's step is ~240 ns: the replay must still find every
pose of a trial), with the game core producing the recorded scores.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from bihap_eval.bags import storage as bagio
from bihap_eval.bags.message_types import MessageTypes
from bihap_eval.experiments.game import experiment as exp_game
from bihap_eval.experiments.game import from_bags as exp_game_bags
from bihap_eval.game.rules import Game, GameConfig

T0 = 1_797_316_126.0


@pytest.fixture(scope="module")
def types() -> MessageTypes:
    t = MessageTypes()
    t.info("bihap_msgs/msg/GameScore")
    return t


def _stamp(T, ns: int):
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _pose(ts, ns: int, yaw: float) -> bytes:
    T = ts.types
    msg = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=_stamp(T, ns), frame_id="world"),
        pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                         orientation=T["geometry_msgs/msg/Quaternion"](
                                             x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def _score(ts, ns: int, trial: int, step) -> bytes:
    T = ts.types
    msg = T["bihap_msgs/msg/GameScore"](
        header=T["std_msgs/msg/Header"](stamp=_stamp(T, ns), frame_id="world"), scene="discrete", trial=trial,
        region=int(step.region), error=float(step.error), fit_count=step.fit_count,
        targets_completed=step.targets_completed, elapsed=float(step.elapsed), finished=step.finished)
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def write_trial(path: Path, types: MessageTypes, *, cfg: GameConfig, seed: int, game_trial: int, offset: float,
                custom: dict[str, str], t_start: float = T0) -> int:
    """A closed-loop trace through the game core, recorded like the game node; the final fit count."""
    ts = types.typestore
    game = Game(cfg, seed)
    yaw, k = 0.0, 0
    with bagio.BagWriter(path, types=types, custom_data=custom) as w:
        for topic, msgtype in (("/bihap/object/pose", "geometry_msgs/msg/PoseStamped"),
                               ("/bihap/task/goal", "geometry_msgs/msg/PoseStamped"),
                               ("/bihap/game/score", "bihap_msgs/msg/GameScore")):
            w.add_topic(topic, msgtype)
        while True:
            ns = int(round((t_start + 0.04 * k) * 1e9)) + 123   # odd nanoseconds, as wall stamps are
            w.write("/bihap/object/pose", ns, _pose(ts, ns, yaw))
            t = ns // 1_000_000_000 + (ns % 1_000_000_000) * 1e-9         # what the game node computes
            step = game.update(t, yaw)
            step_ns = max(int(round(step.t * 1e9)), 0)                    # its GameScore stamp
            w.write("/bihap/task/goal", ns + 1, _pose(ts, step_ns, step.next_goal))
            w.write("/bihap/game/score", ns + 2, _score(ts, step_ns, game_trial, step))
            if step.finished:
                w.write("/bihap/game/score", ns + 40_000_000, _score(ts, step_ns, game_trial, step))  # re-sent
                return step.fit_count
            yaw += 0.35 * (step.next_goal + offset - yaw)
            k += 1


def station_meta(subject: str, condition: str, trial: int, game_trial: int, seed: int, cfg: GameConfig,
                 operators: str = "people", outcome: str = "completed") -> dict[str, str]:
    m = {"operators": operators, "subject": subject, "condition": condition, "scene": cfg.scene, "trial": trial,
         "game_trial": game_trial, "seed": seed, "game_config": cfg.as_dict(), "git_revision": "test",
         "outcome": outcome}
    return {"bihap.operators": operators, "bihap.station.trial": json.dumps(m)}


def test_station_trials_of_people_make_table_iii(tmp_path: Path, types: MessageTypes):
    cfg = GameConfig(trial_duration=6.0, warmup=1.0, target_timeout=3.0)
    want = {}
    gt = 10
    for subject, offset in (("P1", 0.005), ("P2", 0.02)):
        for condition, extra in (("on", 0.0), ("off", 0.01)):
            gt += 1
            d = tmp_path / "study" / subject / f"{subject}_{condition}"
            d.parent.mkdir(parents=True, exist_ok=True)
            want[(subject, condition)] = write_trial(d, types, cfg=cfg, seed=7, game_trial=gt, offset=offset + extra,
                                                     custom=station_meta(subject, condition, 1, gt, 7, cfg))
    aborted = tmp_path / "study" / "P1" / "P1_aborted"
    write_trial(aborted, types, cfg=cfg, seed=8, game_trial=99, offset=0.0,
                custom=station_meta("P1", "on", 2, 99, 8, cfg, outcome="aborted"))
    with bagio.BagWriter(tmp_path / "study" / "other", types=types) as w:
        w.add_topic("/bihap/object/pose", "geometry_msgs/msg/PoseStamped")

    a = exp_game_bags.analyse_recorded_trials(tmp_path / "study")
    assert a["bags"] == 6 and a["operators"] == ["people"]
    got = {(r["subject"], r["feedback"]): r["fit_count"] for r in a["rows"]}
    assert got == want and len(set(want.values())) > 1
    assert all(r["node_matches_bag"] and r["finished"] and r["goal_max_abs_diff"] == 0.0 for r in a["rows"])
    assert all(r["scored_steps"] == round(6.0 / 0.04) for r in a["rows"])       # every pose found
    reasons = sorted(s["reason"] for s in a["skipped"])
    assert reasons == ["no game metadata (bihap.station.trial or bihap.game.plans)", "trial aborted"]

    result = exp_game.run_from_bags(SimpleNamespace(from_bags=tmp_path / "study", checkpoint=None))
    assert result["operators"] == "people" and result["cross_check"]["node_matches_bag"] == 4
    text = "\n".join(exp_game.table_lines(result))
    assert "people at the operator station" in text and "simulated operators" not in text
    assert "| discrete | on | " in text and "| P1 | P2 |" in text
    assert result["model"]["n"] == 4 and result["model"]["formula"] == "score ~ feedback + (1 | subject)"
    on = next(r for r in result["rows"] if r["feedback"] == "on")
    assert on["ours"] == {"P1": want[("P1", "on")], "P2": want[("P2", "on")]}


def test_simulated_operator_bags_are_labelled_so_and_a_mix_says_both(tmp_path: Path, types: MessageTypes):
    from bihap_eval.experiments.game.over_graph import TrialPlan, bag_metadata

    cfg = GameConfig(trial_duration=2.0, warmup=0.5)
    plans = [TrialPlan(0, "discrete", "A", True, 0, 3), TrialPlan(1, "discrete", "B", False, 0, 3)]
    meta = bag_metadata(plans, 2.0, 0.5)
    assert meta["bihap.operators"] == "simulated operators"
    # one bag, two trials one after the other (told apart by GameScore.trial), like the experiment's
    sim = tmp_path / "bags" / "game"
    sim.parent.mkdir(parents=True)
    ts = types.typestore
    fits = []
    with bagio.BagWriter(sim, types=types, custom_data=meta) as w:
        for topic, msgtype in (("/bihap/object/pose", "geometry_msgs/msg/PoseStamped"),
                               ("/bihap/task/goal", "geometry_msgs/msg/PoseStamped"),
                               ("/bihap/game/score", "bihap_msgs/msg/GameScore")):
            w.add_topic(topic, msgtype)
        k = 0
        for p in plans:
            game, yaw = Game(cfg.replace(scene=p.scene), p.seed), 0.0
            while True:
                ns = 1_000_000 + 40_000_000 * k     # sim time
                k += 1
                w.write("/bihap/object/pose", ns, _pose(ts, ns, yaw))
                step = game.update(ns * 1e-9, yaw)
                w.write("/bihap/game/score", ns + 1, _score(ts, int(round(step.t * 1e9)), p.index, step))
                if step.finished:
                    fits.append(step.fit_count)
                    break
                yaw += 0.5 * (step.next_goal - yaw)
    a = exp_game_bags.analyse_recorded_trials(sim)
    assert a["operators"] == ["simulated operators"]
    assert [r["fit_count"] for r in a["rows"]] == fits and [r["subject"] for r in a["rows"]] == ["A", "B"]
    # people beside them
    cfg2 = GameConfig(trial_duration=2.0, warmup=0.5)
    write_trial(tmp_path / "bags" / "station", types, cfg=cfg2, seed=1, game_trial=5, offset=0.0,
                custom=station_meta("P9", "on", 1, 5, 1, cfg2))
    result = exp_game.run_from_bags(SimpleNamespace(from_bags=tmp_path / "bags", checkpoint=None))
    assert result["operators"] == "people and simulated operators"
    text = "\n".join(exp_game.table_lines(result))
    assert "people and simulated operators" in text


def test_no_trials_is_an_error(tmp_path: Path):
    with pytest.raises(RuntimeError, match="no scored game trial"):
        exp_game.run_from_bags(SimpleNamespace(from_bags=tmp_path, checkpoint=None))


def test_the_mixed_model_fits_only_what_varies():
    rows = [{"fit_count": 10 + i, "feedback": "on" if i % 2 else "off", "scene": "discrete",
             "subject": "S1" if i < 4 else "S2"} for i in range(8)]
    m = exp_game.mixed_model(rows)
    assert m["formula"] == "score ~ feedback + (1 | subject)" and math.isfinite(m["feedback"]["beta"])
    assert math.isnan(m["scene"]["beta"])
    one = exp_game.mixed_model([{**r, "subject": "S1"} for r in rows])
    assert "at least 2 subjects" in one["error"]
