"""The house rule for bad node parameters in bihap_eval's nodes (rclpy-free): one line on stderr, exit 2.

A node catches ``(ValueError, rclpy.exceptions.ParameterException)`` around its construction
(rclpy's range, type and uninitialised-parameter errors are ``ParameterException``\\ s, not
``ValueError``\\ s) and returns :func:`exit_bad_parameters`. The line names the parameter,
its value and what is allowed, e.g.::

    recorder: invalid parameters: poll_period = 100.0: outside the allowed range [0.05, 10.0]
"""
from __future__ import annotations

import re
import sys

EXIT_BAD_PARAMETERS = 2


def parameter_error_line(exc: BaseException) -> str:
    """rclpy's range and type messages rephrased to ``name = value: why, allowed ...``; others as they are."""
    text = " ".join(str(exc).split())
    text = re.sub(r"^Invalid parameter value \((.*)\) for parameter\. Reason: Parameter (\S+) out of range\.? "
                  r"Min: (\S+), Max: (\S+), value: .*$", r"\2 = \1: outside the allowed range [\3, \4]", text)
    return re.sub(r"^Trying to set parameter '(.*)' to '(.*)' of type '(\w+)', expecting type '(\w+)': .*$",
                  lambda m: f"{m[1]} = '{m[2]}' ({m[3].lower()}): wrong type, allowed: {m[4].lower()}", text)


def exit_bad_parameters(node: str, exc: BaseException) -> int:
    """Print ``<node>: invalid parameters: <line>`` to stderr; the exit code (2)."""
    print(f"{node}: invalid parameters: {parameter_error_line(exc)}", file=sys.stderr, flush=True)
    return EXIT_BAD_PARAMETERS
