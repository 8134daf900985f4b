"""The feedback node reads the object pose and the fallback target from their CDR bytes."""
from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message

from bihap_feedback.feedback_node import _pose_bytes_yaw, _pose_yaw


def _pose(yaw: float, frame_id: str = "world", x: float = 0.1) -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = frame_id
    m.pose.position.x = x
    m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return m


@pytest.mark.parametrize("frame_id", ["", "w", "world", "bihap_device_origin", "x" * 30])
@pytest.mark.parametrize("yaw", [-3.0, -0.3, 0.0, 0.7, 3.1])
def test_the_yaw_of_a_poses_bytes_is_the_yaw_of_the_decoded_pose(frame_id, yaw):
    m = _pose(yaw, frame_id)
    assert _pose_bytes_yaw(serialize_message(m)) == pytest.approx(_pose_yaw(m), abs=1e-12)
    assert _pose_bytes_yaw(serialize_message(m)) == pytest.approx(yaw, abs=1e-9)


def test_non_finite_or_zero_poses_read_as_nan_and_short_bytes_raise():
    assert math.isnan(_pose_bytes_yaw(serialize_message(_pose(0.2, x=math.nan))))
    zero = _pose(0.0)
    zero.pose.orientation.w = 0.0
    assert math.isnan(_pose_bytes_yaw(serialize_message(zero)))
    with pytest.raises(ValueError):
        _pose_bytes_yaw(serialize_message(_pose(0.2))[:20])
