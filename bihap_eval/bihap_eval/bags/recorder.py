"""``recorder`` node: records topics to a rosbag2 (v9, MCAP) bag, raw, crash-tolerant.

A thin ROS shell over :class:`bihap_eval.bags.storage.BagWriter`:

- subscribes without deserialisation (``raw=True``) to every topic matching the
  ``topics`` patterns (default ``/bihap/**``, ``/diagnostics``, ``/clock``), and
  polls the graph every ``poll_period`` s for topics that appear later;
- subscribes with a QoS compatible with all the topic's publishers and records
  their offered profiles (``offered_qos_profiles``);
- timestamps each message with the node clock at reception (system time, or sim
  time with ``use_sim_time``), in ns;
- flushes complete chunks at least every ``flush_period`` s (a SIGKILL loses only
  the last ``flush_period``; ``bihap_eval.bags.storage.reindex`` completes such a bag);
- SIGINT/SIGTERM finalise the bag (MCAP summary + ``metadata.yaml``), on the main
  thread (see :class:`StopSignals`);
- refuses to start when ``output`` exists (exit code 1): bags are never overwritten.

Parameters: ``output`` (bag directory; default ``bihap_<date>-<time>`` in the
working directory), ``topics`` (patterns: ``*`` within a name segment, ``**``
across), ``poll_period`` (s), ``flush_period`` (s), ``fsync``, ``qos_depth``,
``executor`` (``single`` or ``events``), ``metadata`` (a JSON object of extra
``metadata.yaml`` ``custom_data`` entries, e.g. who the operators were).
Publishes ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` at 1 Hz.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from bihap_eval.bags.ros_io import (
    StopSignals,
    compile_patterns,
    get_message,
    qos_from_endpoint,
    spin_until_signal,
    subscription_qos,
)
from bihap_eval.bags.message_types import MessageDefinitionError, MessageTypes
from bihap_eval.bags.storage import BagError, BagExistsError, BagWriter
from bihap_eval.param_error import exit_bad_parameters

DEFAULT_TOPICS = ['/bihap/**', '/diagnostics', '/clock']


def default_output() -> str:
    """``bihap_YYYY_MM_DD-HH_MM_SS`` (local time), like rosbag2's default name."""
    return time.strftime('bihap_%Y_%m_%d-%H_%M_%S')


class RecorderNode(Node):
    """Records matching topics into one bag (see the module docstring).

    Raises:
        BagExistsError: the output exists.
        ValueError: a bad parameter value.
    """

    def __init__(self, *, parameter_overrides: list[Parameter] | None = None, **kwargs: Any) -> None:
        super().__init__('recorder', parameter_overrides=parameter_overrides or [], **kwargs)
        self.declare_parameter('output', '', ParameterDescriptor(
            description='bag directory to create (must not exist); empty: bihap_<date>-<time> in the working dir',
            read_only=True))  # fmt: skip
        self.declare_parameter('topics', DEFAULT_TOPICS, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
            description="topic patterns to record ('*' within a segment, '**' across segments)"))  # fmt: skip
        self.declare_parameter('poll_period', 0.5, ParameterDescriptor(
            description='graph poll period for topics that appear later (s)',
            floating_point_range=[FloatingPointRange(from_value=0.05, to_value=10.0)]))  # fmt: skip
        self.declare_parameter('flush_period', 0.5, ParameterDescriptor(
            description='max age of data not yet in the file (s); bounds the loss on a crash',
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=5.0)]))  # fmt: skip
        self.declare_parameter('fsync', False, ParameterDescriptor(
            description='fsync at every flush (survive power loss, not just a process crash)', read_only=True))
        self.declare_parameter('executor', 'events', ParameterDescriptor(
            description="'single' (SingleThreadedExecutor) or 'events' (rclpy.experimental.EventsExecutor)",
            read_only=True))  # fmt: skip
        self.declare_parameter('metadata', '', ParameterDescriptor(
            description="JSON object of extra metadata.yaml custom_data entries ('' = none), e.g. "
                        '{"bihap.operators": "simulated operators"}', read_only=True))  # fmt: skip
        self.declare_parameter('qos_depth', 1000, ParameterDescriptor(
            description='keep-last depth of the subscriptions (messages)', read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)]))  # fmt: skip

        output = str(self.get_parameter('output').value) or default_output()
        patterns = list(self.get_parameter('topics').value)
        self._regex = compile_patterns(patterns)
        self._patterns = patterns
        for name in ('poll_period', 'flush_period'):
            self._check_range(name, float(self.get_parameter(name).value))
        self.executor_kind = str(self.get_parameter('executor').value)
        if self.executor_kind not in ('single', 'events'):
            raise ValueError(f"executor must be 'single' or 'events', got {self.executor_kind!r}")
        self._depth = int(self.get_parameter('qos_depth').value)
        if not 1 <= self._depth <= 100000:
            raise ValueError(f'qos_depth must be in [1, 100000], got {self._depth}')

        self.writer = BagWriter(
            output,
            types=MessageTypes(),
            flush_period=float(self.get_parameter('flush_period').value),
            fsync=bool(self.get_parameter('fsync').value),
            custom_data={'bihap.recorder.topics': ' '.join(patterns), **self._metadata()},
        )
        self.output = output
        self._subs: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        self._write_errors = 0
        self._started = time.monotonic()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._poll_timer = self.create_timer(float(self.get_parameter('poll_period').value), self.poll_graph)
        period = max(0.02, float(self.get_parameter('flush_period').value) / 2.0)
        self._flush_timer = self.create_timer(period, self._flush_due)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'recording {patterns} to {output}')
        self.poll_graph()

    # ---------------------------------------------------------------- parameters
    def _metadata(self) -> dict[str, str]:
        """The ``metadata`` parameter as custom_data entries (ValueError unless a JSON object)."""
        text = str(self.get_parameter('metadata').value).strip()
        if not text:
            return {}
        try:
            data = json.loads(text)
        except ValueError as err:
            raise ValueError(f'metadata must be a JSON object: {err}') from None
        if not isinstance(data, dict):
            raise ValueError('metadata must be a JSON object')
        return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}

    @staticmethod
    def _check_range(name: str, value: float) -> None:
        lo, hi = {'poll_period': (0.05, 10.0), 'flush_period': (0.0, 5.0)}[name]
        if not lo <= value <= hi:
            raise ValueError(f'{name} must be in [{lo}, {hi}] s, got {value}')

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name in ('poll_period', 'flush_period'):
                try:
                    self._check_range(p.name, float(p.value))
                except (TypeError, ValueError) as err:
                    return SetParametersResult(successful=False, reason=str(err))
        for p in params:
            if p.name == 'poll_period':
                self._poll_timer.timer_period_ns = int(float(p.value) * 1e9)
            elif p.name == 'flush_period':
                self.writer.flush_period = float(p.value)
        return SetParametersResult(successful=True)

    # ---------------------------------------------------------------- graph
    def poll_graph(self) -> None:
        """Subscribe to matching topics not subscribed yet (those with publishers)."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self._regex.match(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f'several types on the topic: {types}')
                continue
            msgtype = types[0]
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: the QoS to match is not known yet
            try:
                cls = get_message(msgtype)
                offered = [qos_from_endpoint(i.qos_profile) for i in infos]
                self.writer.add_topic(topic, msgtype, offered)
            except (LookupError, MessageDefinitionError, BagError, ValueError) as err:
                self._skip(topic, str(err))
                continue
            qos = subscription_qos([i.qos_profile for i in infos], self._depth)
            write = self.writer.write
            clock = self.get_clock()

            def on_message(data: bytes, _topic: str = topic) -> None:
                try:
                    write(_topic, clock.now().nanoseconds, data)
                except BagError:
                    self._write_errors += 1

            self._subs[topic] = self.create_subscription(cls, topic, on_message, qos, raw=True)
            self._skipped.pop(topic, None)
            self.get_logger().info(f'recording {topic} [{msgtype}] ({len(infos)} publisher(s))')

    def _skip(self, topic: str, reason: str) -> None:
        if self._skipped.get(topic) != reason:
            self._skipped[topic] = reason
            self.get_logger().warning(f'not recording {topic}: {reason}')

    def _flush_due(self) -> None:
        self.writer.flush(force=False)

    # ---------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = 'bihap recorder'
        st.hardware_id = self.output
        if self._write_errors:
            st.level = DiagnosticStatus.ERROR
            st.message = f'{self._write_errors} write errors'
        elif self._skipped:
            st.level = DiagnosticStatus.WARN
            st.message = f'recording {len(self._subs)} topics, {len(self._skipped)} skipped'
        else:
            st.level = DiagnosticStatus.OK
            st.message = f'recording {len(self._subs)} topics'
        values = {
            'bag': self.output,
            'topics': str(len(self._subs)),
            'messages': str(self.writer.message_count),
            'megabytes': f'{self.writer.bytes_written / 1e6:.3f}',
            'flushes': str(self.writer.flush_count),
            'elapsed_s': f'{time.monotonic() - self._started:.1f}',
        }
        values.update({f'skipped {t}': r for t, r in self._skipped.items()})
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    def close_bag(self) -> None:
        """Finalise the bag (idempotent)."""
        self.writer.close()


def main(args: Sequence[str] | None = None, *, parameter_overrides: list[Parameter] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; 0 on a clean finish, 1 when it cannot start (the bag),
    2 for bad parameters (one line on stderr)."""
    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None
    try:
        try:
            node = RecorderNode(parameter_overrides=parameter_overrides)
        except (BagExistsError, BagError) as err:
            print(f'recorder: {err}', file=sys.stderr)
            return 1
        except (ValueError, ParameterException) as err:
            return exit_bad_parameters('recorder', err)
        spin_until_signal(node, stop, executor_kind=node.executor_kind)
        return 0
    finally:
        if node is not None:
            node.close_bag()
            n = node.writer.message_count
            print(f'recorder: wrote {n} messages to {node.output}', file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


if __name__ == '__main__':
    sys.exit(main())
