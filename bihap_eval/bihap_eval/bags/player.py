"""``player`` node: replays a bag's messages with their original timing, as raw bytes.

A thin ROS shell over :class:`bihap_eval.bags.playback.Playback`: one publisher per
played topic (the recorded reliability/durability, keep-last ``qos_depth``),
``Publisher.publish(bytes)`` so nothing is re-encoded, timing from the bag's
receive timestamps scaled by ``rate``.

Parameters:
- ``bag`` (required): the bag directory (complete or crash-truncated);
- ``rate`` (speed factor), ``start_offset`` (s skipped at the start), ``loop``;
- ``topics``: patterns of topics to play (``*`` within a segment, ``**`` across;
  default all);
- ``clock``: ``none`` (default: a recorded ``/clock`` is not replayed), ``bag``
  (replay the recorded ``/clock`` messages), ``playback`` (publish
  ``rosgraph_msgs/Clock`` with the playback position in bag time at
  ``clock_rate`` Hz, like ``ros2 bag play --clock``);
- ``wait_for_subscribers`` (count; start only when every publisher has that many
  matched subscriptions, or after ``wait_timeout`` s), ``qos_depth``.

The node exits with code 0 when playback ends (unless ``loop``) after waiting
for reliable subscribers to acknowledge, or on SIGINT.

The table is :data:`bihap_eval.bags.params.PLAYER_PARAMETERS`, validated by the pure
:func:`bihap_eval.bags.params.player_config`. ``main`` is
:func:`bihap_eval.bags.ros_io.run_bag_node`: 1 when the bag cannot be read, 2 for bad
parameters (one line on stderr).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.params import declare_parameters
from bihap_eval.bags.params import CLOCK_MODES, PLAYER_PARAMETERS, player_config
from bihap_eval.bags.playback import Playback, PlaybackOptions
from bihap_eval.bags.ros_io import compile_patterns, get_message, publisher_qos, run_bag_node
from bihap_eval.bags.storage import BagMessage, BagReader

__all__ = ['PlayerNode', 'CLOCK_MODES', 'main']


class PlayerNode(Node):
    """Replays one bag (see the module docstring).

    Raises:
        BagError: the bag cannot be read.
        ValueError: a bad parameter value.
    """

    def __init__(self, *, parameter_overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__('player', parameter_overrides=parameter_overrides or [], **kwargs)
        cfg = player_config(declare_parameters(self, PLAYER_PARAMETERS))  # ValueError -> exit 2
        regex = compile_patterns(cfg.topics)
        summaries = BagReader(cfg.bag).topics()
        self._pubs: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        for topic, s in sorted(summaries.items()):
            if not regex.match(topic) or s.count == 0:
                continue
            if topic == '/clock' and cfg.clock != 'bag':
                continue
            try:
                cls = get_message(s.msgtype)
            except LookupError as err:
                self._skipped[topic] = str(err)
                self.get_logger().warning(f'not playing {topic}: {err}')
                continue
            self._pubs[topic] = self.create_publisher(cls, topic, publisher_qos(s.qos, cfg.qos_depth))
        if not self._pubs:
            self.get_logger().warning(f"nothing to play in {cfg.bag} for topics {list(cfg.topics)}")
        self.playback = Playback(
            cfg.bag,
            PlaybackOptions(
                rate=cfg.rate,
                start_offset=cfg.start_offset,
                loop=cfg.loop,
                topics=frozenset(self._pubs),
            ),
        )
        self._wait_n = cfg.wait_for_subscribers
        self._wait_timeout = cfg.wait_timeout
        self._clock_pub = None
        if cfg.clock == 'playback':
            self._clock_pub = self.create_publisher(Clock, '/clock', 10)
            self.create_timer(1.0 / cfg.clock_rate, self._publish_clock)
        self.executor_kind = 'single'
        self.diagnostics = DiagnosticsPublisher(self, cfg.bag)
        self.create_timer(1.0, self._publish_diagnostics)
        self.finished = threading.Event()
        self.bag = cfg.bag
        self._thread = threading.Thread(target=self._run, name='playback', daemon=True)

    def start(self) -> None:
        """Start the playback thread."""
        self._thread.start()

    def _wait_for_subscribers(self) -> None:
        if self._wait_n <= 0 or not self._pubs:
            return
        deadline = time.monotonic() + self._wait_timeout
        while not self.playback.stopped:
            missing = [t for t, pub in self._pubs.items() if pub.get_subscription_count() < self._wait_n]
            if not missing:
                return
            if time.monotonic() >= deadline:
                self.get_logger().warning(f'starting without {self._wait_n} subscriber(s) on {missing}')
                return
            time.sleep(0.01)  # polling the graph: rclpy has no event for a matched subscription here

    def _run(self) -> None:
        try:
            self._wait_for_subscribers()
            self.get_logger().info(f'playing {len(self._pubs)} topics from {self.bag}')
            pubs = self._pubs

            def publish(m: BagMessage) -> None:
                pubs[m.topic].publish(m.data)

            n = self.playback.run(publish)
            for pub in pubs.values():
                if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    pub.wait_for_all_acked(Duration(seconds=5.0))
            self.get_logger().info(f'played {n} messages')
        except Exception as err:  # report, never hang the process
            self.get_logger().error(f'playback failed: {err!r}')
        finally:
            self.finished.set()

    def _publish_clock(self) -> None:
        t = self.playback.bag_time()
        if t is None or self._clock_pub is None:
            return
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t), 1_000_000_000)
        self._clock_pub.publish(msg)

    def _publish_diagnostics(self) -> None:
        level = WARN if self._skipped else OK
        message = f'playing {len(self._pubs)} topics' + (f', {len(self._skipped)} skipped' if self._skipped else '')
        values = {'bag': self.bag, 'published': str(self.playback.published), 'passes': str(self.playback.passes)}
        values.update({f'skipped {t}': r for t, r in self._skipped.items()})
        self.diagnostics.publish_status('bihap player', level, message, values)

    def stop(self) -> None:
        """Stop playback and wait for the thread."""
        self.playback.stop()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)

    # ---------------------------------------------------------------- run_bag_node
    def done(self) -> bool:
        """Playback has ended (not with ``loop``) and reliable subscribers acknowledged it."""
        return self.finished.is_set()

    def close(self) -> str:
        """Stop playback; the summary line."""
        self.stop()
        return f'published {self.playback.published} messages from {self.bag}'


def main(args: Sequence[str] | None = None, *, parameter_overrides: list[Parameter] | None = None) -> int:
    """Play the bag; 0 when it finished or was interrupted, 1 when it cannot start (the bag), 2 for bad
    parameters (one line on stderr)."""
    return run_bag_node(lambda: PlayerNode(parameter_overrides=parameter_overrides), 'player', args)


if __name__ == '__main__':
    sys.exit(main())
