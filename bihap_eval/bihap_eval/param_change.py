"""Run-time parameter changes checked against a node's configuration builder (rclpy-free).

The game, simulated-operator and reference-generator nodes keep their parameter values in a
dict and build a validated configuration from it; a change is accepted only when the merged
values still build.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any


def merged(values: Mapping[str, Any], params: Iterable[Any]) -> dict[str, Any]:
    """``values`` with the new ``.value`` of each known parameter in ``params``."""
    out = dict(values)
    for p in params:
        if p.name in out:
            out[p.name] = p.value
    return out


def change_error(values: Mapping[str, Any], params: Iterable[Any], build: Callable[[dict], Any]) -> str | None:
    """Why ``params`` would make an invalid configuration (``build`` raised ValueError), or None."""
    try:
        build(merged(values, params))
    except ValueError as exc:
        return str(exc)
    return None
