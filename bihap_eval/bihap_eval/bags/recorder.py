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
  thread (see :class:`StopSignals`), after writing what its readers already received (it
  spins until no message came for 0.2 s, 2 s at most: ``ros_io.spin_until_signal``'s drain);
- refuses to start when ``output`` exists (exit code 1): bags are never overwritten.

Parameters: ``output`` (bag directory; default ``bihap_<date>-<time>`` in the
working directory), ``topics`` (patterns: ``*`` within a name segment, ``**``
across), ``poll_period`` (s), ``flush_period`` (s), ``fsync``, ``qos_depth``,
``executor`` (``single`` or ``events``), ``metadata`` (a JSON object of extra
``metadata.yaml`` ``custom_data`` entries, e.g. who the operators were).
Publishes ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` at 1 Hz.

The table is :data:`bihap_eval.bags.params.RECORDER_PARAMETERS`, validated by the pure
:func:`bihap_eval.bags.params.recorder_config`. ``main`` is
:func:`bihap_eval.bags.ros_io.run_bag_node`: exit 0 after SIGINT/SIGTERM (bag finalised), 1
when the output cannot be created, 2 for bad parameters (one line on stderr).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from bihap_common.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from bihap_common.param_change import change_error, merged
from bihap_common.params import declare_parameters
from bihap_eval.bags.message_types import MessageDefinitionError, MessageTypes
from bihap_eval.bags.params import DEFAULT_TOPICS, RECORDER_PARAMETERS, recorder_config
from bihap_eval.bags.ros_io import compile_patterns, get_message, qos_from_endpoint, run_bag_node, subscription_qos
from bihap_eval.bags.storage import BagError, BagWriter

__all__ = ['RecorderNode', 'DEFAULT_TOPICS', 'default_output', 'main']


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
        self._values = declare_parameters(self, RECORDER_PARAMETERS)
        cfg = recorder_config(self._values)  # ValueError -> run_bag_node: one line, exit 2
        output = cfg.output or default_output()
        patterns = list(cfg.topics)
        self._regex = compile_patterns(patterns)
        self._patterns = patterns
        self.executor_kind = cfg.executor
        self._depth = cfg.qos_depth

        self.writer = BagWriter(
            output,
            types=MessageTypes(),
            flush_period=cfg.flush_period,
            fsync=cfg.fsync,
            custom_data={'bihap.recorder.topics': ' '.join(patterns), **cfg.metadata},
        )
        self.output = output
        self._subs: dict[str, Any] = {}
        self._skipped: dict[str, str] = {}
        self._write_errors = 0
        self._started = time.monotonic()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics = DiagnosticsPublisher(self, output)
        self._poll_timer = self.create_timer(cfg.poll_period, self.poll_graph)
        period = max(0.02, cfg.flush_period / 2.0)
        self._flush_timer = self.create_timer(period, self._flush_due)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'recording {patterns} to {output}')
        self.poll_graph()

    # ---------------------------------------------------------------- parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Run-time changes (``poll_period``, ``flush_period``; the others are read-only)."""
        reason = change_error(self._values, params, recorder_config)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        self._values = merged(self._values, params)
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

            def on_message(data: bytes, _topic: str = topic, _write: Any = write, _clock: Any = clock) -> None:
                try:
                    _write(_topic, _clock.now().nanoseconds, data)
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
        if self._write_errors:
            level, message = ERROR, f'{self._write_errors} write errors'
        elif self._skipped:
            level, message = WARN, f'recording {len(self._subs)} topics, {len(self._skipped)} skipped'
        else:
            level, message = OK, f'recording {len(self._subs)} topics'
        values = {
            'bag': self.output,
            'topics': str(len(self._subs)),
            'messages': str(self.writer.message_count),
            'megabytes': f'{self.writer.bytes_written / 1e6:.3f}',
            'flushes': str(self.writer.flush_count),
            'elapsed_s': f'{time.monotonic() - self._started:.1f}',
        }
        values.update({f'skipped {t}': r for t, r in self._skipped.items()})
        self.diagnostics.publish_status('bihap recorder', level, message, values)

    def close_bag(self) -> None:
        """Finalise the bag (idempotent)."""
        self.writer.close()

    # ---------------------------------------------------------------- run_bag_node
    def start(self) -> None:
        """Nothing to start: the subscriptions record as soon as the node spins."""

    def done(self) -> bool:
        """A recorder records until it is stopped."""
        return False

    def drain_progress(self) -> int:
        """Messages written so far: after Ctrl-C the node spins until this stands still, so the
        messages its readers already hold are written before the bag closes."""
        return self.writer.message_count

    def close(self) -> str:
        """Finalise the bag; the summary line."""
        self.close_bag()
        return f'wrote {self.writer.message_count} messages to {self.output}'


def main(args: Sequence[str] | None = None, *, parameter_overrides: list[Parameter] | None = None) -> int:
    """Run the recorder until SIGINT/SIGTERM; 0 on a clean finish, 1 when it cannot start (the bag),
    2 for bad parameters (one line on stderr)."""
    return run_bag_node(lambda: RecorderNode(parameter_overrides=parameter_overrides), 'recorder', args)


if __name__ == '__main__':
    sys.exit(main())
