"""Parameters of the ``game`` node (rclpy-free): the table and the pure function turning their
values into :class:`GameNodeConfig`.

Every field of :class:`bihap_eval.game.rules.GameConfig` (defaults: GameConfig's) plus the
node's own ``trial``, ``seed``, ``trigger``, ``rate``, ``input_timeout``,
``goal_republish_period``, ``exit_on_finish``, ``frame_id``. Units: s, rad, Hz.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from bihap_common.params import Param

from .rules import FIT_TOLERANCE_RAD, SCENES, GameConfig

__all__ = ["PARAMETERS", "TRIGGERS", "GAME_KEYS", "GameNodeConfig", "game_node_config"]

#: pose: one step per object pose (lockstep); timer: steps at ``rate`` on the node clock
TRIGGERS: tuple[str, ...] = ("pose", "timer")
_MAX_INT = 2**31 - 1
_D = GameConfig()

PARAMETERS: tuple[Param, ...] = (
    # the game's fields first (their defaults are GameConfig's)
    Param("scene", _D.scene, "target schedule, one of: " + ", ".join(SCENES)),
    Param("trial", 0, "trial index (reported in GameScore.trial)", 0, _MAX_INT),
    Param("seed", 0, "seed of the target schedule", 0, _MAX_INT),
    Param("trial_duration", _D.trial_duration, "scored length of the trial (s)", 0.04, 86400.0),
    Param("warmup", _D.warmup, "unscored lead-in with the goal at the start goal (s)", 0.0, 3600.0),
    Param("theta_s", _D.theta_s, "WHITE region: |e| < theta_s (rad)", 1e-4, 1.0),
    Param("theta_n", _D.theta_n, "BLUE region: |e| < theta_n (rad)", 1e-4, 1.0),
    Param("fit_tolerance", FIT_TOLERANCE_RAD, "fit band of Eq. 10: a point when |e| <= this (rad; 1.6 deg)",
          1e-4, 1.0),
    Param("hold_time", _D.hold_time, "hold within the fit band that completes a target (s)", 0.0, 600.0),
    Param("center", _D.center, "centre of the target schedule (rad)", -math.pi, math.pi),
    Param("target_range", _D.target_range, "discrete: targets within center +- this (rad)", 0.0, math.pi / 2),
    Param("min_jump", _D.min_jump, "discrete: smallest jump between targets (rad)", 0.0, math.pi),
    Param("max_jump", _D.max_jump, "discrete: largest jump between targets (rad)", 1e-4, math.pi),
    Param("target_timeout", _D.target_timeout, "discrete: next target after this long without completion (s); "
          "0 = never", 0.0, 86400.0),
    Param("continuous_amplitude", _D.continuous_amplitude, "continuous: bound of |target - center| (rad)",
          0.0, math.pi / 2),
    Param("continuous_frequency", _D.continuous_frequency, "continuous: frequency of the slowest sine (Hz)",
          0.0, 10.0),
    # the node's own
    Param("trigger", "pose", "pose: one step per object pose (lockstep); timer: steps at 'rate'; one of: "
          + ", ".join(TRIGGERS), read_only=True),
    Param("rate", 25.0, "trigger=timer: control rate on the node clock (Hz)", 0.1, 1000.0),
    Param("input_timeout", 0.2, "trigger=timer: a pose older than this gives a step without a point (s)",
          0.001, 10.0),
    Param("goal_republish_period", 0.5, "re-send the goal this often (s, steady clock); 0 = only per step",
          0.0, 60.0),
    Param("exit_on_finish", False, "exit with code 0 once the trial is finished and the final score is acked"),
    Param("frame_id", "world", "header.frame_id of the goal and score"),
)

#: parameters whose change restarts the trial
GAME_KEYS: frozenset[str] = frozenset(("scene", "trial", "seed", *(f.name for f in fields(GameConfig))))


@dataclass(frozen=True)
class GameNodeConfig:
    """The ``game`` node's configuration (see :data:`PARAMETERS` for each field's meaning)."""

    game: GameConfig
    trial: int = 0
    seed: int = 0
    trigger: str = "pose"
    rate: float = 25.0
    input_timeout: float = 0.2
    goal_republish_period: float = 0.5
    exit_on_finish: bool = False
    frame_id: str = "world"


def game_node_config(values: Mapping[str, Any]) -> GameNodeConfig:
    """The :class:`GameNodeConfig` of the parameter ``values`` (name -> value).

    ValueError naming the parameter (:class:`~bihap_eval.game.rules.GameError` for the game's
    fields, e.g. ``theta_s`` >= ``theta_n``; a ``trigger`` outside :data:`TRIGGERS`; an empty
    ``frame_id``). The ranges are rclpy's to check.
    """
    game = GameConfig.from_mapping(values)   # GameError (a ValueError)
    if values["trigger"] not in TRIGGERS:
        raise ValueError(f"trigger must be one of {TRIGGERS}, got {values['trigger']!r}")
    if not isinstance(values["frame_id"], str) or not values["frame_id"]:
        raise ValueError("frame_id must be a non-empty string")
    return GameNodeConfig(game=game, trial=int(values["trial"]), seed=int(values["seed"]),
                          trigger=str(values["trigger"]), rate=float(values["rate"]),
                          input_timeout=float(values["input_timeout"]),
                          goal_republish_period=float(values["goal_republish_period"]),
                          exit_on_finish=bool(values["exit_on_finish"]), frame_id=values["frame_id"])
