"""Parameters of ``sim_node``: the table (names, defaults, ranges, meaning) and the pure
function turning their values into :class:`SimNodeConfig` (rclpy-free).

Units: seconds for periods and timeouts (wall clock), rad for yaws.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param

from .hand_sim import CONTROL_DT

MODES = ("realtime", "lockstep")
_MAX_INT = 2**31 - 1

PARAMETERS: tuple[Param, ...] = (
    Param("mode", "lockstep",
          "realtime: wall-clock timer, ZOH command; lockstep: wait for the command answering each step",
          read_only=True),
    Param("seed", 0, "seed of the first reset; later resets use seed+1, seed+2, ...", 0, _MAX_INT),
    Param("control_period", CONTROL_DT,
          "realtime mode: wall-clock period of the step timer (s); physics always advances 0.04 s a step",
          0.005, 1.0, read_only=True),
    Param("lockstep_timeout", 1.0,
          "lockstep: wait this long (s, wall clock) for the command answering a step, then step with the last one",
          0.001, 60.0, read_only=True),
    Param("reset_on_drop", False, "reset (next seed) when the cube falls off the palm"),
    Param("initial_yaw", float("nan"), "initial cube yaw at each reset (rad); NaN: drawn from the seeded RNG"),
    Param("max_steps", 0, "lockstep: stop stepping after this many steps (0 = unlimited)", 0, _MAX_INT),
    Param("wait_for_commander", True,
          "lockstep: do not publish the first observation before a commander is matched"),
    Param("command_timeout", 0.5,
          "realtime: no valid command for this long makes /diagnostics WARN with its age (s); "
          "the sim keeps holding the last command", 0.01, 60.0),
)


@dataclass(frozen=True)
class SimNodeConfig:
    """``sim_node``'s start-up configuration (see :data:`PARAMETERS` for each field's meaning).

    ``initial_yaw`` is None for "drawn from the seeded RNG" (the parameter's NaN).
    """

    mode: str = "lockstep"
    seed: int = 0
    control_period: float = CONTROL_DT
    lockstep_timeout: float = 1.0
    reset_on_drop: bool = False
    initial_yaw: float | None = None
    max_steps: int = 0
    wait_for_commander: bool = True
    command_timeout: float = 0.5


def check_initial_yaw(value: float) -> None:
    """ValueError unless ``value`` is a finite yaw (rad) or NaN."""
    if math.isinf(float(value)):
        raise ValueError(f"initial_yaw = {value}: allowed a finite yaw (rad), or NaN for a seeded random one")


def sim_node_config(values: Mapping[str, Any]) -> SimNodeConfig:
    """The :class:`SimNodeConfig` of the parameter ``values`` (name -> value); ValueError naming
    the parameter for a mode outside :data:`MODES` or an infinite ``initial_yaw`` (the ranges
    are rclpy's to check)."""
    mode = str(values["mode"])
    if mode not in MODES:
        raise ValueError(f"parameter mode must be one of {MODES}, got {mode!r}")
    check_initial_yaw(values["initial_yaw"])
    yaw = float(values["initial_yaw"])
    return SimNodeConfig(
        mode=mode, seed=int(values["seed"]), control_period=float(values["control_period"]),
        lockstep_timeout=float(values["lockstep_timeout"]), reset_on_drop=bool(values["reset_on_drop"]),
        initial_yaw=None if math.isnan(yaw) else yaw, max_steps=int(values["max_steps"]),
        wait_for_commander=bool(values["wait_for_commander"]), command_timeout=float(values["command_timeout"]))
