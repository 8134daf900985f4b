"""Publishing a stamped message as CDR bytes re-packed in place (rclpy-free).

The bridge's link thread publishes EF_t at the IMU's 200 Hz, and the IMU and torque-sensor
streams (up to 500 Hz) while someone listens. Through rclpy each publish first sets the
message's fields (Python property setters with type and range checks) and then converts the
whole message from Python and serialises it (~17-26 us for a PoseStamped on this machine's 2
cores, warm); ``Publisher.publish`` also takes the serialised bytes, which skip both steps
(~11 us). A :class:`SerializedStamped` holds one message serialised once (by the node, with
``rclpy.serialization.serialize_message``) and packs what changes — the header's stamp and the
message's trailing run of float64 fields (pose, wrench, orientation + covariances + vectors) —
into that buffer with one ``struct.pack_into`` each.

Layout (little-endian CDR, what rmw_cyclonedds and rmw_fastrtps write): a 4-byte encapsulation
header ``00 01 00 00``, then ``header.stamp.sec`` (int32) at offset 4 and
``header.stamp.nanosec`` (uint32) at 8, the frame id string, padding to 8 bytes, and the
float64 fields, the last ``n_doubles`` of which end the buffer. :meth:`SerializedStamped.check`
(run by the node at start-up, reading the packed bytes back with ``deserialize_message``, and
in the unit tests) proves that the layout holds for the message type at hand.
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

CDR_LITTLE_ENDIAN = b"\x00\x01"
"""The encapsulation kind of little-endian plain CDR (the first two bytes)."""
_STAMP = struct.Struct("<iI")
_STAMP_OFFSET = 4


class SerializedStamped:
    """One stamped message's CDR bytes, with its stamp and trailing float64 fields re-packable.

    Args:
        template: the message serialised once (``serialize_message(msg)``), with every field
            that does not change (the frame id) already set.
        n_doubles: how many float64 fields end the message (PoseStamped 7: position, orientation;
            WrenchStamped 6: force, torque; Imu 37: orientation, its covariance, angular velocity,
            its covariance, linear acceleration, its covariance).
    """

    def __init__(self, template: bytes, n_doubles: int) -> None:
        if template[:2] != CDR_LITTLE_ENDIAN:
            raise ValueError(f"not little-endian CDR: encapsulation {template[:4].hex()}")
        self._tail = struct.Struct(f"<{n_doubles}d")
        self._tail_offset = len(template) - self._tail.size
        if self._tail_offset < _STAMP_OFFSET + _STAMP.size:
            raise ValueError(f"{len(template)} bytes cannot hold a stamp and {n_doubles} float64 fields")
        self._buf = bytearray(template)
        self.n_doubles = n_doubles

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        """The message's bytes with this stamp (s, ns) and these trailing float64 values."""
        buf = self._buf
        _STAMP.pack_into(buf, _STAMP_OFFSET, sec, nanosec)
        self._tail.pack_into(buf, self._tail_offset, *values)
        return bytes(buf)

    def tail(self) -> tuple[float, ...]:
        """The trailing float64 values now in the buffer."""
        return self._tail.unpack_from(self._buf, self._tail_offset)

    def check(self, agrees: Callable[[bytes, int, int, Sequence[float]], bool], sec: int = 1_797_000_000,
              nanosec: int = 123_456_789, values: Sequence[float] | None = None) -> None:
        """Raise RuntimeError unless ``agrees(data, sec, nanosec, values)`` — e.g. the message
        ``data`` deserialises to equals the one filled with these values through rclpy — for
        :meth:`pack`'s bytes of these values; the buffer is left as it was. (Compare messages,
        not bytes: the rmw leaves alignment padding uninitialised.)"""
        before = bytes(self._buf)
        values = list(values) if values is not None else [0.5 + 0.25 * i for i in range(self.n_doubles)]
        try:
            ours = self.pack(sec, nanosec, values)
            ok = agrees(ours, sec, nanosec, values)
        finally:
            self._buf[:] = before
        if not ok:
            raise RuntimeError(f"CDR layout differs from the rmw's serialisation: {ours.hex()} does not read back "
                               f"as stamp {sec}.{nanosec:09d} with the values {values}")
