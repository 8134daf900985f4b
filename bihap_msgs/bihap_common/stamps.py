"""builtin_interfaces/Time conversions (rclpy-free: any object with ``sec`` and ``nanosec``).

Integer nanoseconds compare exactly (lockstep graphs match messages by equal stamps); float
seconds are for arithmetic and printing.
"""
from __future__ import annotations

from typing import Any

__all__ = ["observation_key", "stamp_to_ns", "stamp_to_seconds"]


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (or ``rosgraph_msgs/Clock.clock``) -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_to_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` -> float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def observation_key(msg: Any) -> tuple[int, int, int]:
    """(episode, step, stamp ns) of a ``bihap_msgs/HandObservation``: equal for the sim's re-sent
    copy of an unanswered observation 0 and for nothing else (every publish has its own tick)."""
    return int(msg.episode), int(msg.step), stamp_to_ns(msg.header.stamp)
