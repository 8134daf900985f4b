"""Parameters of the bag nodes (rclpy-free): one table per node and the pure functions turning
their values into the nodes' configurations.

- ``recorder``: :data:`RECORDER_PARAMETERS` -> :func:`recorder_config` (:class:`RecorderConfig`);
- ``player``: :data:`PLAYER_PARAMETERS` -> :func:`player_config` (:class:`PlayerConfig`).

Units: s, Hz, messages. Bad values raise ValueError naming the parameter; the node turns that
into the one stderr line and exit 2 (:func:`bihap_eval.bags.ros_io.run_bag_node`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from bihap_common.params import Param

__all__ = ['RECORDER_PARAMETERS', 'PLAYER_PARAMETERS', 'DEFAULT_TOPICS', 'EXECUTORS', 'CLOCK_MODES',
           'RecorderConfig', 'PlayerConfig', 'recorder_config', 'player_config']

#: what the recorder records by default
DEFAULT_TOPICS = ['/bihap/**', '/diagnostics', '/clock']
#: 'single': SingleThreadedExecutor; 'events': rclpy.experimental.EventsExecutor
EXECUTORS = ('single', 'events')
#: the player's /clock: 'none' (a recorded /clock is not replayed), 'bag' (replayed), 'playback' (published)
CLOCK_MODES = ('none', 'bag', 'playback')

# ------------------------------------------------------------------ recorder

RECORDER_PARAMETERS: tuple[Param, ...] = (
    Param('output', '', "bag directory to create (must not exist); empty: bihap_<date>-<time> in the working dir",
          read_only=True),
    Param('topics', list(DEFAULT_TOPICS), "topic patterns to record ('*' within a segment, '**' across segments)",
          read_only=True),
    Param('poll_period', 0.5, 'graph poll period for topics that appear later (s)', 0.05, 10.0),
    Param('flush_period', 0.5, 'max age of data not yet in the file (s); bounds the loss on a crash', 0.0, 5.0),
    Param('fsync', False, 'fsync at every flush (survive power loss, not just a process crash)', read_only=True),
    Param('executor', 'events', "'single' (SingleThreadedExecutor) or 'events' (rclpy.experimental.EventsExecutor)",
          read_only=True),
    Param('metadata', '', "JSON object of extra metadata.yaml custom_data entries ('' = none), e.g. "
          '{"bihap.operators": "simulated operators"}', read_only=True),
    Param('qos_depth', 1000, 'keep-last depth of the subscriptions (messages)', 1, 100000, read_only=True),
)

_RECORDER_RANGES = {'poll_period': (0.05, 10.0), 'flush_period': (0.0, 5.0)}


@dataclass(frozen=True)
class RecorderConfig:
    """The ``recorder`` node's configuration (see :data:`RECORDER_PARAMETERS`).

    ``output`` is '' for "a default name at start-up"; ``metadata`` is the parsed
    ``metadata`` parameter as custom_data entries (values JSON-encoded unless strings).
    """

    output: str = ''
    topics: tuple[str, ...] = tuple(DEFAULT_TOPICS)
    poll_period: float = 0.5
    flush_period: float = 0.5
    fsync: bool = False
    executor: str = 'events'
    metadata: dict[str, str] = field(default_factory=dict)
    qos_depth: int = 1000


def _metadata(text: str) -> dict[str, str]:
    """The ``metadata`` parameter as custom_data entries (ValueError unless a JSON object)."""
    text = text.strip()
    if not text:
        return {}
    try:
        data = json.loads(text)
    except ValueError as err:
        raise ValueError(f'metadata must be a JSON object: {err}') from None
    if not isinstance(data, dict):
        raise ValueError('metadata must be a JSON object')
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


def recorder_config(values: Mapping[str, Any]) -> RecorderConfig:
    """The :class:`RecorderConfig` of the parameter ``values`` (name -> value); ValueError naming
    the parameter (a period outside its range, an unknown ``executor``, ``qos_depth`` outside
    [1, 100000], ``metadata`` that is not a JSON object)."""
    for name, (lo, hi) in _RECORDER_RANGES.items():
        value = float(values[name])
        if not lo <= value <= hi:
            raise ValueError(f'{name} must be in [{lo}, {hi}] s, got {value}')
    executor = str(values['executor'])
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be 'single' or 'events', got {executor!r}")
    depth = int(values['qos_depth'])
    if not 1 <= depth <= 100000:
        raise ValueError(f'qos_depth must be in [1, 100000], got {depth}')
    return RecorderConfig(output=str(values['output']), topics=tuple(values['topics']),
                          poll_period=float(values['poll_period']), flush_period=float(values['flush_period']),
                          fsync=bool(values['fsync']), executor=executor, metadata=_metadata(str(values['metadata'])),
                          qos_depth=depth)


# ------------------------------------------------------------------ player

PLAYER_PARAMETERS: tuple[Param, ...] = (
    Param('bag', '', 'bag directory to play', read_only=True),
    Param('rate', 1.0, 'playback speed factor', 0.01, 100.0, read_only=True),
    Param('start_offset', 0.0, 'skip this much of the bag start (s)', 0.0, 1e6, read_only=True),
    Param('loop', False, 'restart at the end', read_only=True),
    Param('topics', ['**'], 'topic patterns to play', read_only=True),
    Param('clock', 'none', "'none': recorded /clock not replayed; 'bag': replay it; 'playback': publish /clock "
          'from the playback position', read_only=True),
    Param('clock_rate', 100.0, "/clock rate in 'playback' mode (Hz)", 1.0, 1000.0, read_only=True),
    Param('wait_for_subscribers', 0, 'start when every publisher has this many subscriptions (or after wait_timeout)',
          0, 1000, read_only=True),
    Param('wait_timeout', 10.0, 'longest wait for subscribers (s)', 0.0, 3600.0, read_only=True),
    Param('qos_depth', 1000, 'keep-last depth of the publishers', 1, 100000, read_only=True),
)


@dataclass(frozen=True)
class PlayerConfig:
    """The ``player`` node's configuration (see :data:`PLAYER_PARAMETERS`)."""

    bag: str
    rate: float = 1.0
    start_offset: float = 0.0
    loop: bool = False
    topics: tuple[str, ...] = ('**',)
    clock: str = 'none'
    clock_rate: float = 100.0
    wait_for_subscribers: int = 0
    wait_timeout: float = 10.0
    qos_depth: int = 1000


def player_config(values: Mapping[str, Any]) -> PlayerConfig:
    """The :class:`PlayerConfig` of the parameter ``values`` (name -> value); ValueError naming the
    parameter (no ``bag``, an unknown ``clock``, a value outside its range)."""
    p = values
    if not p['bag']:
        raise ValueError("parameter 'bag' (the bag directory to play) is required")
    if p['clock'] not in CLOCK_MODES:
        raise ValueError(f"clock must be one of {CLOCK_MODES}, got {p['clock']!r}")
    for name, lo, hi in (('rate', 0.01, 100.0), ('clock_rate', 1.0, 1000.0), ('wait_timeout', 0.0, 3600.0)):
        if not lo <= float(p[name]) <= hi:
            raise ValueError(f'{name} must be in [{lo}, {hi}], got {p[name]}')
    if not 1 <= int(p['qos_depth']) <= 100000 or not 0 <= int(p['wait_for_subscribers']) <= 1000:
        raise ValueError('qos_depth must be in [1, 100000] and wait_for_subscribers in [0, 1000]')
    return PlayerConfig(bag=str(p['bag']), rate=float(p['rate']), start_offset=float(p['start_offset']),
                        loop=bool(p['loop']), topics=tuple(p['topics']), clock=str(p['clock']),
                        clock_rate=float(p['clock_rate']), wait_for_subscribers=int(p['wait_for_subscribers']),
                        wait_timeout=float(p['wait_timeout']), qos_depth=int(p['qos_depth']))
