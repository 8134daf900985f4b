"""One way for every node to publish ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``.

Usage::

    self.diagnostics = DiagnosticsPublisher(self, hardware_id="mujoco")
    ...
    self.diagnostics.publish_status("bihap_sim: sim_node", WARN, "3 lockstep timeouts",
                                    {"steps": 120, "mode": "lockstep"})

or, for several statuses in one array::

    self.diagnostics.publish(self.diagnostics.status("bihap_device: link", OK, "up", values),
                             self.diagnostics.status("bihap_device: orientation", WARN, "gyro"))

Values are written as ``KeyValue(key, str(value))`` in the mapping's order; the array is
stamped with the node clock.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

__all__ = ["DiagnosticsPublisher", "OK", "WARN", "ERROR", "STALE", "TOPIC"]

OK: bytes = DiagnosticStatus.OK
WARN: bytes = DiagnosticStatus.WARN
ERROR: bytes = DiagnosticStatus.ERROR
STALE: bytes = DiagnosticStatus.STALE
TOPIC = "/diagnostics"


def _level(level: bytes | int) -> bytes:
    return bytes([level]) if isinstance(level, int) else level


class DiagnosticsPublisher:
    """A ``/diagnostics`` publisher (depth 10, reliable) of one node.

    Args:
        node: the node that owns the publisher.
        hardware_id: default ``hardware_id`` of the statuses it builds.
        topic: the topic (default ``/diagnostics``).
    """

    def __init__(self, node: Node, hardware_id: str = "", *, topic: str = TOPIC) -> None:
        self._node = node
        self.hardware_id = hardware_id
        self.publisher = node.create_publisher(DiagnosticArray, topic, 10)

    def status(self, name: str, level: bytes | int, message: str,
               values: Mapping[str, Any] | None = None, *, hardware_id: str | None = None) -> DiagnosticStatus:
        """One ``DiagnosticStatus``; ``level`` is OK/WARN/ERROR/STALE (bytes or int 0-3)."""
        st = DiagnosticStatus(name=name, hardware_id=self.hardware_id if hardware_id is None else hardware_id)
        st.level = _level(level)
        st.message = message
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in (values or {}).items()]
        return st

    def publish(self, *statuses: DiagnosticStatus) -> None:
        """Publish the statuses as one array stamped with the node clock's present time."""
        arr = DiagnosticArray(status=list(statuses))
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(arr)

    def publish_status(self, name: str, level: bytes | int, message: str,
                       values: Mapping[str, Any] | None = None, *, hardware_id: str | None = None) -> None:
        """Build one status and publish it alone."""
        self.publish(self.status(name, level, message, values, hardware_id=hardware_id))
