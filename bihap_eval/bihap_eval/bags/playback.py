"""Playback timing of a bag, without rclpy (the ``player`` node is a shell over this).

:class:`Playback` reads a bag (:func:`bihap_eval.bags.storage.read_bag`) and hands each
message to a ``publish`` callback at its original timing: a message received at
bag time t is published at ``wall0 + (t - t_start) / rate``, where ``t_start`` is
the bag's first timestamp plus ``start_offset`` and ``wall0`` the monotonic
time the pass began. With ``loop`` the bag restarts after its last message.
Waiting uses an ``Event`` so a stop request ends it at once.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from bihap_eval.bags.storage import BagMessage, BagReader

__all__ = ['Playback', 'PlaybackOptions', 'bag_time_range']


@dataclass(frozen=True)
class PlaybackOptions:
    """Playback settings.

    Attributes:
        rate: playback speed factor (> 0; 2.0 = twice as fast).
        start_offset: skip this much of the bag's beginning (s, >= 0).
        loop: start again after the end.
        topics: play only these topics (None: all).
    """

    rate: float = 1.0
    start_offset: float = 0.0
    loop: bool = False
    topics: frozenset[str] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise ValueError(f'rate must be finite and > 0, got {self.rate}')
        if not (math.isfinite(self.start_offset) and self.start_offset >= 0.0):
            raise ValueError(f'start_offset must be finite and >= 0 s, got {self.start_offset}')


def bag_time_range(path: Path | str) -> tuple[int, int] | None:
    """(first, last) message timestamp of a bag (ns); None for a bag without messages."""
    reader = BagReader(path)
    if reader.indexed:
        from rosbags.rosbag2 import Reader  # noqa: PLC0415 - lazy: rosbags is slow to import

        with Reader(reader.mcap.parent) as r:
            if r.message_count == 0:
                return None
            return int(r.start_time), int(r.end_time) - 1
    first: int | None = None
    last: int | None = None
    for m in reader.messages():
        first = m.timestamp if first is None else min(first, m.timestamp)
        last = m.timestamp if last is None else max(last, m.timestamp)
    return None if first is None else (first, int(last))  # type: ignore[arg-type]


class Playback:
    """Plays one bag through a ``publish`` callback (see the module docstring).

    Args:
        path: bag directory (or ``.mcap`` file).
        options: :class:`PlaybackOptions`.
        clock: monotonic clock in s (injectable for tests).
        sleep: ``sleep(seconds) -> stopped`` (injectable for tests; default waits
            on the stop event, so :meth:`stop` interrupts it).
    """

    def __init__(
        self,
        path: Path | str,
        options: PlaybackOptions = PlaybackOptions(),
        *,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], bool] | None = None,
    ) -> None:
        self.path = Path(path)
        self.options = options
        self._clock = clock
        self._stop = threading.Event()
        self._sleep = sleep if sleep is not None else self._stop.wait
        rng = bag_time_range(self.path)
        self.time_range = rng
        self.published = 0
        self.passes = 0
        self._wall0: float | None = None
        self._t_start: int | None = None

    def stop(self) -> None:
        """Ask :meth:`run` to return as soon as possible (thread-safe)."""
        self._stop.set()

    @property
    def stopped(self) -> bool:
        """A stop was requested."""
        return self._stop.is_set()

    def bag_time(self) -> int | None:
        """The bag time (ns) playback is at now; None before start or after the end.

        Never past the bag's last message: between it and a loop's next pass (a late wake-up
        of the playback thread) the time stays at the end instead of running on beyond the bag.
        """
        if self._wall0 is None or self._t_start is None:
            return None
        t = self._t_start + int((self._clock() - self._wall0) * self.options.rate * 1e9)
        return min(t, self.time_range[1]) if self.time_range is not None else t

    def _wait_until(self, due: float) -> bool:
        while True:
            dt = due - self._clock()
            if dt <= 0.0:
                return not self._stop.is_set()
            if self._sleep(dt) or self._stop.is_set():
                return False

    def run(self, publish: Callable[[BagMessage], None],
            messages: Callable[[int], Iterable[BagMessage]] | None = None) -> int:
        """Publish the bag with its timing until it ends (or forever with ``loop``) or :meth:`stop`.

        Args:
            publish: called with each :class:`BagMessage` at its time.
            messages: ``start_ns -> messages from that time on`` (default: read the bag).

        Returns:
            The number of messages published.
        """
        if self.time_range is None:
            return 0
        opts = self.options
        t_start = self.time_range[0] + int(round(opts.start_offset * 1e9))
        topics = opts.topics

        def default_source(start: int) -> Iterable[BagMessage]:
            return BagReader(self.path).messages(topics, start=start)

        source = messages or default_source
        while not self._stop.is_set():
            self._t_start = t_start
            self._wall0 = self._clock()
            before = self.published
            for msg in source(t_start):
                if msg.timestamp < t_start or (topics is not None and msg.topic not in topics):
                    continue
                due = self._wall0 + (msg.timestamp - t_start) * 1e-9 / opts.rate
                if not self._wait_until(due):
                    return self.published
                publish(msg)
                self.published += 1
            self.passes += 1
            if not opts.loop or self.published == before:  # nothing to play: do not spin
                break
        self._wall0 = None
        return self.published
