"""Parameters of ``policy_node``: the table (names, defaults, ranges, meaning) and the pure
function turning their values into :class:`PolicyNodeConfig` (rclpy-free).

Units: seconds (``target_timeout`` on the message stamps' clock, ``target_wait`` wall clock).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param

PARAMETERS: tuple[Param, ...] = (
    Param("checkpoint", "", "policy.pt, training checkpoint or train_sb3.py model (.zip) to load; "
          "empty: the shipped policy", read_only=True),
    Param("torch_threads", 1, "torch intra-op threads for inference (1 keeps latency flat on a busy machine)",
          1, 16, read_only=True),
    Param("target_timeout", 0.5, "EF_t targets older than this (s) before the observation are stale", 0.0, 60.0),
    Param("wait_for_target", False, "lockstep: hold an observation until a target stamped at or after it arrives"),
    Param("target_wait", 2.0, "with wait_for_target: longest wall-clock wait (s) before using the sim's goal "
          "(above the reference generator's 0.5 s late-reader resend at a lockstep graph's start)", 0.0, 10.0),
)


@dataclass(frozen=True)
class PolicyNodeConfig:
    """``policy_node``'s start-up configuration (see :data:`PARAMETERS`).

    ``checkpoint`` is None for the shipped policy (the parameter's empty string).
    """

    checkpoint: str | None = None
    torch_threads: int = 1
    target_timeout: float = 0.5
    wait_for_target: bool = False
    target_wait: float = 2.0


def policy_node_config(values: Mapping[str, Any]) -> PolicyNodeConfig:
    """The :class:`PolicyNodeConfig` of the parameter ``values`` (name -> value; ranges are
    rclpy's to check)."""
    return PolicyNodeConfig(checkpoint=str(values["checkpoint"]) or None, torch_threads=int(values["torch_threads"]),
                            target_timeout=float(values["target_timeout"]),
                            wait_for_target=bool(values["wait_for_target"]), target_wait=float(values["target_wait"]))
