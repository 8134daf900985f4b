"""ROS 2 node ``feedback_node``: a thin shell over :class:`~bihap_feedback.strategy.FeedbackStrategy`.

Subscribes
    /bihap/object/pose        geometry_msgs/PoseStamped   cube pose (best effort; read from its bytes,
                                                          like the target: ``_pose_bytes_yaw``)
    /bihap/task/goal          geometry_msgs/PoseStamped   task target (reliable, on change)
    /bihap/end_effect_target  geometry_msgs/PoseStamped   goal when no task goal is known and
                                                          ``goal_fallback_to_target`` (best effort)
    /bihap/device/state       bihap_msgs/DeviceState      flywheel_speed for the momentum budget
    /bihap/hand/observation   bihap_msgs/HandObservation  only its ``object_dropped`` flag
Publishes (event-driven, see below)
    /bihap/feedback/command   bihap_msgs/FeedbackCommand
    /bihap/feedback/state     bihap_msgs/FeedbackState    only while someone subscribes
    /diagnostics              diagnostic_msgs/DiagnosticArray, 1 Hz on the steady clock

Event-driven (``event_driven`` true, the default): the strategy runs and the command is
published as soon as a new object pose, a changed task goal (a repeat of the goal in force, as a
game sends with every scored pose, changes no input: no step), end-effect target (while it is
the goal) or device connection change arrives, so a pose is answered in one callback instead of waiting up
to a timer period. A keep-alive timer at ``rate_hz`` (node clock) steps only when no event did
for a period: it turns stale inputs into a zero command and keeps the device's command
watchdog fed. The end-effect target is subscribed only while it can be the goal (no task goal
counts and ``goal_fallback_to_target``). With ``event_driven`` false the node steps on the
``rate_hz`` timer only (the behaviour before; kept for comparison in the loop benchmark).

Input freshness is measured on the node clock from the time a message was
received. An object pose or fallback target older than ``input_timeout``, a
missing goal, or any non-finite field gives a zero command (state UNKNOWN,
``inputs_valid`` false) and a WARN on /diagnostics. The task goal is an on-change
topic: it holds until replaced, or for ``task_goal_timeout`` seconds when that is
> 0. Device state and the drop flag are optional: when stale the momentum taper
is off (washout still applies) and the object is taken as not dropped. That logic (goal
selection, staleness, the keep-alive rule, a pose's yaw) is the rclpy-free core
:mod:`bihap_feedback.inputs`; this node only wires topics to it.

Parameters: :data:`bihap_feedback.params.PARAMETERS` (node-level ones, then every
FeedbackParams field). Bad parameters: one line on stderr, exit 2; SIGINT/SIGTERM: exit 0
(bihap_common.node_main.run_node).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.params import declare_parameters
from bihap_common.serialized_stamped import StampedTailReader, checked_template
from bihap_msgs.msg import DeviceState, FeedbackCommand, FeedbackState, HandObservation
from bihap_msgs.msg import TaskState as TaskStateMsg

from .inputs import FeedbackInputs, InputSlot, keepalive_due, pose_yaw
from .params import NODE_PARAMETERS, PARAMETERS, check_parameter_changes, feedback_node_config, param_specs
from .strategy import FeedbackOutput, FeedbackStrategy

__all__ = ["FeedbackNode", "NODE_PARAMS", "main"]

_STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
_GOAL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

#: name -> (default, low, high, description) of the node-level parameters (a view of NODE_PARAMETERS)
NODE_PARAMS: dict[str, tuple[Any, float, float, str]] = {
    p.name: (p.default, 0.0 if p.min is None else p.min, 0.0 if p.max is None else p.max, p.description)
    for p in NODE_PARAMETERS}


COMMAND_TAIL = "3dB"
"""FeedbackCommand's fields after the header: torque, vibration amplitude and frequency
(float64), the task state (uint8)."""


def _command_message(frame_id: str, sec: int, nanosec: int, v) -> FeedbackCommand:
    """A FeedbackCommand filled field by field (what the command template is checked against)."""
    cmd = FeedbackCommand()
    cmd.header.frame_id, cmd.header.stamp.sec, cmd.header.stamp.nanosec = frame_id, sec, nanosec
    cmd.torque, cmd.vibration_amplitude, cmd.vibration_frequency = float(v[0]), float(v[1]), float(v[2])
    cmd.task_state = TaskStateMsg(state=int(v[3]))
    return cmd


def _pose_yaw(msg: PoseStamped) -> float:
    """Yaw (rad) of a pose, NaN when any pose field is non-finite or the quaternion is zero."""
    p, q = msg.pose.position, msg.pose.orientation
    return pose_yaw((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


_POSE_TAIL = StampedTailReader(7)
"""A PoseStamped's position and orientation read from its CDR bytes (``raw=True``)."""


def _pose_bytes_yaw(data: bytes) -> float:
    """Yaw (rad) of a PoseStamped's CDR bytes, as :func:`_pose_yaw`; ``ValueError`` for bytes that
    are not one (too short, not little-endian CDR).

    The object pose (every simulator step) and the fallback end-effect target (200 Hz) are taken
    as bytes: rclpy's conversion of a received PoseStamped into Python objects cost ~50 us of the
    ~70 us that answering a pose took here (``rclpy.serialization.deserialize_message``, warm),
    on the path from a pose to the device's torque frame (issue 18)."""
    v = _POSE_TAIL.read(data)[2]
    return pose_yaw(v[0:3], v[3:7])


class FeedbackNode(Node):
    """Error-adaptive feedback node; parameters: every FeedbackParams field + NODE_PARAMS."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("feedback_node", **kwargs)
        config = feedback_node_config(declare_parameters(self, PARAMETERS))  # ValueError -> run_node
        self._strategy = FeedbackStrategy(config.strategy)
        self._rate_hz = config.rate_hz
        self._event_driven = config.event_driven
        self._inputs = FeedbackInputs(
            input_timeout=config.input_timeout, task_goal_timeout=config.task_goal_timeout,
            goal_fallback_to_target=config.goal_fallback_to_target)
        self._last_step_ns: int | None = None
        self._last_step_was_event = False
        self._target_sub = None
        self._last: FeedbackOutput | None = None
        self._last_reason = "starting"
        self._goal_source = "none"
        self._counts = {"updates": 0, "invalid_updates": 0, "rejected_messages": 0,
                        "rejected_parameter_sets": 0}
        self._window_invalid = 0
        self._window_rejected = 0
        self._window_updates = 0

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self.create_subscription(PoseStamped, "/bihap/object/pose", self._on_object_bytes, _STREAM_QOS,
                                 raw=True)
        self.create_subscription(PoseStamped, "/bihap/task/goal", self._on_task_goal, _GOAL_QOS)
        self._update_target_subscription()
        self.create_subscription(DeviceState, "/bihap/device/state", self._on_device, _STREAM_QOS)
        self.create_subscription(HandObservation, "/bihap/hand/observation", self._on_observation,
                                 _STREAM_QOS)
        self._cmd_pub = self.create_publisher(FeedbackCommand, "/bihap/feedback/command", 10)
        # the command is published as bytes re-packed in place (~50 us less per pose than
        # building the message); the layout is checked here, at start-up
        self._cmd_raw = checked_template(FeedbackCommand, COMMAND_TAIL, _command_message,
                                         values=(0.0125, 0.5, 125.0, int(TaskStateMsg.FAR)))
        self._state_pub = self.create_publisher(FeedbackState, "/bihap/feedback/state", 10)
        self.diagnostics = DiagnosticsPublisher(self, "bihap_feedback")
        self._timer = self.create_timer(1.0 / self._rate_hz, self._on_timer)
        self._diag_timer = self.create_timer(
            1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"feedback_node up: {'event-driven, keep-alive ' if self._event_driven else ''}{self._rate_hz:g} Hz, "
            f"input_timeout {self._inputs.input_timeout:g} s, "
            f"goal fallback to target {'on' if self._inputs.goal_fallback_to_target else 'off'}")

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _store_yaw(self, yaw: float, name: str, topic: str, now: Time) -> None:
        if not self._inputs.store_yaw(name, yaw, now.nanoseconds):
            self._reject(f"non-finite or zero-norm pose on {topic}")

    def _store_pose_bytes(self, data: bytes, name: str, topic: str) -> None:
        """Store the yaw of a pose's bytes and step (event-driven); unreadable bytes are dropped
        and counted, the input left as it was."""
        try:
            yaw = _pose_bytes_yaw(data)
        except ValueError as exc:
            self._reject(f"unreadable message on {topic} (dropped): {exc}")
            return
        now = self.get_clock().now()
        self._store_yaw(yaw, name, topic, now)
        if self._event_driven:
            self._step(now=now)

    def _on_object_bytes(self, data: bytes) -> None:
        self._store_pose_bytes(data, "object", "/bihap/object/pose")

    def _on_task_goal(self, msg: PoseStamped) -> None:
        ok, news = self._inputs.store_task_goal(_pose_yaw(msg), self._now_ns())
        if not ok:
            self._reject("non-finite or zero-norm pose on /bihap/task/goal")
        self._update_target_subscription()
        if self._event_driven and news:
            self._step()  # a repeat of the goal in force changes no input: no step, no command

    def _on_target_bytes(self, data: bytes) -> None:
        self._store_pose_bytes(data, "target", "/bihap/end_effect_target")

    def _on_device(self, msg: DeviceState) -> None:
        speed = float(msg.flywheel_speed)
        if not math.isfinite(speed):
            self._reject("non-finite flywheel_speed on /bihap/device/state")
        if self._inputs.store_device(speed, bool(msg.connected), self._now_ns()) and self._event_driven:
            self._step()  # connection change: the momentum taper switches

    def _on_observation(self, msg: HandObservation) -> None:
        self._inputs.store_dropped(bool(msg.object_dropped), self._now_ns())

    def _update_target_subscription(self) -> None:
        """Subscribe to the end-effect target only while it can be the goal."""
        wanted = self._inputs.wants_target(self._now_ns())
        if wanted and self._target_sub is None:
            self._target_sub = self.create_subscription(
                PoseStamped, "/bihap/end_effect_target", self._on_target_bytes, _STREAM_QOS, raw=True)
        elif not wanted and self._target_sub is not None:
            self.destroy_subscription(self._target_sub)
            self._target_sub = None
            self._inputs.target = InputSlot()

    def _reject(self, what: str) -> None:
        self._counts["rejected_messages"] += 1
        self._window_rejected += 1
        self.get_logger().warning(what, throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ control step
    def _on_timer(self) -> None:
        """Keep-alive (event-driven) or the control rate (timer-driven)."""
        self._update_target_subscription()
        if keepalive_due(self._now_ns(), self._last_step_ns, int(1e9 / self._rate_hz), self._event_driven,
                         self._last_step_was_event):
            self._step(event=False)

    def _step(self, event: bool = True, now: Time | None = None) -> None:
        """Run the strategy and publish; ``event``: an input's arrival (else the timer's tick);
        ``now``: the node clock's time of that arrival (None: read it here)."""
        if now is None:
            now = self.get_clock().now()
        now_ns = now.nanoseconds
        if now_ns == 0:
            return  # use_sim_time before the first /clock: no time yet (a timer would not fire either)
        t = now_ns * 1e-9
        inp = self._inputs.step_inputs(now_ns)
        reason = inp.reason
        if reason:
            out = self._strategy.invalid(t, dropped=inp.dropped)
        else:
            out = self._strategy.update(t, inp.goal, inp.object_yaw, dropped=inp.dropped,
                                        flywheel_speed=inp.flywheel_speed)
            if not out.inputs_valid:
                reason = "non-finite flywheel speed"
        self._goal_source = inp.goal_source if inp.goal is not None else "none"
        self._last, self._last_reason = out, reason
        self._last_step_ns, self._last_step_was_event = now_ns, event
        self._counts["updates"] += 1
        self._window_updates += 1
        if not out.inputs_valid:
            self._counts["invalid_updates"] += 1
            self._window_invalid += 1
        self._publish(now, out)

    def _publish(self, now: Time, out: FeedbackOutput) -> None:
        """The command (always), then the state (only while subscribed: nothing reads it otherwise)."""
        sec, nanosec = divmod(now.nanoseconds, 1_000_000_000)
        self._cmd_pub.publish(self._cmd_raw.pack(sec, nanosec, (
            float(out.torque), float(out.vibration_amplitude), float(out.vibration_frequency), int(out.state))))
        if not self._state_pub.get_subscription_count():
            return
        st = FeedbackState()
        st.header.stamp = now.to_msg()
        st.task_state = TaskStateMsg(state=int(out.state))
        for name in ("goal_yaw", "object_yaw", "error", "error_rate", "workload", "theta_s",
                     "theta_n", "stiffness", "damping", "torque_unlimited", "torque",
                     "vibration_amplitude", "vibration_frequency"):
            setattr(st, name, float(getattr(out, name)))
        st.inputs_valid = bool(out.inputs_valid)
        self._state_pub.publish(st)

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change as a whole; reject it with a reason."""
        changes = {p.name: p.value for p in parameters}
        try:
            check_parameter_changes(changes, self._strategy.params)
        except (ValueError, TypeError) as exc:
            self._counts["rejected_parameter_sets"] += 1
            self.get_logger().warning(f"parameter change rejected: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters: list[Parameter]) -> None:
        """Apply an accepted change."""
        strategy_names = {s.name for s in param_specs()}
        changes = {p.name: p.value for p in parameters}
        strategy_changes = {k: float(v) for k, v in changes.items() if k in strategy_names}
        if strategy_changes:
            self._strategy.set_params(dataclasses.replace(self._strategy.params, **strategy_changes))
        if "input_timeout" in changes:
            self._inputs.input_timeout = float(changes["input_timeout"])
        if "task_goal_timeout" in changes:
            self._inputs.task_goal_timeout = float(changes["task_goal_timeout"])
        if "goal_fallback_to_target" in changes:
            self._inputs.goal_fallback_to_target = bool(changes["goal_fallback_to_target"])
            self._update_target_subscription()
        if "event_driven" in changes:
            self._event_driven = bool(changes["event_driven"])
        if "rate_hz" in changes and float(changes["rate_hz"]) != self._rate_hz:
            self._rate_hz = float(changes["rate_hz"])
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._rate_hz, self._on_timer)
        self.get_logger().info("parameters updated: " + ", ".join(
            f"{k}={v}" for k, v in changes.items()))

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self) -> None:
        now_ns = self._now_ns()
        out, reason = self._last, self._last_reason
        problems = []
        if out is None:
            problems.append("no control step yet (is the clock running?)")
        elif not out.inputs_valid:
            problems.append(f"zero output: {reason}")
        if self._window_invalid:
            problems.append(f"{self._window_invalid}/{self._window_updates} steps with invalid inputs")
        if self._window_rejected:
            problems.append(f"{self._window_rejected} non-finite messages rejected")
        level, message = (WARN, "; ".join(problems)) if problems else (OK, f"ok, goal from {self._goal_source}")

        values = {
            "state": out.state.name if out is not None else "NONE",
            "inputs_valid": str(out.inputs_valid if out is not None else False),
            "goal_source": self._goal_source,
            "object_pose_age_s": self._inputs.object.age_text(now_ns),
            "task_goal_age_s": self._inputs.task_goal.age_text(now_ns),
            "end_effect_target_age_s": (self._inputs.target.age_text(now_ns) if self._target_sub is not None
                                        else "not subscribed (task goal set)"),
            "device_state_age_s": self._inputs.flywheel.age_text(now_ns),
            "event_driven": str(self._event_driven),
            "torque_Nm": f"{out.torque:.5f}" if out is not None else "0",
            "workload": f"{out.workload:.3f}" if out is not None else "nan",
            "momentum_scale": f"{out.momentum_scale:.3f}" if out is not None else "1",
            "rate_hz": f"{self._rate_hz:g}",
            "steps_last_period": str(self._window_updates),
        }
        values.update({k: str(v) for k, v in self._counts.items()})
        self.diagnostics.publish_status(f"{self.get_name()}: error-adaptive feedback", level, message, values)
        self._window_invalid = self._window_rejected = self._window_updates = 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run bihap_feedback feedback_node``.

    Exit codes: 0 after SIGINT/SIGTERM / external shutdown, 2 for invalid parameters at start-up,
    1 for a crash.
    """
    return run_node(FeedbackNode, "feedback_node", args)


if __name__ == "__main__":
    sys.exit(main())
