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

Parameters: ``subject`` (A-E), ``seed``, ``feedback_enabled``, ``clock``, ``rate``,
``torque_source``, ``initial_yaw``, and one double per numeric field of
:class:`bihap_eval.simulated_operator.model.SubjectParams` (NaN = the subject's value) to override it.
A run-time change is validated and restarts the model at the present hand yaw.
Invalid parameters at start-up: exit code 2 with the reason.
"""
from __future__ import annotations

import math
import sys
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from bihap_msgs.msg import FeedbackCommand
from bihap_eval.param_change import change_error, merged
from bihap_eval.param_error import exit_bad_parameters
from bihap_eval.simulated_operator.model import (SUBJECTS, OperatorError, SimulatedOperator, SubjectParams,
                                 params_from_mapping, subject)

NODE_NAME = "simulated_operator"
HAND_TOPIC = "/bihap/operator/hand_yaw"
#: std_srvs/Trigger: the model back to rest at ``initial_yaw`` now (noise restarts from the seed)
RESET_SERVICE = "/bihap/operator/reset"
CLOCK_MODES = ("realtime", "lockstep")
TORQUE_SOURCES = ("sensor", "command")

_RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
_SENSOR = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


class ConfigError(ValueError):
    """Invalid node parameters (the message says which and why)."""


def _double(desc: str, low: float | None = None, high: float | None = None) -> ParameterDescriptor:
    d = ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_DOUBLE)
    if low is not None and high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return d


def _string(desc: str, choices: tuple[str, ...], read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_STRING, read_only=read_only,
                               additional_constraints="one of: " + ", ".join(choices))


_FIELD_DOCS = {
    "visual_delay": "visual reaction delay (s)", "visual_noise": "visual error noise (rad rms)",
    "visual_noise_time": "visual noise correlation time (s)", "visual_deadband": "seen 'on target' dead zone (rad)",
    "visual_timeout": "no frame this long: no visual drive (s)", "gain": "visual-servo gain K (1/s)",
    "lead": "lead time constant T_L (s)", "pursuit_gain": "target-speed feed-forward (1)",
    "rate_filter_time": "low-pass of seen rates (s)", "jump_threshold": "goal change per frame seen as a jump (rad)",
    "max_speed": "largest intended hand speed (rad/s)", "motor_noise": "constant motor noise (rad/s rms)",
    "motor_noise_time": "motor noise correlation time (s)", "speed_noise": "signal-dependent speed error (1 rms)",
    "speed_noise_time": "speed error correlation time (s)", "hand_range": "intent limit (rad)",
    "hand_inertia": "hand + device inertia (kg m^2)", "hand_damping": "hand damping (N m s/rad)",
    "hand_stiffness": "hand stiffness (N m/rad)", "haptic_delay": "haptic cue delay (s)",
    "haptic_gain": "active following of the felt torque (rad/s per N m)",
    "haptic_threshold": "torque detection threshold (N m)", "haptic_filter_time": "low-pass of the felt torque (s)",
    "vibration_threshold": "vibration amplitude that alerts (1)",
    "vibration_slowdown": "intent-speed reduction while alerted (1)", "alert_hold": "alert outlasts vibration (s)",
    "integration_step": "model integration step (s, <= 0.002)",
}

#: Overrides of the subject's parameters: name -> (default NaN, descriptor).
OVERRIDES: dict[str, tuple[float, ParameterDescriptor]] = {
    name: (math.nan, _double(f"override of the subject's {_FIELD_DOCS.get(name, name)}; NaN = subject value"))
    for name in SubjectParams.numeric_fields()
}
#: name -> (default, descriptor) of the node's own parameters.
PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "subject": ("A", _string("simulated subject (see bihap_eval.simulated_operator.model.SUBJECTS)", tuple(sorted(SUBJECTS)))),
    "seed": (0, ParameterDescriptor(description="seed of the operator's noise", type=ParameterType.PARAMETER_INTEGER,
                                    integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)])),
    "feedback_enabled": (True, ParameterDescriptor(
        description="false: the device without feedback (the operator feels no torque, no vibration)",
        type=ParameterType.PARAMETER_BOOL)),
    "clock": ("realtime", _string("realtime: timer at 'rate' on the node clock; lockstep: one step per /clock",
                                  CLOCK_MODES, read_only=True)),
    "rate": (100.0, _double("clock=realtime: integrate and publish at this rate (Hz, node clock)", 1.0, 1000.0)),
    "torque_source": ("sensor", _string("torque on the hand: device torque sensor, or the feedback command",
                                        TORQUE_SOURCES)),
    "initial_yaw": (0.0, _double("hand yaw at start (rad)", -math.pi, math.pi)),
}
#: Parameters this node declares (tests/launch_check.py reads this).
DECLARED_PARAMETERS: tuple[str, ...] = tuple(PARAMETERS) + tuple(OVERRIDES)


def params_from(values: dict[str, Any]) -> SubjectParams:
    """Validate the node's parameter values; the subject with its overrides."""
    if values["clock"] not in CLOCK_MODES:
        raise ConfigError(f"clock must be one of {CLOCK_MODES}, got {values['clock']!r}")
    if values["torque_source"] not in TORQUE_SOURCES:
        raise ConfigError(f"torque_source must be one of {TORQUE_SOURCES}, got {values['torque_source']!r}")
    try:
        return params_from_mapping(subject(values["subject"]), values)
    except OperatorError as exc:
        raise ConfigError(str(exc)) from None


def yaw_of(q: Any) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion; NaN when not finite or of zero norm."""
    x, y, z, w = q.x, q.y, q.z, q.w
    if not all(math.isfinite(v) for v in (x, y, z, w)) or x * x + y * y + z * z + w * w < 1e-12:
        return math.nan
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class OperatorNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in {**PARAMETERS, **OVERRIDES}.items():
            self.declare_parameter(name, default, descriptor)
        self._values = {name: self.get_parameter(name).value for name in DECLARED_PARAMETERS}
        self._params = params_from(self._values)       # ConfigError -> main exits 2
        self._op: SimulatedOperator | None = None       # built at the first time step
        self._goal: float | None = None
        self._clock_time: float | None = None           # latest /clock (lockstep)
        self.counters = {"frames": 0, "torque_samples": 0, "commands": 0, "rejected": 0, "steps": 0,
                         "restarts": 0, "time_jumps": 0}
        self._steps_at_diag = 0
        self._pub = self.create_publisher(Float64, HAND_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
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
        """Publish, except while the context shuts down (a signal between a callback's start and end)."""
        try:
            publisher.publish(msg)
        except Exception:  # noqa: BLE001 - rclpy raises RCLError once the context is invalid
            if self.context.ok():
                raise

    # ------------------------------------------------------------ parameters
    def _describe(self) -> str:
        p = self._params
        return (f"subject {p.name}, seed {self._values['seed']}, feedback "
                f"{'on' if self._values['feedback_enabled'] else 'off'}, visual delay {p.visual_delay:g} s, "
                f"haptic delay {p.haptic_delay:g} s")

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        reason = change_error(self._values, params, params_from)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        self._values = merged(self._values, params)
        self._params = params_from(self._values)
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
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        self._clock_time = t
        self._advance(t)

    # ------------------------------------------------------------ inputs
    def _reject(self) -> None:
        self.counters["rejected"] += 1

    def _on_goal(self, msg: PoseStamped) -> None:
        yaw = yaw_of(msg.pose.orientation)
        if math.isnan(yaw):
            self._reject()
            return
        self._goal = yaw

    def _on_pose(self, msg: PoseStamped) -> None:
        yaw = yaw_of(msg.pose.orientation)
        if math.isnan(yaw):
            self._reject()
            return
        if self._goal is None or self._op is None:
            return
        now = self._now()
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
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
        st = DiagnosticStatus(name=f"{self.get_name()}: simulated operator", hardware_id="bihap_eval")
        new_steps = c["steps"] - self._steps_at_diag
        self._steps_at_diag = c["steps"]
        state = self._op.state() if self._op is not None else None
        if new_steps == 0:
            st.level = DiagnosticStatus.WARN
            st.message = "waiting for /clock" if self._values["clock"] == "lockstep" else "not stepping"
        elif state is None or not state.vision:
            st.level = DiagnosticStatus.WARN
            st.message = "no screen frames (needs /bihap/task/goal and /bihap/object/pose): holding still"
        elif c["rejected"]:
            st.level = DiagnosticStatus.WARN
            st.message = f"{c['rejected']} non-finite inputs dropped"
        else:
            st.level = DiagnosticStatus.OK
            st.message = f"simulated operator {self._params.name} playing"
        st.values = [KeyValue(key=k, value=str(v)) for k, v in c.items()]
        st.values += [KeyValue(key="subject", value=self._params.name),
                      KeyValue(key="feedback_enabled", value=str(bool(self._values["feedback_enabled"]))),
                      KeyValue(key="model", value="simulated operator (bihap_eval.simulated_operator.model)")]
        if state is not None:
            st.values += [KeyValue(key="hand_yaw", value=f"{state.hand_yaw:.4f}"),
                          KeyValue(key="seen_error", value=f"{state.seen_error:.4f}"),
                          KeyValue(key="felt_torque", value=f"{state.felt_torque:.5f}"),
                          KeyValue(key="alerted", value=str(state.alerted))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._send(self._diag_pub, arr)


def main(args: list[str] | None = None) -> int:
    """Run until SIGINT / shutdown (exit 0); exit 2 on invalid parameters at start-up."""
    rclpy.init(args=args)
    node: OperatorNode | None = None
    try:
        try:
            node = OperatorNode()
        except (ConfigError, ParameterException) as exc:
            return exit_bad_parameters(NODE_NAME, exc)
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
    sys.exit(main())
