"""Small pieces the experiments share: table cells and EF_t poses (rclpy-free)."""
from __future__ import annotations

import math
from typing import Any

from bihap_common.angles import yaw_to_quaternion


def fmt_cell(x: Any, digits: int = 4) -> str:
    """A Markdown table cell: ``x`` with ``digits`` decimals, an en dash for None or non-finite."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def with_interval(x: Any, interval: dict | None, digits: int = 4) -> str:
    """``x`` and, when ``interval`` (a :func:`bihap_eval.metrics.mean_interval` dict) has one,
    its 95 % interval and n: ``0.0500 [0.0450, 0.0550] n=20``."""
    text = fmt_cell(x, digits)
    if interval and interval.get("lo") is not None and interval.get("hi") is not None:
        text += f" [{fmt_cell(interval['lo'], digits)}, {fmt_cell(interval['hi'], digits)}] n={interval['n']}"
    return text


def fill_yaw_pose(msg: Any, stamp_ns: int, yaw: float, frame_id: str) -> Any:
    """``msg`` (a geometry_msgs/PoseStamped) set to a pure rotation by ``yaw`` (rad) about z,
    stamped ``stamp_ns`` (ns) in ``frame_id``; returns it."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = yaw_to_quaternion(float(yaw))
    return msg
