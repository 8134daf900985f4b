"""bihap_common.serialized_stamped.StampedTailReader reads what rclpy serialises."""
from __future__ import annotations

import random

import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.serialization import serialize_message

from bihap_common.serialized_stamped import StampedTailReader


@pytest.mark.parametrize("frame_id", ["", "a", "abc", "bihap_device_origin"])
def test_a_pose_reads_back_its_stamp_and_orientation(frame_id: str):
    reader = StampedTailReader(7)
    rng = random.Random(3)
    for _ in range(50):
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randrange(2**31), rng.randrange(10**9)
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z, q.x, q.y, q.z, q.w = (rng.uniform(-2, 2) for _ in range(7))
        sec, ns, v = reader.read(serialize_message(msg))
        assert (sec, ns) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert v == (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


def test_a_wrench_reads_back_its_torque():
    msg = WrenchStamped()
    msg.header.frame_id = "device_z"
    msg.wrench.torque.z = -0.0123
    msg.wrench.force.x = 4.0
    _sec, _ns, v = StampedTailReader(6).read(serialize_message(msg))
    assert v[0] == 4.0 and v[5] == -0.0123


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00" + bytes(20), b"\x01\x00\x00\x00" + bytes(80)])
def test_bytes_that_cannot_hold_the_message_are_refused(data: bytes):
    with pytest.raises(ValueError, match="not a little-endian CDR message"):
        StampedTailReader(7).read(data)
