"""Table III and the mixed model from recorded game bags: ``./bihap experiment game --from-bags DIR``.

Every bag under DIR (a folder with ``metadata.yaml``; DIR itself may be one) says in
its ``custom_data`` who played and which trials it holds:

- a trial of the operator station (people at the browser page, or a script driving it):
  ``bihap.station.trial`` = JSON {subject, condition, scene, trial, game_trial, seed,
  game_config, git_revision, outcome, ...}, ``bihap.operators`` = ``people`` or
  ``simulated operators``; one trial per bag (written by :mod:`bihap_eval.station.operator_station`);
- a simulated-operator experiment over the graph (``./bihap experiment game``):
  ``bihap.game.plans`` = JSON list of {index, scene, subject, feedback, trial, seed},
  ``bihap.game.config`` = {trial_duration, warmup}, ``bihap.operators`` = ``simulated
  operators`` (written by :mod:`bihap_eval.experiments.game.over_graph`).

Each trial is replayed from the bag with the same code as the simulated operators'
experiment (:func:`bihap_eval.experiments.game.over_graph.read_game_topics` and
:func:`~bihap_eval.experiments.game.over_graph.replay_trial`: the poses from the trial's first
GameScore to its final one through :func:`bihap_eval.game.rules.play`, cross-checked with
the node's final score), then :func:`bihap_eval.experiments.game.experiment.table_iii` and
:func:`~bihap_eval.experiments.game.experiment.mixed_model`. Trials that were aborted or interrupted, or
whose final score is not in the bag, are listed as skipped, not scored.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bihap_eval.bags.storage import read_custom_data
from bihap_eval.experiments.game.over_graph import read_game_topics, replay_trial
from bihap_eval.game.rules import GameConfig, GameError

STATION_KEY = "bihap.station.trial"
OPERATORS_KEY = "bihap.operators"
PLANS_KEY = "bihap.game.plans"
CONFIG_KEY = "bihap.game.config"


@dataclass
class BagTrial:
    """One trial a bag holds."""

    bag: Path
    subject: str
    feedback: str          #: "on" | "off"
    scene: str
    trial: int             #: trial number within its cell / session
    game_trial: int        #: GameScore.trial in the bag
    seed: int
    config: Any            #: bihap_eval.game.rules.GameConfig
    operators: str         #: "people" | "simulated operators" | "unknown"
    outcome: str = "completed"
    git_revision: str = ""


def find_bags(root: Path) -> list[Path]:
    """``root`` if it is a bag, else every bag folder below it (sorted)."""
    root = Path(root)
    if (root / "metadata.yaml").is_file():
        return [root]
    return sorted(p.parent for p in root.rglob("metadata.yaml"))


def trials_in_bag(bag: Path) -> tuple[list[BagTrial], str | None]:
    """The trials of one bag, or why it holds none the game analysis can use."""

    data = read_custom_data(bag)
    operators = data.get(OPERATORS_KEY, "unknown")
    try:
        if STATION_KEY in data:
            m = json.loads(data[STATION_KEY])
            cfg = GameConfig.from_mapping(m["game_config"])
            return [BagTrial(bag, str(m["subject"]), str(m["condition"]), cfg.scene, int(m["trial"]),
                             int(m["game_trial"]), int(m["seed"]), cfg, m.get("operators", operators),
                             str(m.get("outcome", "unknown")), str(m.get("git_revision", "")))], None
        if PLANS_KEY in data:
            plans = json.loads(data[PLANS_KEY])
            c = json.loads(data.get(CONFIG_KEY, "{}"))
            out = []
            for p in plans:
                kw = {k: float(v) for k, v in c.items() if v is not None}
                cfg = GameConfig(scene=p["scene"], **kw)
                out.append(BagTrial(bag, str(p["subject"]), str(p["feedback"]), cfg.scene, int(p["trial"]),
                                    int(p["index"]), int(p["seed"]), cfg, operators))
            return out, None
    except (KeyError, TypeError, ValueError, GameError) as exc:
        return [], f"unreadable game metadata: {exc}"
    return [], "no game metadata (bihap.station.trial or bihap.game.plans)"


def analyse_recorded_trials(root: Path) -> dict:
    """Rows (one per scored trial), skipped trials and bags, and who the operators were."""

    rows: list[dict] = []
    skipped: list[dict] = []
    bags = find_bags(root)
    for bag in bags:
        trials, why = trials_in_bag(bag)
        if why:
            skipped.append({"bag": str(bag), "reason": why})
            continue
        topics = None
        for t in trials:
            if t.outcome != "completed":
                skipped.append({"bag": str(bag), "subject": t.subject, "trial": t.trial,
                                "reason": f"trial {t.outcome}"})
                continue
            if topics is None:
                topics = read_game_topics(bag)
            r = replay_trial(topics, t.game_trial, t.config, t.seed)
            if not r["finished"]:
                skipped.append({"bag": str(bag), "subject": t.subject, "trial": t.trial,
                                "reason": "the trial's final score is not in the bag"})
                continue
            r.pop("t0_ns")
            rows.append({"scene": t.scene, "subject": t.subject, "feedback": t.feedback, "trial": t.trial,
                         "seed": t.seed, **r, "operators": t.operators, "bag": str(bag),
                         "git_revision": t.git_revision,
                         "trial_duration_s": t.config.trial_duration, "warmup_s": t.config.warmup})
    return {"rows": rows, "skipped": skipped, "bags": len(bags),
            "operators": sorted({r["operators"] for r in rows})}


def operators_label(kinds: list[str]) -> str:
    """``people``, ``simulated operators``, or both, as a report says it."""
    if not kinds:
        return "no trials"
    return " and ".join(kinds)


__all__ = ["BagTrial", "analyse_recorded_trials", "find_bags", "operators_label", "trials_in_bag"]
