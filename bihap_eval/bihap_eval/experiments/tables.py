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


def fill_yaw_pose(msg: Any, stamp_ns: int, yaw: float, frame_id: str) -> Any:
    """``msg`` (a geometry_msgs/PoseStamped) set to a pure rotation by ``yaw`` (rad) about z,
    stamped ``stamp_ns`` (ns) in ``frame_id``; returns it."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = yaw_to_quaternion(float(yaw))
    return msg
