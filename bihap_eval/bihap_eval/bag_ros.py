"""rclpy helpers shared by the recorder and player nodes (the only bag module importing rclpy).

- :func:`get_message`: the Python message class of ``pkg/msg/Name`` (what
  ``rosidl_runtime_py.utilities.get_message`` does; that package is not among the
  ROS wheels here, so it is re-done with importlib).
- QoS conversion between rclpy endpoint info and the bag's ``offered_qos_profiles``.
- :func:`compile_patterns`: topic selection by patterns (``*`` within one name
  segment, ``**`` across segments, ``?`` one character).
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Iterable, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosReliability

from .bagio import INFINITE_NS, make_qos

__all__ = ['compile_patterns', 'get_message', 'qos_from_endpoint', 'subscription_qos', 'publisher_qos']


def get_message(msgtype: str) -> type:
    """The rosidl Python class for ``pkg/msg/Name``.

    Raises:
        LookupError: the interface package is not built/installed or lacks the type.
    """
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise LookupError(f'not a message type name: {msgtype!r}')
    pkg, sub, name = parts
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
    except ImportError as err:
        raise LookupError(f'cannot import {pkg}.{sub} for {msgtype}: {err}') from err
    try:
        cls = getattr(module, name)
    except AttributeError:
        raise LookupError(f'{pkg}.{sub} has no {name}') from None
    if not hasattr(cls, '_TYPE_SUPPORT') and not hasattr(type(cls), '_TYPE_SUPPORT'):
        # a rosidl class: its metaclass carries the type support after import
        pass
    return cls


def _pattern_regex(pattern: str) -> str:
    out = []
    i = 0
    while i < len(pattern):
        c = pattern[i]
        if pattern.startswith('**', i):
            out.append('.*')
            i += 2
            continue
        if c == '*':
            out.append('[^/]*')
        elif c == '?':
            out.append('[^/]')
        else:
            out.append(re.escape(c))
        i += 1
    return ''.join(out)


def compile_patterns(patterns: Iterable[str]) -> re.Pattern[str]:
    """One regex matching any of the topic ``patterns`` (full match).

    Raises:
        ValueError: no non-empty pattern, or one that does not start with '/' or '*'.
    """
    pats = [p.strip() for p in patterns if p and p.strip()]
    if not pats:
        raise ValueError('no topic patterns given')
    for p in pats:
        if not (p.startswith('/') or p.startswith('*')):
            raise ValueError(f'topic pattern must be absolute (start with /): {p!r}')
    return re.compile('|'.join(f'(?:{_pattern_regex(p)})' for p in pats) + r'\Z')


def _dur_ns(d: Any) -> int:
    ns = int(d.nanoseconds) if hasattr(d, 'nanoseconds') else int(d)
    return INFINITE_NS if ns >= INFINITE_NS or ns < 0 else ns


def _enum_name(value: Any, enum_type: Any) -> str:
    try:
        return enum_type(value).name.lower()
    except ValueError:
        return 'unknown'


def qos_from_endpoint(profile: QoSProfile) -> Qos:
    """A publisher's QoS (from ``get_publishers_info_by_topic``) as the bag records it."""
    from rclpy.qos import LivelinessPolicy  # noqa: PLC0415

    return make_qos(
        history=_enum_name(profile.history, HistoryPolicy),
        depth=int(profile.depth),
        reliability=_enum_name(profile.reliability, ReliabilityPolicy),
        durability=_enum_name(profile.durability, DurabilityPolicy),
        deadline_ns=_dur_ns(profile.deadline),
        lifespan_ns=_dur_ns(profile.lifespan),
        liveliness=_enum_name(profile.liveliness, LivelinessPolicy),
        liveliness_lease_duration_ns=_dur_ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """A subscription that matches every offered profile, as ``ros2 bag record`` picks it.

    Reliable only when every publisher is reliable, transient-local only when every
    publisher is (a reliable / transient-local reader would not match a best-effort /
    volatile writer); keep-last ``depth``.
    """
    reliable = bool(offered) and all(_enum_name(p.reliability, ReliabilityPolicy) == 'reliable' for p in offered)
    transient = bool(offered) and all(
        _enum_name(p.durability, DurabilityPolicy) == 'transient_local' for p in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def publisher_qos(recorded: Sequence[Qos], depth: int) -> QoSProfile:
    """A player's publisher QoS from the bag's recorded profiles (first one wins).

    Reliability and durability are copied; history is keep-last ``depth``; a bag
    without profiles gets reliable / volatile.
    """
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if recorded:
        q = recorded[0]
        if q.reliability == QosReliability.BEST_EFFORT:
            reliability = ReliabilityPolicy.BEST_EFFORT
        if q.durability == QosDurability.TRANSIENT_LOCAL:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)
    if recorded and recorded[0].deadline.sec < 9223372036:
        q = recorded[0]
        profile.deadline = Duration(seconds=q.deadline.sec, nanoseconds=q.deadline.nsec)
    return profile
