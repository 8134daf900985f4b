"""A node's parameters as one table, and the one rule for bad parameters.

A node lists its parameters once, as a tuple of :class:`Param` (name, default, description,
optional range, read-only flag), declares them all with :func:`declare_parameters` and turns
the returned ``{name: value}`` into its config dataclass with a pure (rclpy-free) function.

Bad parameters (rclpy's range, type and uninitialised-parameter errors are
``rclpy.exceptions.ParameterException``\\ s; a core's validation raises ``ValueError``) stop
the node at start-up with exactly one line on stderr and exit code 2
(:func:`exit_bad_parameters`; :func:`bihap_common.node_main.run_node` does it for a node)::

    device_bridge: invalid parameters: torque_limit = 5.0: outside the allowed range [0.0, 0.2]
    device_bridge: invalid parameters: torque_limit = 'abc' (string): wrong type, allowed: double in [0, 0.2]
    sim_node: invalid parameters: control_period = 'abc' (string): wrong type, allowed: double

Everything here but :meth:`Param.descriptor` and :func:`declare_parameters` is rclpy-free.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.node import Node

__all__ = ["Param", "declare_parameters", "allowed_texts", "parameter_error_line", "exit_bad_parameters",
           "EXIT_BAD_PARAMETERS"]

EXIT_BAD_PARAMETERS = 2

_RANGE = re.compile(r"Invalid parameter value \((.*)\) for parameter\. Reason: (.*): (\S+)")
_TYPE = re.compile(r"Trying to set parameter '(.*)' to '(.*)' of type '(\w+)', expecting type '(\w+)': .*")


@dataclass(frozen=True)
class Param:
    """One ROS parameter of a node.

    Attributes:
        name: the parameter name.
        default: its default; its Python type is the parameter's type (float -> double,
            int -> integer, bool, str, list).
        description: what it means, with its unit (the descriptor's description).
        min, max: the allowed range (both or neither), inclusive; a
            ``FloatingPointRange`` (step 0) for a float default, an ``IntegerRange`` (step 1)
            for an int one. rclpy rejects a value outside it (NaN included).
        read_only: the descriptor's ``read_only`` flag (no change after start-up).
        allowed: the allowed values as text for messages; default ``"[min:g, max:g]"`` when
            a range is given.
    """

    name: str
    default: Any
    description: str
    min: float | int | None = None
    max: float | int | None = None
    read_only: bool = False
    allowed: str | None = None

    def __post_init__(self) -> None:
        if (self.min is None) != (self.max is None):
            raise ValueError(f"parameter {self.name}: give both min and max, or neither")

    @property
    def has_range(self) -> bool:
        """A range is given and the default's type can carry one (float or int, not bool)."""
        return self.min is not None and isinstance(self.default, (int, float)) and not isinstance(self.default, bool)

    def allowed_text(self) -> str | None:
        """``allowed``, else ``"[min:g, max:g]"`` when ranged, else None."""
        if self.allowed is not None:
            return self.allowed
        return f"[{self.min:g}, {self.max:g}]" if self.min is not None else None

    def descriptor(self) -> ParameterDescriptor:
        """The ``rcl_interfaces/ParameterDescriptor`` (description, read_only, range)."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor  # noqa: PLC0415 - lazy: rclpy-free at import time

        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.has_range and isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(self.min), to_value=float(self.max),
                                                         step=0.0)]
        elif self.has_range:
            d.integer_range = [IntegerRange(from_value=int(self.min), to_value=int(self.max), step=1)]
        return d


def declare_parameters(node: Node, table: Iterable[Param]) -> dict[str, Any]:
    """Declare every entry of ``table`` on ``node`` (with its descriptor); ``{name: value}``.

    Raises ``rclpy.exceptions.ParameterException`` for an override of the wrong type or
    outside the range (see :func:`parameter_error_line`).
    """
    values: dict[str, Any] = {}
    for p in table:
        node.declare_parameter(p.name, p.default, p.descriptor())
        values[p.name] = node.get_parameter(p.name).value
    return values


def allowed_texts(table: Iterable[Param]) -> dict[str, str]:
    """``{name: allowed text}`` of the entries that have one (for :func:`parameter_error_line`)."""
    return {p.name: t for p in table if (t := p.allowed_text()) is not None}


def parameter_error_line(exc: BaseException, allowed: Mapping[str, str] | None = None) -> str:
    """One line for a bad parameter: rclpy's range and type messages rephrased to
    ``name = value: why, allowed ...``; any other message (a core's ValueError) as it is, on one line.

    ``allowed`` (name -> text, e.g. ``"[0.0, 0.2]"``) completes type errors, where rclpy names
    only the expected type.
    """
    text = " ".join(str(exc).split())
    m = _RANGE.fullmatch(text)
    if m:
        value, reason, name = m.groups()
        r = re.search(r"Min: (\S+), Max: (\S+), value", reason)
        return f"{name} = {value}: " + (f"outside the allowed range [{r[1]}, {r[2]}]" if r else reason)
    m = _TYPE.fullmatch(text)
    if m:
        name, value, got, want = m.groups()
        extra = f" in {allowed[name]}" if allowed and name in allowed else ""
        return f"{name} = {value!r} ({got.lower()}): wrong type, allowed: {want.lower()}{extra}"
    return text


def exit_bad_parameters(node_name: str, exc: BaseException, allowed: Mapping[str, str] | None = None) -> int:
    """Print ``<node_name>: invalid parameters: <line>`` to stderr; return the exit code (2)."""
    print(f"{node_name}: invalid parameters: {parameter_error_line(exc, allowed)}", file=sys.stderr, flush=True)
    return EXIT_BAD_PARAMETERS
