"""SerializedStamped: the bridge's re-packed CDR bytes are what rclpy serialises and deserialises."""
from __future__ import annotations

import random
import struct

import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from bihap_common.serialized_stamped import SerializedStamped
from bihap_device.device_bridge import (
    IMU_DOUBLES,
    POSE_DOUBLES,
    WRENCH_DOUBLES,
    imu_message,
    pose_message,
    wrench_message,
)

CASES = [(PoseStamped, POSE_DOUBLES, pose_message), (WrenchStamped, WRENCH_DOUBLES, wrench_message),
         (Imu, IMU_DOUBLES, imu_message)]


def _template(cls, frame_id: str) -> bytes:
    msg = cls()
    msg.header.frame_id = frame_id
    return serialize_message(msg)


@pytest.mark.parametrize("cls,n,build", CASES, ids=[c[0].__name__ for c in CASES])
@pytest.mark.parametrize("frame_id", ["", "a", "bihap_device", "bihap_device_origin", "x" * 31])
def test_packed_bytes_equal_rclpys_serialisation_and_read_back(cls, n, build, frame_id) -> None:
    """Every frame-id length (the padding before the float64 fields changes with it), random
    stamps and values, the same buffer packed again and again (no value leaks between packs)."""
    raw = SerializedStamped(_template(cls, frame_id), n)
    raw.check(lambda data, sec, ns, v: deserialize_message(data, cls) == build(frame_id, sec, ns, v))
    rng = random.Random(7)
    for _ in range(50):
        sec, ns = rng.randrange(0, 2**31), rng.randrange(0, 10**9)
        values = [rng.uniform(-1e3, 1e3) for _ in range(n)]
        data = raw.pack(sec, ns, values)
        back = deserialize_message(data, cls)
        assert back == build(frame_id, sec, ns, values)
        assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, ns, frame_id)
        assert len(data) == len(serialize_message(back))
    assert list(raw.tail()) == values


def test_a_pose_reads_back_field_by_field() -> None:
    raw = SerializedStamped(_template(PoseStamped, "bihap_device_origin"), POSE_DOUBLES)
    back = deserialize_message(raw.pack(12, 34, (1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9)), PoseStamped)
    p, o = back.pose.position, back.pose.orientation
    assert (p.x, p.y, p.z, o.x, o.y, o.z, o.w) == (1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.9)


def test_check_catches_a_wrong_layout_and_leaves_the_buffer() -> None:
    template = _template(PoseStamped, "f")
    raw = SerializedStamped(template, WRENCH_DOUBLES)  # one double short: packs into the wrong place
    with pytest.raises(RuntimeError, match="CDR layout differs"):
        raw.check(lambda data, sec, ns, v: deserialize_message(data, PoseStamped) == pose_message(
            "f", sec, ns, [*v, 0.0]))  # values expected one field earlier than they land
    assert raw.tail() == struct.unpack_from(f"<{WRENCH_DOUBLES}d", template, len(template) - 8 * WRENCH_DOUBLES)


def test_rejects_big_endian_or_short_templates() -> None:
    template = bytearray(_template(PoseStamped, "f"))
    template[1] = 0x00  # encapsulation 00 00: big-endian CDR
    with pytest.raises(ValueError, match="not little-endian CDR"):
        SerializedStamped(bytes(template), POSE_DOUBLES)
    with pytest.raises(ValueError, match="cannot hold"):
        SerializedStamped(b"\x00\x01\x00\x00" + bytes(8), 2)


@pytest.mark.parametrize("frame_id", ["", "a", "bihap_feedback", "x" * 31])
def test_the_bridge_reads_a_feedback_commands_fields_from_its_bytes(frame_id) -> None:
    """The bridge takes /bihap/feedback/command as bytes (device_bridge.COMMAND_FIELDS): every
    frame-id length, the values rclpy serialised, read back exactly; bytes too short to be one are
    a ValueError (the node drops and counts them)."""
    from bihap_device.device_bridge import COMMAND_FIELDS  # noqa: PLC0415 - with the test's imports
    from bihap_msgs.msg import FeedbackCommand  # noqa: PLC0415

    msg = FeedbackCommand()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame_id, 5, 6
    msg.torque, msg.vibration_amplitude, msg.vibration_frequency = -0.0123, 0.75, 180.0
    msg.task_state.state = 3
    data = serialize_message(msg)
    # what another process's rmw_fastrtps delivers: the payload padded to a multiple of 4 bytes
    # (a FeedbackCommand ends in a uint8), the encapsulation options still 0
    padded = data + b"\0" * (-len(data) % 4)
    for raw in (data, padded):
        sec, ns, (torque, amplitude, frequency, state) = COMMAND_FIELDS.read(raw)
        assert (sec, ns, torque, amplitude, frequency, state) == (5, 6, -0.0123, 0.75, 180.0, 3)
    with pytest.raises(ValueError):
        COMMAND_FIELDS.read(data[:12])
    with pytest.raises(ValueError):  # longer than any padding: not this message
        COMMAND_FIELDS.read(data + b"\0" * 8)
