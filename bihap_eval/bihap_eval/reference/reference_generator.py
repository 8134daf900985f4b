"""ROS 2 node ``reference_generator``: publishes the end-effect target EF_t as a waveform.

Topic (out): ``/bihap/end_effect_target`` (geometry_msgs/PoseStamped): orientation =
rotation by θ(t) about z (ROS quaternion order), position zero, ``header.stamp`` =
the node clock's time at which θ was evaluated, so a subscriber can check each
message against the formula of :mod:`bihap_eval.reference.waveforms`.
Topic (out): ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) at 1 Hz (steady clock).
Lockstep graphs (the clock advances only when the policy answers, and the policy waits for the
target of the observation it holds) need every target to arrive: the first one is published at
the first /clock tick (a wall-clock poll sees the clock start within :data:`POLL_S`: rcl resets
the node's timer when sim time becomes active, so the timer may first fire a tick later, which
in a lockstep graph never comes), and while the stream stands still the last
target is sent again, once, to readers that matched after it went out
(:class:`bihap_eval.reference.late_readers.LateReaderResend`; counted ``late_reader_resends``).

Parameters (all can be changed at run time; invalid values are rejected):

``waveform`` (str)       sine | square | constant | step
``amplitude`` (rad)      A
``omega``                ω (rad per control step, or rad/s; see ``time_base``)
``time_base`` (str)      step | second
``control_period`` (s)   Δt of the "step" time base (0.04 s: the simulator's control step)
``phase`` (rad)          φ
``offset`` (rad)         θ₀
``step_time`` (s)        t_step of the step waveform
``rate`` (Hz)            publishing rate (timer on the node clock: sim time with use_sim_time)
``frame_id`` (str)       header.frame_id
``time_origin`` (s)      node-clock time of t = 0; < 0: the first tick with a valid clock
                         (with use_sim_time: the first /clock received; re-anchored
                         when sim time jumps backwards, e.g. after a reset)
``lead_periods`` (int)   publish θ(t + n/rate) at the tick of t, stamped t + n/rate (0: θ(t)).
                         In a lockstep graph the target of step k + 1 then travels while the
                         simulator computes step k, instead of after it (two hops off every
                         step); a policy on ``wait_for_target`` still uses each target only
                         from its own stamp on

The table is :data:`bihap_eval.reference.params.PARAMETERS`, validated by the pure
:func:`bihap_eval.reference.params.reference_node_config`. Bad parameters at start-up: one line
on stderr, exit 2; SIGINT/SIGTERM: exit 0 (bihap_common.node_main.run_node).
"""
from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from bihap_common.angles import yaw_to_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.param_change import change_error, merged
from bihap_common.params import declare_parameters
from bihap_common.qos import recorded_stream_qos
from bihap_eval.reference.late_readers import LateReaderResend
from bihap_eval.reference.params import MAX_RATE, PARAMETERS, reference_node_config
from bihap_eval.reference.waveforms import reference_yaw

__all__ = ["ReferenceGeneratorNode", "PARAMETERS", "MAX_RATE", "main"]

TOPIC = "/bihap/end_effect_target"
NODE_NAME = "reference_generator"


POLL_S = 0.02
"""s (wall) between polls of the clock's start and of late readers."""

MAX_CATCH_UP_PERIODS = 25
"""Most periods a lead generator catches up at one tick (1 s at 25 Hz; a longer gap is a jump)."""


class ReferenceGeneratorNode(Node):
    """Publishes θ(t) of :mod:`bihap_eval.reference.waveforms` as PoseStamped on the EF_t topic."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self._config = reference_node_config(self._values).reference  # ValueError -> run_node: exit 2
        self._origin_ns: int | None = None
        self._last_ns: int | None = None
        self._last_at_ns: int | None = None  # stamp of the last message published
        self._published = 0
        self._published_at_last_diag = 0
        self._origin_resets = 0
        self._last_msg: PoseStamped | None = None
        self._late = LateReaderResend()
        self._late_resends = 0
        self._pub = self.create_publisher(PoseStamped, TOPIC, recorded_stream_qos())
        self.diagnostics = DiagnosticsPublisher(self, "bihap_eval")
        self._timer = self.create_timer(1.0 / self._values["rate"], self._tick)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_diag_ns = self._steady.now().nanoseconds
        self._diag_timer = self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self._poll_timer = self.create_timer(POLL_S, self._poll, clock=self._steady)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f"publishing {TOPIC}: {self._config.describe()} at {self._values['rate']:g} Hz "
            f"({'sim' if self._use_sim_time() else 'wall'} time)")

    # ---------------------------------------------------------------- parameters
    def _use_sim_time(self) -> bool:
        try:
            return bool(self.get_parameter("use_sim_time").value)
        except ParameterUninitializedException:
            return False

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        """Reject a parameter change that makes an invalid configuration."""
        reason = change_error(self._values, params, reference_node_config)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        """Take an accepted change into use (new rate: new timer; new origin: re-anchor)."""
        old_rate = self._values["rate"]
        self._values = merged(self._values, params)
        self._config = reference_node_config(self._values).reference
        if any(p.name == "time_origin" for p in params):
            self._origin_ns = None
        if self._values["rate"] != old_rate:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._values["rate"], self._tick)
        self.get_logger().info(f"now {self._config.describe()} at {self._values['rate']:g} Hz")

    # ------------------------------------------------------------------ publish
    def _poll(self) -> None:
        """Wall-clock poll: publish for the first clock tick if the timer has not (sim time), and
        send the last target again to late readers of a stalled stream."""
        if self._last_ns is None:
            self._tick()
        if self._last_msg is not None and self._late.due(self._steady_s(), self._pub.get_subscription_count()):
            self._pub.publish(self._last_msg)
            self._late_resends += 1

    def _tick(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0:
            return  # sim time not received yet
        if now_ns == self._last_ns:
            return  # this clock tick was published already (by _poll, or a timer that fired twice)
        if self._last_ns is not None and now_ns < self._last_ns and self._values["time_origin"] < 0:
            self._origin_ns = None  # sim time jumped back (reset): restart the reference
            self._origin_resets += 1
        self._last_ns = now_ns
        if self._origin_ns is None:
            origin = self._values["time_origin"]
            self._origin_ns = now_ns if origin < 0 else int(round(origin * 1e9))
        for at_ns in self._stamps_due(now_ns):
            self._publish_at(at_ns)

    def _stamps_due(self, now_ns: int) -> list[int]:
        """Stamps (ns) to publish at a tick of ``now_ns``: ``now_ns`` itself without a lead.
        With ``lead_periods`` n: now + n periods, and first every period since the last one
        published that the ticks skipped (up to :data:`MAX_CATCH_UP_PERIODS`; past that, or
        after a jump back, only the new one). Without a lead the lockstep graph waits for each
        target, so no tick is missed; with one it does not, and a generator that fell behind
        (/clock ticks taken as one: a timer that fired late on a loaded machine, two ticks at a
        test's start in a stressed run) must not leave a step without its target."""
        lead = self._values["lead_periods"]
        if lead == 0:
            return [now_ns]
        period_ns = int(round(1e9 / self._values["rate"]))
        at_ns, last = now_ns + lead * period_ns, self._last_at_ns
        if last is not None and 0 <= at_ns - last <= (lead + MAX_CATCH_UP_PERIODS) * period_ns:
            return list(range(last + period_ns, at_ns + 1, period_ns))  # empty: this stamp is out
        return [at_ns]

    def _publish_at(self, at_ns: int) -> None:
        t = (at_ns - self._origin_ns) * 1e-9
        yaw = reference_yaw(t, self._config)
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(at_ns, 1_000_000_000)
        msg.header.frame_id = self._values["frame_id"]
        q = yaw_to_quaternion(yaw)
        msg.pose.orientation.x, msg.pose.orientation.y = q[0], q[1]
        msg.pose.orientation.z, msg.pose.orientation.w = q[2], q[3]
        self._pub.publish(msg)
        self._late.published(self._steady_s(), self._pub.get_subscription_count())
        self._last_msg = msg
        self._published += 1
        self._last_at_ns = at_ns

    def _steady_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _diagnostics(self) -> None:
        now_ns = self._steady.now().nanoseconds
        dt = max((now_ns - self._last_diag_ns) * 1e-9, 1e-9)
        rate = (self._published - self._published_at_last_diag) / dt
        self._last_diag_ns, self._published_at_last_diag = now_ns, self._published
        if rate > 0.0:
            level, message = OK, f"publishing {self._config.describe()}"
        else:
            level = WARN
            message = "waiting for /clock (use_sim_time)" if self._use_sim_time() else "not publishing"
        values = {"topic": TOPIC, "reference": self._config.describe(), "time_base": self._config.time_base,
                  "rate_set_hz": f"{self._values['rate']:g}", "rate_measured_hz": f"{rate:.2f}",
                  "published": self._published, "origin_resets": self._origin_resets,
                  "late_reader_resends": self._late_resends}
        self.diagnostics.publish_status(f"{self.get_name()}: end-effect target", level, message, values)


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_eval reference_generator``): exit 0 after
    SIGINT/SIGTERM, 2 for bad parameters, 1 for a crash."""
    return run_node(ReferenceGeneratorNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
