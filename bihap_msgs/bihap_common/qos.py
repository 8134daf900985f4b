"""QoS profiles shared by the nodes (rclpy imported lazily: the module stays importable without ROS).

:func:`recorded_stream_qos` is for the writers of streams a bag must keep whole in the lockstep
graphs (observations, poses, commands, targets, scores). A reliable writer keeps only ``depth``
samples for a reader that has not acknowledged them: with depth 10 a recorder that stalled for
50 ms (writing a chunk) lost 22 consecutive observations of a policy-tracking test once the graph
ran at ~230 steps/s. 1000 samples are 4 s of a 250 steps/s loop (an observation is ~1 kB).
"""
from __future__ import annotations

__all__ = ["RECORDED_STREAM_DEPTH", "recorded_stream_qos"]

RECORDED_STREAM_DEPTH = 1000
"""History depth (samples) of a recorded stream's writer."""


def recorded_stream_qos(depth: int = RECORDED_STREAM_DEPTH) -> object:
    """Reliable, volatile, keep-last ``depth``: a ``rclpy.qos.QoSProfile``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST)
