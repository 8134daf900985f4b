"""ROS 2 node ``reference_generator``: publishes the end-effect target EF_t as a waveform.

Topic (out): ``/bihap/end_effect_target`` (geometry_msgs/PoseStamped): orientation =
rotation by θ(t) about z (ROS quaternion order), position zero, ``header.stamp`` =
the node clock's time at which θ was evaluated, so a subscriber can check each
message against the formula of :mod:`bihap_eval.reference.waveforms`.
Topic (out): ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) at 1 Hz (steady clock).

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
"""
from __future__ import annotations

import math
import sys
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (FloatingPointRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bihap_eval.param_change import change_error, merged
from bihap_eval.param_error import exit_bad_parameters
from bihap_eval.reference.waveforms import (TIME_BASES, WAVEFORMS, ReferenceConfig, ReferenceError,
                                  reference_yaw, yaw_to_quaternion)

TOPIC = "/bihap/end_effect_target"
NODE_NAME = "reference_generator"
MAX_RATE = 1000.0  #: Hz


class ConfigError(ValueError):
    """Invalid node parameters (message says which and why)."""


def _double(desc: str, low: float | None = None, high: float | None = None) -> ParameterDescriptor:
    """Descriptor of a double parameter, optionally range-checked by rclpy."""
    d = ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_DOUBLE)
    if low is not None and high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    return d


def _string(desc: str, choices: tuple[str, ...] | None = None) -> ParameterDescriptor:
    """Descriptor of a string parameter (choices listed in additional_constraints)."""
    d = ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_STRING)
    if choices:
        d.additional_constraints = "one of: " + ", ".join(choices)
    return d


#: name -> (default, descriptor). The defaults are the paper's first sine test.
PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "waveform": ("sine", _string("reference shape", WAVEFORMS)),
    "amplitude": (0.25, _double("amplitude A (rad)", -2 * math.pi, 2 * math.pi)),
    "omega": (0.1, _double("angular frequency ω (rad per control step, or rad/s; see time_base)")),
    "time_base": ("step", _string("unit of ω: per control step or per second", TIME_BASES)),
    "control_period": (0.04, _double("control period Δt of the 'step' time base (s)", 1e-4, 10.0)),
    "phase": (0.0, _double("phase φ (rad)")),
    "offset": (0.0, _double("offset θ₀ added to the output (rad)")),
    "step_time": (0.0, _double("time of the step of the 'step' waveform (s)")),
    "rate": (25.0, _double("publishing rate (Hz), on the node clock", 0.1, MAX_RATE)),
    "frame_id": ("world", _string("header.frame_id of the published pose")),
    "time_origin": (-1.0, _double("node-clock time of t = 0 (s); < 0: first tick with a valid clock")),
}
#: Parameters this node declares (the launch-file test reads this too).
DECLARED_PARAMETERS: tuple[str, ...] = tuple(PARAMETERS)


def config_from(values: dict[str, Any]) -> ReferenceConfig:
    """Validate node parameter values; the waveform part as a ReferenceConfig."""
    try:
        config = ReferenceConfig.from_mapping(values)
    except ReferenceError as exc:
        raise ConfigError(str(exc)) from None
    rate = values["rate"]
    if not (isinstance(rate, float) and math.isfinite(rate) and 0.0 < rate <= MAX_RATE):
        raise ConfigError(f"rate must be in (0, {MAX_RATE:g}] Hz, got {rate!r}")
    if not isinstance(values["frame_id"], str) or not values["frame_id"]:
        raise ConfigError("frame_id must be a non-empty string")
    if not math.isfinite(values["time_origin"]):
        raise ConfigError(f"time_origin must be finite, got {values['time_origin']!r}")
    return config


class ReferenceGeneratorNode(Node):
    """Publishes θ(t) of :mod:`bihap_eval.reference.waveforms` as PoseStamped on the EF_t topic."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._config = config_from(self._values)  # ConfigError -> main exits 2
        self._origin_ns: int | None = None
        self._last_ns: int | None = None
        self._published = 0
        self._published_at_last_diag = 0
        self._origin_resets = 0
        self._pub = self.create_publisher(
            PoseStamped, TOPIC, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._timer = self.create_timer(1.0 / self._values["rate"], self._tick)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._last_diag_ns = self._steady.now().nanoseconds
        self._diag_timer = self.create_timer(1.0, self._diagnostics, clock=self._steady)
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
        reason = change_error(self._values, params, config_from)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        """Take an accepted change into use (new rate: new timer; new origin: re-anchor)."""
        old_rate = self._values["rate"]
        self._values = merged(self._values, params)
        self._config = config_from(self._values)
        if any(p.name == "time_origin" for p in params):
            self._origin_ns = None
        if self._values["rate"] != old_rate:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._values["rate"], self._tick)
        self.get_logger().info(f"now {self._config.describe()} at {self._values['rate']:g} Hz")

    # ------------------------------------------------------------------ publish
    def _tick(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0:
            return  # sim time not received yet
        if self._last_ns is not None and now_ns < self._last_ns and self._values["time_origin"] < 0:
            self._origin_ns = None  # sim time jumped back (reset): restart the reference
            self._origin_resets += 1
        self._last_ns = now_ns
        if self._origin_ns is None:
            origin = self._values["time_origin"]
            self._origin_ns = now_ns if origin < 0 else int(round(origin * 1e9))
        t = (now_ns - self._origin_ns) * 1e-9
        yaw = reference_yaw(t, self._config)
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        msg.header.frame_id = self._values["frame_id"]
        q = yaw_to_quaternion(yaw)
        msg.pose.orientation.x, msg.pose.orientation.y = q[0], q[1]
        msg.pose.orientation.z, msg.pose.orientation.w = q[2], q[3]
        self._pub.publish(msg)
        self._published += 1

    def _diagnostics(self) -> None:
        now_ns = self._steady.now().nanoseconds
        dt = max((now_ns - self._last_diag_ns) * 1e-9, 1e-9)
        rate = (self._published - self._published_at_last_diag) / dt
        self._last_diag_ns, self._published_at_last_diag = now_ns, self._published
        status = DiagnosticStatus()
        status.name = f"{self.get_name()}: end-effect target"
        status.hardware_id = "bihap_eval"
        if rate > 0.0:
            status.level = DiagnosticStatus.OK
            status.message = f"publishing {self._config.describe()}"
        else:
            status.level = DiagnosticStatus.WARN
            status.message = ("waiting for /clock (use_sim_time)" if self._use_sim_time()
                              else "not publishing")
        status.values = [
            KeyValue(key="topic", value=TOPIC),
            KeyValue(key="reference", value=self._config.describe()),
            KeyValue(key="time_base", value=self._config.time_base),
            KeyValue(key="rate_set_hz", value=f"{self._values['rate']:g}"),
            KeyValue(key="rate_measured_hz", value=f"{rate:.2f}"),
            KeyValue(key="published", value=str(self._published)),
            KeyValue(key="origin_resets", value=str(self._origin_resets)),
        ]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diag_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    """Run the node until SIGINT / shutdown; exit 0 then, 2 on invalid parameters."""
    rclpy.init(args=args)
    node = None
    try:
        node = ReferenceGeneratorNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:  # ConfigError is a ValueError
        return exit_bad_parameters(NODE_NAME, exc)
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
