"""Parameters of the ``operator_station`` node (rclpy-free): the table and the pure function
turning their values into :class:`StationConfig`.

All read-only (the page changes the session, not these). Units: Hz, s, rad, bytes, N*m.
"""
from __future__ import annotations

import ipaddress
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param
from bihap_eval.game.rules import SCENES, GameConfig

from . import core
from .core import CONDITIONS, OPERATORS, Limits, StudySettings

__all__ = ["PARAMETERS", "DEFAULT_RECORD", "StationConfig", "station_config", "is_loopback"]

#: topics each trial records (the game's, the operator's and the feedback loop's)
DEFAULT_RECORD = [core.POSE_TOPIC, core.GOAL_TOPIC, core.SCORE_TOPIC, core.TARGET_TOPIC,
                  core.FEEDBACK_COMMAND_TOPIC, core.FEEDBACK_STATE_TOPIC, core.DEVICE_STATE_TOPIC,
                  "/bihap/device/torque_sensor", core.HAND_YAW_TOPIC, "/diagnostics"]

_G = GameConfig()


def _ro(name: str, default: Any, description: str, lo: float | None = None, hi: float | None = None) -> Param:
    return Param(name, default, description, lo, hi, read_only=True)


PARAMETERS: tuple[Param, ...] = (
    _ro("host", "127.0.0.1", "address to bind; a non-loopback one needs allow_remote"),
    _ro("port", 8765, "TCP port (0: any free port; the log line says which)", 0, 65535),
    _ro("allow_remote", False, "allow binding a non-loopback host (anyone on the network can play)"),
    _ro("display_rate", 30.0, "state pushes to each page per second (Hz)", 1.0, 120.0),
    _ro("target_rate", 50.0, "re-send the page's EF_t this often while the page is the source (Hz); "
        "0 = only on input", 0.0, 500.0),
    _ro("input_rate_limit", 100.0, "page inputs accepted per second, on average (Hz)", 1.0, 1000.0),
    _ro("input_burst", 20, "page inputs accepted in a burst", 1, 1000),
    _ro("max_message_bytes", 1024, "larger page messages are dropped (bytes)", 64, 65536),
    _ro("max_clients", 8, "open pages at most", 1, 64),
    _ro("yaw_limit", math.pi / 2, "|EF_t yaw| a page may ask for (rad)", 0.01, math.pi),
    _ro("initial_yaw", 0.0, "EF_t before any input (rad)", -math.pi / 2, math.pi / 2),
    _ro("device_present", False, "a device is the EF_t source even if no bridge is seen (display only)"),
    _ro("hand_topic", "", "with a device: publish the page's yaw here (std_msgs/Float64; the emulated "
        "device's /bihap/operator/hand_yaw); '' = display only"),
    _ro("frame_id", "bihap_device_origin", "header.frame_id of EF_t (the bridge's target frame)"),
    _ro("static_dir", "", "folder with index.html, station.js, station.css; '' = share/bihap_eval/station"),
    _ro("subject", "S01", "study: subject id (1-32 of A-Z a-z 0-9 _ -)"),
    _ro("condition", "on", "study: feedback on or off, one of: " + ", ".join(CONDITIONS)),
    _ro("scene", "discrete", "study: game scene, one of: " + ", ".join(SCENES)),
    _ro("trials", 5, "study: trials per session", 1, 100),
    _ro("trial_duration", _G.trial_duration, "study: scored length of a trial (s; the page can change it)",
        0.04, 3600.0),
    _ro("warmup", _G.warmup, "study: unscored lead-in of a trial (s)", 0.0, 600.0),
    _ro("countdown", 3.0, "study: countdown before a trial (s)", 0.0, 60.0),
    _ro("seed", 0, "study: trial k of a session has game seed seed + k - 1", 0, 2**31 - 1000),
    _ro("study_dir", "out/station", "study: folder of the trial bags"),
    _ro("operators", "people", "study: who plays, recorded in each trial's metadata ('simulated operators' "
        "when a script drives the page), one of: " + ", ".join(OPERATORS)),
    _ro("record_topics", list(DEFAULT_RECORD), "study: topic patterns each trial records"),
    _ro("game_node", "game", "name of the game node (its parameters start a trial)"),
    _ro("feedback_node", "feedback_node", "name of the feedback node (vibration off for feedback off)"),
    _ro("bridge_node", "device_bridge", "name of the device bridge (torque_limit 0 for feedback off)"),
    _ro("torque_range", 0.03, "torque gauge full scale (N*m)", 1e-4, 1.0),
)


def is_loopback(host: str) -> bool:
    """``host`` is a loopback name or address."""
    if host.lower() in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class StationConfig:
    """The station's start-up configuration: the page limits, the study settings and the game
    configuration its trials start from (the other parameters are read from the values)."""

    limits: Limits
    study: StudySettings
    game: GameConfig


def station_config(values: Mapping[str, Any]) -> StationConfig:
    """The :class:`StationConfig` of the parameter ``values`` (name -> value); ValueError for what
    the ranges cannot express (an empty or, without ``allow_remote``, non-loopback ``host``; a bad
    study setting or game field; an empty ``study_dir``; ``operators`` outside its choices)."""
    v = values
    if not v["host"]:
        raise ValueError("host must not be empty")
    if not is_loopback(v["host"]) and not v["allow_remote"]:
        raise ValueError(f"host {v['host']!r} is not a loopback address: anyone who can reach it could "
                         "drive the robot; set allow_remote:=true to allow it")
    settings = StudySettings(v["subject"], v["condition"], v["scene"], int(v["trials"]), float(v["trial_duration"]))
    settings.validate()
    game = GameConfig(scene=v["scene"], trial_duration=v["trial_duration"], warmup=v["warmup"])   # GameError
    if not v["study_dir"]:
        raise ValueError("study_dir must not be empty")
    if v["operators"] not in OPERATORS:
        raise ValueError(f"operators must be one of {OPERATORS}, got {v['operators']!r}")
    limits = Limits(max_message_bytes=int(v["max_message_bytes"]), yaw_limit=float(v["yaw_limit"]))
    return StationConfig(limits=limits, study=settings, game=game)
