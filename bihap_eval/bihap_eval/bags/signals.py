"""Fast extraction of the evaluation signals from a bag (no rclpy).

The paper's metrics compare a desired and a measured signal:

- yaw tracking (policy tests, game): the goal yaw — from ``/bihap/task/goal``,
  else ``/bihap/end_effect_target`` (``geometry_msgs/PoseStamped``) — against the
  object yaw from ``/bihap/object/pose`` (rad, unwrapped, CCW positive about z);
- torque tracking (device tests): the commanded torque
  ``/bihap/feedback/command`` (``bihap_msgs/FeedbackCommand.torque``) against the
  measured reaction torque ``/bihap/device/torque_sensor``
  (``geometry_msgs/WrenchStamped.wrench.torque.z``), N·m.

Only the needed fields are decoded, straight from the little-endian CDR bytes at
offsets computed per message (the only variable-length part before them is
``header.frame_id``); anything else (big-endian data) goes through rosbags'
deserializer. Times are seconds, from the message header stamps (the sender's
clock, sim time in lockstep runs) or from the bag's receive timestamps.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bihap_common.angles import yaw_from_quaternion
from bihap_eval.bags.message_types import MessageTypes
from bihap_eval.bags.storage import BagMessage, BagReader

__all__ = [
    'Series',
    'TrackingPair',
    'BagSignals',
    'GOAL_TOPICS',
    'OBJECT_POSE_TOPIC',
    'TORQUE_COMMAND_TOPIC',
    'TORQUE_SENSOR_TOPIC',
    'extract_signals',
    'tracking_pairs',
    'wrap_angle',
    'zoh_resample',
]

OBJECT_POSE_TOPIC = '/bihap/object/pose'
GOAL_TOPICS = ('/bihap/task/goal', '/bihap/end_effect_target')
TORQUE_COMMAND_TOPIC = '/bihap/feedback/command'
TORQUE_SENSOR_TOPIC = '/bihap/device/torque_sensor'

_POSE = 'geometry_msgs/msg/PoseStamped'
_WRENCH = 'geometry_msgs/msg/WrenchStamped'
_FEEDBACK = 'bihap_msgs/msg/FeedbackCommand'

_U32 = struct.Struct('<I').unpack_from
_STAMP = struct.Struct('<iI').unpack_from
_QUAT = struct.Struct('<4d').unpack_from
_D = struct.Struct('<d').unpack_from


def wrap_angle(a: NDArray[np.float64] | float) -> NDArray[np.float64] | float:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Series:
    """One decoded signal.

    Attributes:
        topic: where it came from.
        t_header: header stamps (s); NaN where a stamp is zero (unset).
        t_receive: bag receive timestamps (s).
        value: the signal (rad or N·m).
        unit: unit of ``value``.
    """

    topic: str
    t_header: NDArray[np.float64]
    t_receive: NDArray[np.float64]
    value: NDArray[np.float64]
    unit: str

    def __len__(self) -> int:
        return int(self.value.size)

    def times(self, base: str) -> NDArray[np.float64]:
        """Sample times (s) in ``base`` ('header' or 'receive')."""
        if base == 'header':
            return self.t_header
        if base == 'receive':
            return self.t_receive
        raise ValueError(f"time base must be 'header' or 'receive', got {base!r}")

    def header_usable(self) -> bool:
        """All header stamps set."""
        return bool(self.value.size) and bool(np.all(np.isfinite(self.t_header)))


@dataclass
class BagSignals:
    """The signals a bag holds, keyed by name.

    Names: ``object_yaw``, ``goal_yaw`` (``/bihap/task/goal``), ``target_yaw``
    (``/bihap/end_effect_target``), ``torque_command``, ``torque_measured``.
    """

    series: dict[str, Series] = field(default_factory=dict)
    messages_decoded: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    truncated: bool = False


# ------------------------------------------------------------------ CDR decoders


def _header(data: bytes) -> tuple[float, int]:
    """Header stamp (s, NaN when zero) and the absolute offset of the first 8-aligned field."""
    sec, nsec = _STAMP(data, 4)
    slen = _U32(data, 12)[0]
    rel = 12 + slen  # offset after frame_id, relative to the CDR body (after 4-byte encapsulation)
    rel = (rel + 7) & ~7
    stamp = sec + nsec * 1e-9 if (sec or nsec) else math.nan
    return stamp, 4 + rel


def _pose_yaw(data: bytes) -> tuple[float, float]:
    stamp, off = _header(data)
    return stamp, yaw_from_quaternion(*_QUAT(data, off + 24))  # NaN (dropped) for a bad quaternion


def _wrench_torque_z(data: bytes) -> tuple[float, float]:
    stamp, off = _header(data)
    return stamp, _D(data, off + 40)[0]


def _feedback_torque(data: bytes) -> tuple[float, float]:
    stamp, off = _header(data)
    return stamp, _D(data, off)[0]


_FAST: dict[str, Callable[[bytes], tuple[float, float]]] = {
    _POSE: _pose_yaw,
    _WRENCH: _wrench_torque_z,
    _FEEDBACK: _feedback_torque,
}


def _slow(msgtype: str) -> Callable[[bytes], tuple[float, float]]:
    """Decoder through rosbags for data the fast path does not take (big-endian CDR)."""

    types = MessageTypes()
    types.info(msgtype)  # registers bihap types from the interface files
    deser = types.typestore.deserialize_cdr

    def stamp_of(msg: object) -> float:
        st = msg.header.stamp  # type: ignore[attr-defined]
        return st.sec + st.nanosec * 1e-9 if (st.sec or st.nanosec) else math.nan

    def dec(data: bytes) -> tuple[float, float]:
        m = deser(data, msgtype)
        if msgtype == _POSE:
            q = m.pose.orientation
            return stamp_of(m), yaw_from_quaternion(q.x, q.y, q.z, q.w)
        if msgtype == _WRENCH:
            return stamp_of(m), float(m.wrench.torque.z)
        return stamp_of(m), float(m.torque)

    return dec


_SPECS: dict[str, tuple[str, str, str]] = {
    # name: (topic, expected type, unit)
    'object_yaw': (OBJECT_POSE_TOPIC, _POSE, 'rad'),
    'goal_yaw': (GOAL_TOPICS[0], _POSE, 'rad'),
    'target_yaw': (GOAL_TOPICS[1], _POSE, 'rad'),
    'torque_command': (TORQUE_COMMAND_TOPIC, _FEEDBACK, 'N·m'),
    'torque_measured': (TORQUE_SENSOR_TOPIC, _WRENCH, 'N·m'),
}


def extract_signals(path: Path | str | Iterable[BagMessage], *, names: Iterable[str] | None = None) -> BagSignals:
    """Decode the evaluation signals a bag holds (one pass over the needed topics).

    Args:
        path: a bag directory / ``.mcap`` file, or an iterable of :class:`BagMessage`.
        names: the signals to extract (default all of ``BagSignals`` names).

    Returns:
        :class:`BagSignals`; yaw series are unwrapped. Messages that fail to decode
        or carry non-finite values are dropped and counted in ``dropped``.
    """
    want = list(names) if names is not None else list(_SPECS)
    unknown = [n for n in want if n not in _SPECS]
    if unknown:
        raise ValueError(f'unknown signal names {unknown}; known: {list(_SPECS)}')
    by_topic = {_SPECS[n][0]: n for n in want}
    out = BagSignals()
    reader: BagReader | None = None
    if isinstance(path, (str, Path)):
        reader = BagReader(path)
        messages: Iterable[BagMessage] = reader.messages(by_topic, ordered=False)
    else:
        messages = (m for m in path if m.topic in by_topic)
    cols: dict[str, tuple[list[float], list[float], list[float]]] = {n: ([], [], []) for n in want}
    decoders: dict[tuple[str, bool], Callable[[bytes], tuple[float, float]] | None] = {}
    dropped: dict[str, int] = {}
    n_total = 0
    for topic, msgtype, ts_ns, data in messages:
        name = by_topic[topic]
        n_total += 1
        try:
            little = data[1] == 1  # encapsulation CDR_LE = 0x0001; anything else: the slow path
            key = (msgtype, little)
            if key in decoders:
                dec = decoders[key]
            else:
                expected = _SPECS[name][1]
                dec = decoders[key] = (
                    None if msgtype != expected else (_FAST[msgtype] if little else _slow(msgtype))
                )
            if dec is None:
                k = f'{topic} (type {msgtype}, expected {_SPECS[name][1]})'
                dropped[k] = dropped.get(k, 0) + 1
                continue
            stamp, value = dec(data)
        except (struct.error, LookupError, ValueError, AttributeError) as err:
            k = f'{topic} ({type(err).__name__})'
            dropped[k] = dropped.get(k, 0) + 1
            continue
        if not math.isfinite(value):
            k = f'{topic} (non-finite)'
            dropped[k] = dropped.get(k, 0) + 1
            continue
        th, tr, v = cols[name]
        th.append(stamp)
        tr.append(ts_ns * 1e-9)
        v.append(value)
    for name, (th, tr, v) in cols.items():
        if not v:
            continue
        topic, _, unit = _SPECS[name]
        value = np.asarray(v, dtype=np.float64)
        t_header = np.asarray(th, dtype=np.float64)
        t_receive = np.asarray(tr, dtype=np.float64)
        # sort by the receive time (file order of a crash-truncated bag is receive order anyway)
        order = np.argsort(t_receive, kind='stable')
        value, t_header, t_receive = value[order], t_header[order], t_receive[order]
        if unit == 'rad':
            value = np.unwrap(value)
        out.series[name] = Series(topic, t_header, t_receive, value, unit)
    out.messages_decoded = n_total
    out.dropped = dropped
    out.truncated = bool(reader is not None and reader.truncated)
    return out


# ------------------------------------------------------------------ pairing


def zoh_resample(t_src: NDArray[np.float64], v_src: NDArray[np.float64],
                 t_dst: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
    """Zero-order hold: for each t_dst the last v_src with t_src <= t_dst (NaN before the first)."""
    idx = np.searchsorted(t_src, t_dst, side='right') - 1
    out = np.full(t_dst.shape, np.nan)
    ok = idx >= 0
    out[ok] = v_src[idx[ok]]
    return out


@dataclass
class TrackingPair:
    """A desired and a measured signal on common sample times.

    Attributes:
        name: ``yaw`` or ``torque``.
        desired_topic, measured_topic: sources.
        time_base: 'header' or 'receive'.
        t: sample times (s) — the measured signal's, from the first desired sample on.
        desired: desired signal zero-order-held onto ``t``.
        measured: measured signal.
        unit: signal unit.
        angular: the signals are angles (rad).
        t_desired_own, desired_own: the desired signal on its own sample times
            (same branch as ``desired``), for phase estimates without the
            zero-order-hold delay.
    """

    name: str
    desired_topic: str
    measured_topic: str
    time_base: str
    t: NDArray[np.float64]
    desired: NDArray[np.float64]
    measured: NDArray[np.float64]
    unit: str
    angular: bool
    t_desired_own: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    desired_own: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    @property
    def error(self) -> NDArray[np.float64]:
        """desired - measured (wrapped to [-pi, pi) for angles)."""
        e = self.desired - self.measured
        return np.asarray(wrap_angle(e)) if self.angular else e


def _pair(name: str, desired: Series, measured: Series, time_base: str, angular: bool) -> TrackingPair | None:
    base = time_base
    if base == 'header' and not (desired.header_usable() and measured.header_usable()):
        base = 'receive'
    td = desired.times(base)
    tm = measured.times(base)
    od = np.argsort(td, kind='stable')
    td, vd = td[od], desired.value[od]
    om = np.argsort(tm, kind='stable')
    tm, vm = tm[om], measured.value[om]
    # strictly increasing measured times (duplicates: keep the last sample)
    keep = np.ones(tm.size, dtype=bool)
    keep[:-1] = np.diff(tm) > 0
    tm, vm = tm[keep], vm[keep]
    d = zoh_resample(td, vd, tm)
    ok = np.isfinite(d)
    if np.count_nonzero(ok) < 2:
        return None
    t, d, m = tm[ok], d[ok], vm[ok]
    shift = 0.0
    if angular:
        # the same branch of the unwrapped angles: shift the desired by whole turns
        shift = 2.0 * math.pi * float(np.round(np.mean(m - d) / (2.0 * math.pi)))
        d = d + shift
    keep_d = np.ones(td.size, dtype=bool)
    keep_d[:-1] = np.diff(td) > 0
    return TrackingPair(
        name, desired.topic, measured.topic, base, t, d, m, desired.unit, angular,
        t_desired_own=td[keep_d], desired_own=vd[keep_d] + shift,
    )  # fmt: skip


def tracking_pairs(signals: BagSignals, *, time_base: str = 'header') -> dict[str, TrackingPair]:
    """The desired/measured pairs the signals support (``yaw``, ``torque``).

    ``time_base`` 'header' falls back to 'receive' for a pair whose header stamps
    are not all set; the pair records the base it used.
    """
    if time_base not in ('header', 'receive'):
        raise ValueError(f"time base must be 'header' or 'receive', got {time_base!r}")
    s = signals.series
    out: dict[str, TrackingPair] = {}
    goal = s.get('goal_yaw') if len(s.get('goal_yaw', ())) else s.get('target_yaw')
    if goal is not None and 'object_yaw' in s:
        p = _pair('yaw', goal, s['object_yaw'], time_base, angular=True)
        if p is not None:
            out['yaw'] = p
    if 'torque_command' in s and 'torque_measured' in s:
        p = _pair('torque', s['torque_command'], s['torque_measured'], time_base, angular=False)
        if p is not None:
            out['torque'] = p
    return out
