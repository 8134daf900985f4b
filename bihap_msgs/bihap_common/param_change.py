"""Run-time parameter changes checked against a node's pure configuration function (rclpy-free).

A node keeps its parameter values in a dict (``declare_parameters`` returns it) and builds its
validated configuration from it with a pure function (ValueError naming the parameter); a
change is accepted only when the merged values still build::

    def _validate(self, params):          # add_on_set_parameters_callback
        reason = change_error(self._values, params, game_node_config)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params):             # add_post_set_parameters_callback
        self._values = merged(self._values, params)

``params`` are anything with ``.name`` and ``.value`` (``rclpy.parameter.Parameter``).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["merged", "change_error"]


def merged(values: Mapping[str, Any], params: Iterable[Any]) -> dict[str, Any]:
    """``values`` with the new ``.value`` of each known parameter in ``params`` (others ignored)."""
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
