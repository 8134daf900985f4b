"""ROS 2 node ``feedback_node``: a thin shell over :class:`~bihap_feedback.strategy.FeedbackStrategy`.

Subscribes
    /bihap/object/pose        geometry_msgs/PoseStamped   cube pose (best effort)
    /bihap/task/goal          geometry_msgs/PoseStamped   task target (reliable, on change)
    /bihap/end_effect_target  geometry_msgs/PoseStamped   goal when no task goal is known and
                                                          ``goal_fallback_to_target`` (best effort)
    /bihap/device/state       bihap_msgs/DeviceState      flywheel_speed for the momentum budget
    /bihap/hand/observation   bihap_msgs/HandObservation  only its ``object_dropped`` flag
Publishes, on a timer at ``rate_hz`` on the node clock (sim time works)
    /bihap/feedback/command   bihap_msgs/FeedbackCommand
    /bihap/feedback/state     bihap_msgs/FeedbackState
    /diagnostics              diagnostic_msgs/DiagnosticArray, 1 Hz on the steady clock

Input freshness is measured on the node clock from the time a message was
received. An object pose or fallback target older than ``input_timeout``, a
missing goal, or any non-finite field gives a zero command (state UNKNOWN,
``inputs_valid`` false) and a WARN on /diagnostics. The task goal is an on-change
topic: it holds until replaced, or for ``task_goal_timeout`` seconds when that is
> 0. Device state and the drop flag are optional: when stale the momentum taper
is off (washout still applies) and the object is taken as not dropped.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable

import rclpy
from bihap_msgs.msg import DeviceState, FeedbackCommand, FeedbackState, HandObservation
from bihap_msgs.msg import TaskState as TaskStateMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time

from .geometry import YawUnwrapper, is_finite, yaw_from_quaternion
from .params import FeedbackParams, param_specs
from .strategy import FeedbackOutput, FeedbackStrategy

__all__ = ["FeedbackNode", "NODE_PARAMS", "main"]

_STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
_GOAL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# name: (default, low, high, description) -- node-level parameters (not strategy ones).
NODE_PARAMS: dict[str, tuple[Any, float, float, str]] = {
    "rate_hz": (25.0, 1.0, 1000.0, "control rate of the feedback timer (Hz, node clock)"),
    "input_timeout": (0.2, 0.001, 10.0,
                      "object pose / fallback target / device state older than this is stale (s)"),
    "task_goal_timeout": (0.0, 0.0, 3600.0,
                          "a task goal older than this no longer counts (s); 0 = holds until replaced"),
    "goal_fallback_to_target": (True, 0.0, 0.0,
                                "use /bihap/end_effect_target as the goal while no task goal is known"),
}


@dataclass
class _Input:
    """Latest value of one input and when it was received (node clock, ns)."""

    value: float = math.nan
    received_ns: int | None = None

    def age(self, now_ns: int) -> float:
        """Seconds since receipt; +inf when never received or received 'in the future'."""
        if self.received_ns is None or now_ns < self.received_ns:
            return math.inf
        return (now_ns - self.received_ns) * 1e-9


def _pose_yaw(msg: PoseStamped) -> float:
    """Yaw (rad) of a pose, NaN when any pose field is non-finite or the quaternion is zero."""
    p, q = msg.pose.position, msg.pose.orientation
    if not is_finite(p.x, p.y, p.z):
        return math.nan
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


class FeedbackNode(Node):
    """Error-adaptive feedback node; parameters: every FeedbackParams field + NODE_PARAMS."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("feedback_node", **kwargs)
        for name, (default, low, high, text) in NODE_PARAMS.items():
            desc = ParameterDescriptor(name=name, description=text)
            if isinstance(default, bool):
                desc.type = ParameterType.PARAMETER_BOOL
            else:
                desc.type = ParameterType.PARAMETER_DOUBLE
                desc.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
            self.declare_parameter(name, default, desc)
        for spec in param_specs():
            desc = ParameterDescriptor(
                name=spec.name, type=ParameterType.PARAMETER_DOUBLE,
                description=f"{spec.description} ({spec.unit}, {spec.range_text()})",
                floating_point_range=[FloatingPointRange(
                    from_value=float(spec.low), to_value=float(spec.high), step=0.0)])
            self.declare_parameter(spec.name, float(spec.default), desc)

        params = FeedbackParams.from_mapping(
            {s.name: self.get_parameter(s.name).value for s in param_specs()})  # ValueError -> main
        self._strategy = FeedbackStrategy(params)
        self._rate_hz = float(self.get_parameter("rate_hz").value)
        self._input_timeout = float(self.get_parameter("input_timeout").value)
        self._task_goal_timeout = float(self.get_parameter("task_goal_timeout").value)
        self._fallback = bool(self.get_parameter("goal_fallback_to_target").value)

        self._object = _Input()
        self._task_goal = _Input()
        self._target = _Input()
        self._flywheel = _Input()
        self._flywheel_connected = False
        self._dropped = _Input(value=0.0)
        self._object_unwrap = YawUnwrapper()
        self._task_goal_unwrap = YawUnwrapper()
        self._target_unwrap = YawUnwrapper()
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

        self.create_subscription(PoseStamped, "/bihap/object/pose", self._on_object, _STREAM_QOS)
        self.create_subscription(PoseStamped, "/bihap/task/goal", self._on_task_goal, _GOAL_QOS)
        self.create_subscription(PoseStamped, "/bihap/end_effect_target", self._on_target, _STREAM_QOS)
        self.create_subscription(DeviceState, "/bihap/device/state", self._on_device, _STREAM_QOS)
        self.create_subscription(HandObservation, "/bihap/hand/observation", self._on_observation,
                                 _STREAM_QOS)
        self._cmd_pub = self.create_publisher(FeedbackCommand, "/bihap/feedback/command", 10)
        self._state_pub = self.create_publisher(FeedbackState, "/bihap/feedback/state", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._timer = self.create_timer(1.0 / self._rate_hz, self._on_timer)
        self._diag_timer = self.create_timer(
            1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"feedback_node up: {self._rate_hz:g} Hz, input_timeout {self._input_timeout:g} s, "
            f"goal fallback to target {'on' if self._fallback else 'off'}")

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _store_pose(self, msg: PoseStamped, slot: _Input, unwrap: YawUnwrapper, topic: str) -> None:
        yaw = _pose_yaw(msg)
        if not math.isfinite(yaw):
            self._reject(f"non-finite or zero-norm pose on {topic}")
            slot.value = math.nan  # poisons the input until a good message arrives
        else:
            slot.value = unwrap(yaw)
        slot.received_ns = self._now_ns()

    def _on_object(self, msg: PoseStamped) -> None:
        self._store_pose(msg, self._object, self._object_unwrap, "/bihap/object/pose")

    def _on_task_goal(self, msg: PoseStamped) -> None:
        self._store_pose(msg, self._task_goal, self._task_goal_unwrap, "/bihap/task/goal")

    def _on_target(self, msg: PoseStamped) -> None:
        self._store_pose(msg, self._target, self._target_unwrap, "/bihap/end_effect_target")

    def _on_device(self, msg: DeviceState) -> None:
        speed = float(msg.flywheel_speed)
        if not math.isfinite(speed):
            self._reject("non-finite flywheel_speed on /bihap/device/state")
        self._flywheel.value = speed  # NaN is kept: it makes the next step invalid (zero output)
        self._flywheel_connected = bool(msg.connected)
        self._flywheel.received_ns = self._now_ns()

    def _on_observation(self, msg: HandObservation) -> None:
        self._dropped.value = 1.0 if msg.object_dropped else 0.0
        self._dropped.received_ns = self._now_ns()

    def _reject(self, what: str) -> None:
        self._counts["rejected_messages"] += 1
        self._window_rejected += 1
        self.get_logger().warning(what, throttle_duration_sec=1.0)

    # ------------------------------------------------------------------ control step
    def _select_goal(self, now_ns: int) -> tuple[float | None, str]:
        """(goal yaw or None, reason/source)."""
        age = self._task_goal.age(now_ns)
        task_ok = self._task_goal.received_ns is not None and (
            self._task_goal_timeout <= 0.0 or age <= self._task_goal_timeout)
        if task_ok:
            if not math.isfinite(self._task_goal.value):
                return None, "task goal non-finite"
            return self._task_goal.value, "task"
        if not self._fallback:
            return None, "no task goal (fallback off)"
        if self._target.received_ns is None:
            return None, "no goal: neither task goal nor end-effect target received"
        age = self._target.age(now_ns)
        if age > self._input_timeout:
            return None, f"end-effect target stale ({age:.3f} s)"
        if not math.isfinite(self._target.value):
            return None, "end-effect target non-finite"
        return self._target.value, "end_effect_target"

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        now_ns = now.nanoseconds
        t = now_ns * 1e-9
        goal, source = self._select_goal(now_ns)
        obj_age = self._object.age(now_ns)
        reason = ""
        if self._object.received_ns is None:
            reason = "no object pose received"
        elif obj_age > self._input_timeout:
            reason = f"object pose stale ({obj_age:.3f} s)"
        elif not math.isfinite(self._object.value):
            reason = "object pose non-finite"
        elif goal is None:
            reason = source
        flywheel: float | None = None
        if self._flywheel_connected and self._flywheel.age(now_ns) <= self._input_timeout:
            flywheel = self._flywheel.value  # a disconnected device's speed means nothing
        dropped = self._dropped.age(now_ns) <= self._input_timeout and self._dropped.value > 0.5

        if reason:
            out = self._strategy.invalid(t, dropped=dropped)
        else:
            out = self._strategy.update(t, goal, self._object.value, dropped=dropped,
                                        flywheel_speed=flywheel)
            if not out.inputs_valid:
                reason = "non-finite flywheel speed"
        self._goal_source = source if goal is not None else "none"
        self._last, self._last_reason = out, reason
        self._counts["updates"] += 1
        self._window_updates += 1
        if not out.inputs_valid:
            self._counts["invalid_updates"] += 1
            self._window_invalid += 1
        self._publish(now, out)

    def _publish(self, now: Time, out: FeedbackOutput) -> None:
        stamp = now.to_msg()
        state_msg = TaskStateMsg(state=int(out.state))
        cmd = FeedbackCommand()
        cmd.header.stamp = stamp
        cmd.torque = float(out.torque)
        cmd.vibration_amplitude = float(out.vibration_amplitude)
        cmd.vibration_frequency = float(out.vibration_frequency)
        cmd.task_state = state_msg
        self._cmd_pub.publish(cmd)

        st = FeedbackState()
        st.header.stamp = stamp
        st.task_state = state_msg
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
        strategy_names = {s.name for s in param_specs()}
        try:
            for name, value in changes.items():
                if name in NODE_PARAMS:
                    default, low, high, _ = NODE_PARAMS[name]
                    if isinstance(default, bool):
                        if not isinstance(value, bool):
                            raise ValueError(f"{name}: expected a bool, got {value!r}")
                    elif isinstance(value, bool) or not isinstance(value, (int, float)) \
                            or not math.isfinite(value) or not low <= value <= high:
                        raise ValueError(f"{name}: {value!r} is outside [{low:g}, {high:g}]")
            strategy_changes = {k: v for k, v in changes.items() if k in strategy_names}
            if strategy_changes:
                for name, value in strategy_changes.items():
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise ValueError(f"{name}: expected a number, got {value!r}")
                dataclasses.replace(
                    self._strategy.params,
                    **{k: float(v) for k, v in strategy_changes.items()}).validate()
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
            self._input_timeout = float(changes["input_timeout"])
        if "task_goal_timeout" in changes:
            self._task_goal_timeout = float(changes["task_goal_timeout"])
        if "goal_fallback_to_target" in changes:
            self._fallback = bool(changes["goal_fallback_to_target"])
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
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: error-adaptive feedback"
        status.hardware_id = "bihap_feedback"
        problems = []
        if out is None:
            problems.append("no control step yet (is the clock running?)")
        elif not out.inputs_valid:
            problems.append(f"zero output: {reason}")
        if self._window_invalid:
            problems.append(f"{self._window_invalid}/{self._window_updates} steps with invalid inputs")
        if self._window_rejected:
            problems.append(f"{self._window_rejected} non-finite messages rejected")
        if problems:
            status.level = DiagnosticStatus.WARN
            status.message = "; ".join(problems)
        else:
            status.level = DiagnosticStatus.OK
            status.message = f"ok, goal from {self._goal_source}"

        def age_text(slot: _Input) -> str:
            a = slot.age(now_ns)
            return "never" if math.isinf(a) else f"{a:.3f}"

        values = {
            "state": out.state.name if out is not None else "NONE",
            "inputs_valid": str(out.inputs_valid if out is not None else False),
            "goal_source": self._goal_source,
            "object_pose_age_s": age_text(self._object),
            "task_goal_age_s": age_text(self._task_goal),
            "end_effect_target_age_s": age_text(self._target),
            "device_state_age_s": age_text(self._flywheel),
            "torque_Nm": f"{out.torque:.5f}" if out is not None else "0",
            "workload": f"{out.workload:.3f}" if out is not None else "nan",
            "momentum_scale": f"{out.momentum_scale:.3f}" if out is not None else "1",
            "rate_hz": f"{self._rate_hz:g}",
            "steps_last_period": str(self._window_updates),
        }
        values.update({k: str(v) for k, v in self._counts.items()})
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self._diag_pub.publish(arr)
        self._window_invalid = self._window_rejected = self._window_updates = 0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run bihap_feedback feedback_node``.

    Exit codes: 0 after SIGINT / external shutdown, 2 for invalid parameters at start-up.
    """
    rclpy.init(args=args)
    node: FeedbackNode | None = None
    try:
        try:
            node = FeedbackNode()
        except (ValueError, ParameterException) as exc:  # bad value, range or type
            get_logger("feedback_node").error(f"invalid parameters: {exc}")
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - rclpy may raise from a spin interrupted by SIGINT (shutdown race)
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
