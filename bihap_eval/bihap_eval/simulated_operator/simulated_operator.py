"""ROS 2 node ``simulated_operator``: a simulated operator holding the (emulated) device.

A thin shell over :class:`bihap_eval.simulated_operator.model.SimulatedOperator`. Every result it
produces comes from a **simulated operator**, not from a person.

Topics:

* in  ``/bihap/task/goal`` (geometry_msgs/PoseStamped, reliable): the target on screen.
* in  ``/bihap/object/pose`` (geometry_msgs/PoseStamped, reliable): the cube; each
  message (with the latest goal) is one screen frame, stamped with its
  ``header.stamp`` (the node clock if the stamp is 0 or more than 1 s off).
* in  ``/bihap/device/torque_sensor`` (geometry_msgs/WrenchStamped): ``wrench.torque.z``
  is the device's reaction torque on the hand (N·m), with ``torque_source:=sensor``.
* in  ``/bihap/feedback/command`` (bihap_msgs/FeedbackCommand): ``vibration_amplitude``
  (and ``torque`` with ``torque_source:=command``, for setups without a torque signal).
  Torque and vibration are stamped with their receipt time on the node clock.
* out ``/bihap/operator/hand_yaw`` (std_msgs/Float64, rad): the hand = device yaw,
  for the device emulator.
* out ``/diagnostics`` (1 Hz, steady clock).
* service ``/bihap/operator/reset`` (std_srvs/Trigger): the model back to rest at
  ``initial_yaw`` at the present time (noise restarts from the seed) and that hand
  yaw published at once; an experiment calls it between trials.

Timing (``clock``): ``realtime`` integrates the model up to the node clock's time on a
timer at ``rate`` Hz and publishes each time; ``lockstep`` does so once per
``/clock`` message (reliable), so a lockstep run integrates the same model steps
for the same inputs. With ``feedback_enabled:=false`` the operator feels neither
torque nor vibration (the paper's device without feedback).

Parameters: :data:`bihap_eval.simulated_operator.params.PARAMETERS`: ``subject`` (A-E), ``seed``,
``feedback_enabled``, ``clock``, ``rate``, ``torque_source``, ``initial_yaw``, and one double per
numeric field of :class:`bihap_eval.simulated_operator.model.SubjectParams` (NaN = the subject's
value) to override it. A run-time change is validated
(:func:`bihap_eval.simulated_operator.params.operator_node_config`) and restarts the model at the
present hand yaw. Bad parameters at start-up: one line on stderr, exit 2; SIGINT/SIGTERM: exit 0
(bihap_common.node_main.run_node).
"""
from __future__ import annotations

import math
import sys
from typing import Any

from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from bihap_common.angles import yaw_from_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import publish_unless_shutting_down, run_node
from bihap_common.param_change import change_error, merged
from bihap_common.params import declare_parameters
from bihap_common.stamps import stamp_to_seconds
from bihap_eval.simulated_operator.model import SimulatedOperator
from bihap_eval.simulated_operator.params import CLOCK_MODES, PARAMETERS, TORQUE_SOURCES, operator_node_config
from bihap_msgs.msg import FeedbackCommand

__all__ = ["OperatorNode", "PARAMETERS", "CLOCK_MODES", "TORQUE_SOURCES", "main"]

NODE_NAME = "simulated_operator"
HAND_TOPIC = "/bihap/operator/hand_yaw"
#: std_srvs/Trigger: the model back to rest at ``initial_yaw`` now (noise restarts from the seed)
RESET_SERVICE = "/bihap/operator/reset"

_RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
_SENSOR = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


def _yaw(msg: PoseStamped) -> float:
    """Yaw (rad) of a pose's orientation; NaN when not finite or of zero norm."""
    q = msg.pose.orientation
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


class OperatorNode(Node):
    """See the module docstring."""

    SIM_TIME_PACED = True  # its rate timer on sim time: the classic executor (bihap_common.node_main)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self._params = operator_node_config(self._values).subject   # ValueError -> run_node: exit 2
        # clock:=lockstep (read-only) steps on /clock messages, no sim-time timer: the events
        # executor then (a fraction of the classic one's ~0.2 ms a callback, ~25 callbacks a step)
        self.SIM_TIME_PACED = self._values["clock"] != "lockstep"
        self._op: SimulatedOperator | None = None       # built at the first time step
        self._goal: float | None = None
        self._clock_time: float | None = None           # latest /clock (lockstep)
        self.counters = {"frames": 0, "torque_samples": 0, "commands": 0, "rejected": 0, "steps": 0,
                         "restarts": 0, "time_jumps": 0}
        self._steps_at_diag = 0
        self._pub = self.create_publisher(Float64, HAND_TOPIC, 10)
        self.diagnostics = DiagnosticsPublisher(self, "bihap_eval")
        self.create_subscription(PoseStamped, "/bihap/task/goal", self._on_goal, _RELIABLE)
        self.create_subscription(PoseStamped, "/bihap/object/pose", self._on_pose, _RELIABLE)
        self.create_subscription(WrenchStamped, "/bihap/device/torque_sensor", self._on_torque, _SENSOR)
        self.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_command, _RELIABLE)
        self._timer = None
        if self._values["clock"] == "lockstep":
            self.create_subscription(ClockMsg, "/clock", self._on_clock, _RELIABLE)
        else:
            self._timer = self.create_timer(1.0 / self._values["rate"], self._on_timer)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(f"up: {self._describe()} (SIMULATED operator), clock={self._values['clock']}")

    def _send(self, publisher: Any, msg: Any) -> None:
        publish_unless_shutting_down(self, publisher, msg)

    # ------------------------------------------------------------ parameters
    def _describe(self) -> str:
        p = self._params
        return (f"subject {p.name}, seed {self._values['seed']}, feedback "
                f"{'on' if self._values['feedback_enabled'] else 'off'}, visual delay {p.visual_delay:g} s, "
                f"haptic delay {p.haptic_delay:g} s")

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        reason = change_error(self._values, params, operator_node_config)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        self._values = merged(self._values, params)
        self._params = operator_node_config(self._values).subject
        if "rate" in names and self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._values["rate"], self._on_timer)
        if names - {"rate", "torque_source"} and self._op is not None:
            self._build(self._op.t, self._op.hand_yaw)
            self.counters["restarts"] += 1
            self.get_logger().info(f"model restarted: {self._describe()}")

    def _build(self, t0: float, yaw: float) -> None:
        self._op = SimulatedOperator(self._params, seed=int(self._values["seed"]),
                                     feedback_enabled=bool(self._values["feedback_enabled"]),
                                     t0=t0, initial_yaw=yaw)

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        """Back to rest at ``initial_yaw`` at the present time; the hand yaw is published at once."""
        yaw = float(self._values["initial_yaw"])
        if self._op is not None:
            self._build(self._op.t, yaw)
            self.counters["restarts"] += 1
        self._send(self._pub, Float64(data=yaw))
        self.get_logger().info(f"model reset at rest, hand yaw {yaw:g} rad: {self._describe()}")
        resp.success, resp.message = True, f"reset: hand yaw {yaw:g} rad, {self._describe()}"
        return resp

    # ------------------------------------------------------------ time
    def _now(self) -> float:
        if self._values["clock"] == "lockstep" and self._clock_time is not None:
            return self._clock_time
        return self.get_clock().now().nanoseconds * 1e-9

    def _advance(self, t: float) -> None:
        if t <= 0.0:
            return
        if self._op is None:
            self._build(t, float(self._values["initial_yaw"]))
        op = self._op
        if t < op.t - 1e-9 or t - op.t > 5.0:      # time went back (reset) or a long pause
            self.counters["time_jumps"] += 1
            self.get_logger().warning(f"time jumped from {op.t:.3f} s to {t:.3f} s: model restarted at rest",
                                      throttle_duration_sec=2.0)
            self._build(t, op.hand_yaw)
            op = self._op
        op.advance_to(t)
        self.counters["steps"] += 1
        self._send(self._pub, Float64(data=float(op.hand_yaw)))

    def _on_timer(self) -> None:
        self._advance(self.get_clock().now().nanoseconds * 1e-9)

    def _on_clock(self, msg: ClockMsg) -> None:
        t = stamp_to_seconds(msg.clock)
        self._clock_time = t
        self._advance(t)

    # ------------------------------------------------------------ inputs
    def _reject(self) -> None:
        self.counters["rejected"] += 1

    def _on_goal(self, msg: PoseStamped) -> None:
        yaw = _yaw(msg)
        if math.isnan(yaw):
            self._reject()
            return
        self._goal = yaw

    def _on_pose(self, msg: PoseStamped) -> None:
        yaw = _yaw(msg)
        if math.isnan(yaw):
            self._reject()
            return
        if self._goal is None or self._op is None:
            return
        now = self._now()
        t = stamp_to_seconds(msg.header.stamp)
        if t <= 0.0 or abs(t - now) > 1.0:
            t = now
        if self._op.observe_visual(t, self._goal, yaw):
            self.counters["frames"] += 1

    def _on_torque(self, msg: WrenchStamped) -> None:
        if self._values["torque_source"] != "sensor" or self._op is None:
            return
        if self._op.observe_torque(self._now(), float(msg.wrench.torque.z)):
            self.counters["torque_samples"] += 1
        else:
            self._reject()

    def _on_command(self, msg: FeedbackCommand) -> None:
        if self._op is None:
            return
        now = self._now()
        ok = self._op.observe_vibration(now, float(msg.vibration_amplitude))
        if self._values["torque_source"] == "command":
            ok = self._op.observe_torque(now, float(msg.torque)) and ok
        if ok:
            self.counters["commands"] += 1
        else:
            self._reject()

    # ------------------------------------------------------------ diagnostics
    def _diagnostics(self) -> None:
        c = dict(self.counters)
        new_steps = c["steps"] - self._steps_at_diag
        self._steps_at_diag = c["steps"]
        state = self._op.state() if self._op is not None else None
        if new_steps == 0:
            level = WARN
            message = "waiting for /clock" if self._values["clock"] == "lockstep" else "not stepping"
        elif state is None or not state.vision:
            level = WARN
            message = "no screen frames (needs /bihap/task/goal and /bihap/object/pose): holding still"
        elif c["rejected"]:
            level, message = WARN, f"{c['rejected']} non-finite inputs dropped"
        else:
            level, message = OK, f"simulated operator {self._params.name} playing"
        values: dict[str, object] = dict(c)
        values.update({"subject": self._params.name, "feedback_enabled": bool(self._values["feedback_enabled"]),
                       "model": "simulated operator (bihap_eval.simulated_operator.model)"})
        if state is not None:
            values.update({"hand_yaw": f"{state.hand_yaw:.4f}", "seen_error": f"{state.seen_error:.4f}",
                           "felt_torque": f"{state.felt_torque:.5f}", "alerted": state.alerted})
        self.diagnostics.publish_status(f"{self.get_name()}: simulated operator", level, message, values)


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_eval simulated_operator``): exit 0 after SIGINT/SIGTERM,
    2 for bad parameters, 1 for a crash."""
    return run_node(OperatorNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
