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
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from bihap_eval.bags.playback import Playback, PlaybackOptions
from bihap_eval.bags.ros_io import StopSignals, compile_patterns, get_message, publisher_qos, spin_until_signal
from bihap_eval.bags.storage import BagError, BagMessage, BagReader
from bihap_eval.param_error import exit_bad_parameters

CLOCK_MODES = ('none', 'bag', 'playback')


class PlayerNode(Node):
    """Replays one bag (see the module docstring).

    Raises:
        BagError: the bag cannot be read.
        ValueError: a bad parameter value.
    """

    def __init__(self, *, parameter_overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__('player', parameter_overrides=parameter_overrides or [], **kwargs)
        ro = {'read_only': True}
        self.declare_parameter('bag', '', ParameterDescriptor(description='bag directory to play', **ro))
        self.declare_parameter('rate', 1.0, ParameterDescriptor(
            description='playback speed factor', floating_point_range=[FloatingPointRange(from_value=0.01, to_value=100.0)], **ro))  # fmt: skip
        self.declare_parameter('start_offset', 0.0, ParameterDescriptor(
            description='skip this much of the bag start (s)', floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e6)], **ro))  # fmt: skip
        self.declare_parameter('loop', False, ParameterDescriptor(description='restart at the end', **ro))
        self.declare_parameter('topics', ['**'], ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, description='topic patterns to play', **ro))  # fmt: skip
        self.declare_parameter('clock', 'none', ParameterDescriptor(
            description="'none': recorded /clock not replayed; 'bag': replay it; 'playback': publish /clock from the playback position", **ro))  # fmt: skip
        self.declare_parameter('clock_rate', 100.0, ParameterDescriptor(
            description="/clock rate in 'playback' mode (Hz)", floating_point_range=[FloatingPointRange(from_value=1.0, to_value=1000.0)], **ro))  # fmt: skip
        self.declare_parameter('wait_for_subscribers', 0, ParameterDescriptor(
            description='start when every publisher has this many subscriptions (or after wait_timeout)',
            integer_range=[IntegerRange(from_value=0, to_value=1000, step=1)], **ro))  # fmt: skip
        self.declare_parameter('wait_timeout', 10.0, ParameterDescriptor(
            description='longest wait for subscribers (s)', floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)], **ro))  # fmt: skip
        self.declare_parameter('qos_depth', 1000, ParameterDescriptor(
            description='keep-last depth of the publishers', integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)], **ro))  # fmt: skip

        p = {n: self.get_parameter(n).value for n in (
            'bag', 'rate', 'start_offset', 'loop', 'topics', 'clock', 'clock_rate',
            'wait_for_subscribers', 'wait_timeout', 'qos_depth')}  # fmt: skip
        if not p['bag']:
            raise ValueError("parameter 'bag' (the bag directory to play) is required")
        if p['clock'] not in CLOCK_MODES:
            raise ValueError(f"clock must be one of {CLOCK_MODES}, got {p['clock']!r}")
        for name, lo, hi in (('rate', 0.01, 100.0), ('clock_rate', 1.0, 1000.0), ('wait_timeout', 0.0, 3600.0)):
            if not lo <= float(p[name]) <= hi:
                raise ValueError(f'{name} must be in [{lo}, {hi}], got {p[name]}')
        if not 1 <= int(p['qos_depth']) <= 100000 or not 0 <= int(p['wait_for_subscribers']) <= 1000:
            raise ValueError('qos_depth must be in [1, 100000] and wait_for_subscribers in [0, 1000]')
        regex = compile_patterns(p['topics'])
        summaries = BagReader(p['bag']).topics()
        self._pubs: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        for topic, s in sorted(summaries.items()):
            if not regex.match(topic) or s.count == 0:
                continue
            if topic == '/clock' and p['clock'] != 'bag':
                continue
            try:
                cls = get_message(s.msgtype)
            except LookupError as err:
                self._skipped[topic] = str(err)
                self.get_logger().warning(f'not playing {topic}: {err}')
                continue
            self._pubs[topic] = self.create_publisher(cls, topic, publisher_qos(s.qos, int(p['qos_depth'])))
        if not self._pubs:
            self.get_logger().warning(f"nothing to play in {p['bag']} for topics {p['topics']}")
        self.playback = Playback(
            p['bag'],
            PlaybackOptions(
                rate=float(p['rate']),
                start_offset=float(p['start_offset']),
                loop=bool(p['loop']),
                topics=frozenset(self._pubs),
            ),
        )
        self._wait_n = int(p['wait_for_subscribers'])
        self._wait_timeout = float(p['wait_timeout'])
        self._clock_pub = None
        if p['clock'] == 'playback':
            self._clock_pub = self.create_publisher(Clock, '/clock', 10)
            self.create_timer(1.0 / float(p['clock_rate']), self._publish_clock)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self.finished = threading.Event()
        self.bag = str(p['bag'])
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
        st = DiagnosticStatus()
        st.name = 'bihap player'
        st.hardware_id = self.bag
        st.level = DiagnosticStatus.WARN if self._skipped else DiagnosticStatus.OK
        st.message = f'playing {len(self._pubs)} topics' + (f', {len(self._skipped)} skipped' if self._skipped else '')
        values = {'bag': self.bag, 'published': str(self.playback.published), 'passes': str(self.playback.passes)}
        values.update({f'skipped {t}': r for t, r in self._skipped.items()})
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def stop(self) -> None:
        """Stop playback and wait for the thread."""
        self.playback.stop()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)


def main(args: Sequence[str] | None = None, *, parameter_overrides: list[Parameter] | None = None) -> int:
    """Play the bag; 0 when it finished or was interrupted, 1 when it cannot start (the bag), 2 for bad
    parameters (one line on stderr)."""
    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: PlayerNode | None = None
    try:
        try:
            node = PlayerNode(parameter_overrides=parameter_overrides)
        except BagError as err:
            print(f'player: {err}', file=sys.stderr)
            return 1
        except (ValueError, ParameterException) as err:
            return exit_bad_parameters('player', err)
        node.start()
        spin_until_signal(node, stop, until=node.finished.is_set)
        return 0
    finally:
        if node is not None:
            node.stop()
            print(f'player: published {node.playback.published} messages from {node.bag}', file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


if __name__ == '__main__':
    sys.exit(main())
