"""The house rule for bad node parameters (rclpy-free): one line on stderr, exit 2.

A node catches ``(ValueError, rclpy.exceptions.ParameterException)`` around its
construction (rclpy's range, type and uninitialised-parameter errors are
``ParameterException``\\ s, not ``ValueError``\\ s) and returns
``exit_bad_parameters(name, exc)``. The line names the parameter, its value and what is
allowed::

    device_bridge: invalid parameters: torque_limit = 5.0: outside the allowed range [0.0, 0.2]
    device_bridge: invalid parameters: torque_limit = 'abc' (string): wrong type, allowed: double in [0.0, 0.2]
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping

EXIT_BAD_PARAMETERS = 2

_RANGE = re.compile(r"Invalid parameter value \((.*)\) for parameter\. Reason: (.*): (\S+)")
_TYPE = re.compile(r"Trying to set parameter '(.*)' to '(.*)' of type '(\w+)', expecting type '(\w+)': .*")


def parameter_error_line(exc: BaseException, allowed: Mapping[str, str] | None = None) -> str:
    """One line for a bad parameter: rclpy's exceptions rephrased, a core's ValueError as is.

    ``allowed`` (name -> text, e.g. ``"[0.0, 0.2]"``) completes type errors, where rclpy
    names only the expected type.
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


def exit_bad_parameters(node: str, exc: BaseException, allowed: Mapping[str, str] | None = None) -> int:
    """Print the one line to stderr; the exit code (2)."""
    print(f"{node}: invalid parameters: {parameter_error_line(exc, allowed)}", file=sys.stderr, flush=True)
    return EXIT_BAD_PARAMETERS
