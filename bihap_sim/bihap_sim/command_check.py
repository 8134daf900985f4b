"""Validation of hand commands before they reach the simulation (rclpy-free)."""
from __future__ import annotations

import enum
import math
from collections.abc import Sequence

from bihap_sim.hand_sim import N_ACTIONS

#: Numerical tolerance on the [-1, 1] action range.
RANGE_TOLERANCE = 1e-6


class CommandCheck(enum.Enum):
    """Why a command is (not) acceptable."""

    OK = "ok"
    WRONG_LENGTH = f"action must have exactly {N_ACTIONS} values"
    NOT_FINITE = "action contains NaN or Inf"
    OUT_OF_RANGE = "action value outside [-1, 1]"


def check_command(action: Sequence[float]) -> CommandCheck:
    """Classify a raw action vector (normalised actuator targets)."""
    if len(action) != N_ACTIONS:
        return CommandCheck.WRONG_LENGTH
    if not all(math.isfinite(a) for a in action):
        return CommandCheck.NOT_FINITE
    if any(abs(a) > 1.0 + RANGE_TOLERANCE for a in action):
        return CommandCheck.OUT_OF_RANGE
    return CommandCheck.OK
