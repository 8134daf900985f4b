"""bihap_common.serialized_stamped with a tail that is not all float64 (the feedback command)."""
from __future__ import annotations

import random

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from bihap_common.serialized_stamped import SerializedStamped, checked_template
from bihap_msgs.msg import FeedbackCommand, TaskState


def _command(frame_id: str, sec: int, nanosec: int, v) -> FeedbackCommand:
    cmd = FeedbackCommand()
    cmd.header.frame_id, cmd.header.stamp.sec, cmd.header.stamp.nanosec = frame_id, sec, nanosec
    cmd.torque, cmd.vibration_amplitude, cmd.vibration_frequency = v[0], v[1], v[2]
    cmd.task_state = TaskState(state=v[3])
    return cmd


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "device_z"])
def test_a_feedback_command_packs_to_what_rclpy_reads_back(frame_id: str):
    raw = checked_template(FeedbackCommand, "3dB", _command, frame_id, values=(0.01, 0.5, 125.0, 3))
    rng = random.Random(7)
    for _ in range(50):
        sec, ns = rng.randrange(2**31), rng.randrange(10**9)
        v = (rng.uniform(-0.05, 0.05), rng.random(), rng.uniform(0, 250), rng.randrange(6))
        got = deserialize_message(raw.pack(sec, ns, v), FeedbackCommand)
        assert got == _command(frame_id, sec, ns, v)


def test_a_tail_without_its_last_field_is_caught():
    template = serialize_message(FeedbackCommand())
    raw = SerializedStamped(template, "3d")  # the uint8 state left out: the doubles land one byte late
    with pytest.raises(RuntimeError, match="does not read back"):
        raw.check(lambda data, sec, ns, v: deserialize_message(data, FeedbackCommand) == _command(
            "", sec, ns, (*v, 0)))


def test_check_needs_values_when_the_tail_is_not_all_float64():
    raw = SerializedStamped(serialize_message(FeedbackCommand()), "3dB")
    with pytest.raises(ValueError, match="needs values"):
        raw.check(lambda *a: True)
