"""Playback timing core (no rclpy): original timing, rate, start offset, loop, topic filter."""

from __future__ import annotations

from pathlib import Path

import pytest

from bihap_eval.bags import storage as bagio
from bihap_eval.bags.message_types import MessageTypes
from bihap_eval.bags.playback import Playback, PlaybackOptions, bag_time_range

T0 = 5_000_000_000


@pytest.fixture(scope='module')
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    types = MessageTypes()
    ts = types.typestore
    clock_t = ts.types['rosgraph_msgs/msg/Clock']
    time_t = ts.types['builtin_interfaces/msg/Time']
    path = tmp_path_factory.mktemp('play') / 'bag'
    with bagio.BagWriter(path, types=types) as w:
        w.add_topic('/a', 'rosgraph_msgs/msg/Clock')
        w.add_topic('/b', 'rosgraph_msgs/msg/Clock')
        for i in range(10):  # /a every 100 ms, /b every 200 ms offset by 50 ms
            m = clock_t(clock=time_t(sec=i, nanosec=0))
            w.write('/a', T0 + i * 100_000_000, bytes(ts.serialize_cdr(m, m.__msgtype__)))
            if i % 2 == 0:
                w.write('/b', T0 + i * 100_000_000 + 50_000_000, bytes(ts.serialize_cdr(m, m.__msgtype__)))
    return path


class FakeTime:
    """A clock that only moves when playback sleeps."""

    def __init__(self) -> None:
        self.now = 100.0

    def clock(self) -> float:
        return self.now

    def sleep(self, dt: float) -> bool:
        self.now += dt
        return False


def _play(bag: Path, **opts: object) -> tuple[list[tuple[float, str, int]], Playback]:
    ft = FakeTime()
    pb = Playback(bag, PlaybackOptions(**opts), clock=ft.clock, sleep=ft.sleep)  # type: ignore[arg-type]
    out: list[tuple[float, str, int]] = []
    pb.run(lambda m: out.append((round(ft.now - 100.0, 9), m.topic, m.timestamp)))
    return out, pb


def test_original_timing(bag: Path) -> None:
    out, pb = _play(bag)
    assert len(out) == 15 and pb.published == 15
    for wall, _, stamp in out:
        assert wall == pytest.approx((stamp - T0) * 1e-9, abs=1e-9)
    assert [s for _, _, s in out] == sorted(s for _, _, s in out)
    assert bag_time_range(bag) == (T0, T0 + 900_000_000)


def test_rate_offset_and_topic_filter(bag: Path) -> None:
    out, _ = _play(bag, rate=2.0, start_offset=0.3, topics=frozenset({'/a'}))
    assert [s for _, t, s in out] == [T0 + i * 100_000_000 for i in range(3, 10)]
    assert all(t == '/a' for _, t, _ in out)
    for wall, _, stamp in out:
        assert wall == pytest.approx((stamp - T0 - 300_000_000) * 1e-9 / 2.0, abs=1e-9)


def test_loop_until_stopped(bag: Path) -> None:
    ft = FakeTime()
    pb = Playback(bag, PlaybackOptions(loop=True, topics=frozenset({'/b'})), clock=ft.clock, sleep=ft.sleep)
    seen: list[int] = []

    def publish(m: bagio.BagMessage) -> None:
        seen.append(m.timestamp)
        if len(seen) == 12:
            pb.stop()

    pb.run(publish)
    assert len(seen) == 12
    assert seen[:5] == seen[5:10]  # the second pass repeats the first
    assert pb.passes == 2


def test_bag_time_follows_playback(bag: Path) -> None:
    ft = FakeTime()
    pb = Playback(bag, PlaybackOptions(rate=0.5), clock=ft.clock, sleep=ft.sleep)
    assert pb.bag_time() is None
    times: list[tuple[int, int]] = []
    pb.run(lambda m: times.append((pb.bag_time() or 0, m.timestamp)))
    for bag_now, stamp in times:
        assert abs(bag_now - stamp) < 1000  # ns


def test_bag_time_stops_at_the_last_message(bag: Path) -> None:
    """A playback thread that wakes late after the last message (a loaded machine) must not
    stamp a /clock beyond the bag: bag_time holds at the bag's end until the next pass."""
    ft = FakeTime()
    pb = Playback(bag, PlaybackOptions(loop=True), clock=ft.clock, sleep=ft.sleep)
    late: list[int] = []

    def publish(m: bagio.BagMessage) -> None:
        if m.timestamp == T0 + 900_000_000:  # the last message: the thread now stalls for 0.4 s
            ft.now += 0.4
            late.append(pb.bag_time() or 0)
            pb.stop()

    pb.run(publish)
    assert late == [T0 + 900_000_000]


def test_bad_options() -> None:
    with pytest.raises(ValueError, match='rate'):
        PlaybackOptions(rate=0.0)
    with pytest.raises(ValueError, match='start_offset'):
        PlaybackOptions(start_offset=-1.0)


def test_offset_past_the_end_plays_nothing_even_with_loop(bag: Path) -> None:
    out, pb = _play(bag, start_offset=10.0, loop=True)
    assert out == [] and pb.passes == 1
