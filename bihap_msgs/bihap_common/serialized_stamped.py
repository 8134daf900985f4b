"""Publishing a stamped message as CDR bytes re-packed in place (rclpy-free).

The bridge's link thread publishes EF_t at the IMU's 200 Hz, and the IMU and torque-sensor
streams (up to 500 Hz) while someone listens; the feedback node answers every object pose with
a command. Through rclpy each publish first sets the message's fields (Python property setters
with type and range checks) and then converts the whole message from Python and serialises it
(~17-26 us for a PoseStamped on this machine's 2 cores, warm; ~50 us for a FeedbackCommand with
its nested TaskState, loaded); ``Publisher.publish`` also takes the serialised bytes, which skip
both steps (~11 us). A :class:`SerializedStamped` holds one message serialised once (by the
node, with ``rclpy.serialization.serialize_message``) and packs what changes — the header's
stamp and the run of fixed-size fields that ends the message (a pose, a wrench, an Imu's
vectors and covariances; a FeedbackCommand's three float64 and its uint8 state) — into that
buffer with one ``struct.pack_into`` each.

Layout (little-endian CDR, what rmw_cyclonedds and rmw_fastrtps write): a 4-byte encapsulation
header ``00 01 00 00``, then ``header.stamp.sec`` (int32) at offset 4 and
``header.stamp.nanosec`` (uint32) at 8, the frame id string, padding, and the fixed-size tail
fields, which end the buffer (CDR pads between fields, never after the last). Where the tail
starts is the template's length less the tail's size, so a tail whose first field needs more
alignment than the padding before it gives is caught by :meth:`SerializedStamped.check` (run by
a node at start-up, reading the packed bytes back with ``deserialize_message``, and in the unit
tests), which proves that the layout holds for the message type at hand.

The same layout read the other way: :class:`StampedTailReader` takes a received message's
bytes (a ``raw=True`` subscription) and returns its stamp and its tail fields with two
``struct.unpack_from``, for a subscriber that needs only those (the game's lockstep
conductor reads the yaw of 8 EF_t samples a step this way; a deserialised message costs
a Python object per nested field).
"""
from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

CDR_LITTLE_ENDIAN = b"\x00\x01"
"""The encapsulation kind of little-endian plain CDR (the first two bytes)."""
_STAMP = struct.Struct("<iI")
_STAMP_AND_LENGTH = struct.Struct("<iII")  # the stamp, then the frame id's length (with its NUL)
_STAMP_OFFSET = 4
#: CDR alignment of a tail's first field, by its struct code (bytes, relative to the CDR body)
_ALIGNMENT = {"d": 8, "q": 8, "Q": 8, "f": 4, "i": 4, "I": 4, "l": 4, "L": 4, "h": 2, "H": 2}


class SerializedStamped:
    """One stamped message's CDR bytes, with its stamp and its tail fields re-packable.

    Args:
        template: the message serialised once (``serialize_message(msg)``), with every field
            that does not change (the frame id) already set.
        tail: the fixed-size fields that end the message: how many float64 (PoseStamped 7:
            position, orientation; WrenchStamped 6: force, torque; Imu 37: orientation, its
            covariance, angular velocity, its covariance, linear acceleration, its covariance),
            or their :mod:`struct` format without a byte order (FeedbackCommand ``"3dB"``:
            torque, vibration amplitude and frequency, then the task state).
    """

    def __init__(self, template: bytes, tail: int | str) -> None:
        if template[:2] != CDR_LITTLE_ENDIAN:
            raise ValueError(f"not little-endian CDR: encapsulation {template[:4].hex()}")
        fmt = f"{tail}d" if isinstance(tail, int) else tail
        self._tail = struct.Struct("<" + fmt)
        self._tail_offset = len(template) - self._tail.size
        if self._tail_offset < _STAMP_OFFSET + _STAMP.size:
            raise ValueError(f"{len(template)} bytes cannot hold a stamp and the fields {fmt!r}")
        self._buf = bytearray(template)
        self.n_fields = len(self._tail.unpack_from(self._buf, self._tail_offset))
        self._all_doubles = fmt == f"{self.n_fields}d"

    def pack(self, sec: int, nanosec: int, values: Sequence[float]) -> bytes:
        """The message's bytes with this stamp (s, ns) and these tail values (in the tail's order)."""
        buf = self._buf
        _STAMP.pack_into(buf, _STAMP_OFFSET, sec, nanosec)
        self._tail.pack_into(buf, self._tail_offset, *values)
        return bytes(buf)

    def tail(self) -> tuple[float, ...]:
        """The tail values now in the buffer."""
        return self._tail.unpack_from(self._buf, self._tail_offset)

    def check(self, agrees: Callable[[bytes, int, int, Sequence[float]], bool], sec: int = 1_797_000_000,
              nanosec: int = 123_456_789, values: Sequence[float] | None = None) -> None:
        """Raise RuntimeError unless ``agrees(data, sec, nanosec, values)`` — e.g. the message
        ``data`` deserialises to equals the one filled with these values through rclpy — for
        :meth:`pack`'s bytes of these values (default for an all-float64 tail: 0.5, 0.75, ...);
        the buffer is left as it was. (Compare messages, not bytes: the rmw leaves alignment
        padding uninitialised.)"""
        if values is None:
            if not self._all_doubles:
                raise ValueError("check() needs values for a tail that is not all float64")
            values = [0.5 + 0.25 * i for i in range(self.n_fields)]
        before = bytes(self._buf)
        values = list(values)
        try:
            ours = self.pack(sec, nanosec, values)
            ok = agrees(ours, sec, nanosec, values)
        finally:
            self._buf[:] = before
        if not ok:
            raise RuntimeError(f"CDR layout differs from the rmw's serialisation: {ours.hex()} does not read back "
                               f"as stamp {sec}.{nanosec:09d} with the values {values}")


class StampedTailReader:
    """The stamp and the fixed-size tail fields of received CDR bytes (see the module).

    Args:
        tail: as :class:`SerializedStamped`'s (PoseStamped 7: position, orientation;
            FeedbackCommand ``"3dB"``); no padding inside it (the :mod:`struct` format as written).

    The tail is found from the frame id's length (the header is a stamp and a string), not from
    the end of the bytes: rmw_fastrtps pads a payload that crosses processes to a multiple of 4
    bytes without saying so in the encapsulation options (a FeedbackCommand, which ends in a
    uint8, arrives as 48 bytes where ``serialize_message`` gives 45), so the end-relative
    offset of the writer would read three bytes too far.

    :meth:`read` raises ValueError for bytes that are not little-endian CDR, too short to hold a
    stamp, the frame id and the tail, or longer than that by more than that padding (a caller
    drops and counts them).
    """

    def __init__(self, tail: int | str) -> None:
        fmt = f"{tail}d" if isinstance(tail, int) else tail
        self._tail = struct.Struct("<" + fmt)
        first = fmt.lstrip("0123456789")[:1]
        self._align = _ALIGNMENT.get(first, 1)
        self._min_len = _STAMP_OFFSET + _STAMP.size + 4 + self._tail.size  # (+ the frame id's length)

    def read(self, data: bytes) -> tuple[int, int, tuple[Any, ...]]:
        """``(sec, nanosec, tail values)`` of one message's bytes."""
        if data[:2] != CDR_LITTLE_ENDIAN or len(data) < self._min_len:
            raise ValueError(f"not a little-endian CDR message with a stamp and {self._tail.format!r}: "
                             f"{len(data)} bytes, encapsulation {bytes(data[:4]).hex()}")
        sec, nanosec, n = _STAMP_AND_LENGTH.unpack_from(data, _STAMP_OFFSET)
        body = _STAMP.size + 4 + n  # after the frame id, counted from the CDR body's start (byte 4)
        offset = _STAMP_OFFSET + -(-body // self._align) * self._align
        extra = len(data) - offset - self._tail.size
        if not 0 <= extra <= 3:
            raise ValueError(f"not a message with a stamp, a frame id of {n} bytes and {self._tail.format!r}: "
                             f"{len(data)} bytes")
        return sec, nanosec, self._tail.unpack_from(data, offset)


def checked_template(cls: type, tail: int | str, build: Callable[[str, int, int, Sequence[float]], Any],
                     frame_id: str = "", values: Sequence[float] | None = None) -> SerializedStamped:
    """A :class:`SerializedStamped` of message type ``cls`` with this frame id, checked through
    rclpy: ``build(frame_id, sec, nanosec, values)`` fills the same message field by field, and the
    packed bytes must deserialise to it (:meth:`SerializedStamped.check`; ``values`` as there).
    Raises RuntimeError when the layout does not hold."""
    from rclpy.serialization import deserialize_message, serialize_message  # noqa: PLC0415 - lazy: rclpy-free at import

    msg = cls()
    msg.header.frame_id = frame_id
    raw = SerializedStamped(serialize_message(msg), tail)
    raw.check(lambda data, sec, ns, v: deserialize_message(data, cls) == build(frame_id, sec, ns, v), values=values)
    return raw
