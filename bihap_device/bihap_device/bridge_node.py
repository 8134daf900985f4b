"""``device_bridge`` node: ROS 2 shell over :class:`~bihap_device.bridge_core.BridgeCore`.

Publishes ``/bihap/device/imu`` (sensor_msgs/Imu, REP-145: orientation of the device
frame in a fixed, recentred frame; angular velocity rad/s and specific force m/s^2 in the
device frame), ``/bihap/end_effect_target`` (geometry_msgs/PoseStamped: pure yaw of the
device relative to the recentred zero), ``/bihap/device/state`` (bihap_msgs/DeviceState,
``state_rate`` Hz), ``/bihap/device/torque_sensor`` (geometry_msgs/WrenchStamped, torque
about z, N*m) and ``/diagnostics`` (1 Hz: link ERROR while lost; orientation WARN when
yaw comes from gyro integration). Subscribes ``/bihap/feedback/command``
(bihap_msgs/FeedbackCommand). Service ``/bihap/device/recentre`` (std_srvs/Trigger).
"""

from __future__ import annotations

import math
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from bihap_msgs.msg import DeviceState, FeedbackCommand

from . import protocol as p
from . import quaternion as qt
from .bridge_core import BridgeConfig, BridgeCore
from .firmware import DEFAULT_GAINS, FirmwareConfig

# name: (default, description, range (lo, hi) or None, read_only)
PARAMETERS: dict[str, tuple] = {
    "url": ("/tmp/bihap_device", "device link for serial_for_url: /dev/ttyUSB0, a pty path or symlink, "
            "socket://HOST:PORT, loop://", None, True),
    "baudrate": (921600, "serial baud rate (real UARTs only)", (1200, 12000000), True),
    "torque_limit": (0.05, "host-side |torque| limit forwarded to the device (N*m)", (0.0, 0.2), False),
    "torque_rate_limit": (5.0, "host-side torque slew limit (N*m/s)", (0.0, 1000.0), False),
    "max_vibration_frequency": (400.0, "vibration frequency clamp (Hz)", (1.0, 1000.0), False),
    "keepalive_period": (0.05, "ping period; must stay below the device watchdog 0.2 s (s)", (0.005, 0.19), True),
    "link_timeout": (0.5, "device silence that counts as link loss (s)", (0.05, 10.0), True),
    "command_timeout": (0.5, "age after which the last feedback command is replaced by zero (s)", (0.01, 60.0), True),
    "backoff_initial": (0.05, "first reconnect delay (s)", (0.001, 10.0), True),
    "backoff_max": (1.0, "longest reconnect delay (s)", (0.001, 60.0), True),
    "calibration_time": (1.0, "gyro-bias calibration at rest when no fused orientation (s)", (0.05, 60.0), True),
    "send_config": (True, "send the firmware configuration below at every (re)connection", None, False),
    "rendering_mode": (0, "0: velocity PID (paper), 1: model feed-forward + PID correction", (0, 1), False),
    "pid_gains_velocity_pid": (list(DEFAULT_GAINS[0]), "velocity PID [P V/(rad/s), I V/rad, D V*s/rad], mode 0",
                               None, False),
    "pid_gains_feedforward": (list(DEFAULT_GAINS[1]), "correction PID [P, I, D], mode 1", None, False),
    "voltage_limit": (6.0, "firmware phase-voltage limit (V)", (0.5, 12.0), False),
    "output_ramp": (1000.0, "firmware PID output ramp (V/s)", (0.0, 100000.0), False),
    "lpf_tf": (0.01, "firmware velocity low-pass time constant (s)", (0.0001, 1.0), False),
    "device_torque_limit": (0.05, "firmware torque clamp (N*m)", (0.001, 0.2), False),
    "speed_limit": (120.0, "firmware flywheel speed-target limit (rad/s)", (1.0, 1000.0), False),
    "washout_tau": (0.5, "firmware momentum desaturation time constant (s)", (0.01, 100.0), False),
    "washout_deadband": (50.0, "flywheel speed below which no desaturation acts (rad/s)", (0.0, 1000.0), False),
    "frame_id": ("bihap_device", "frame of the IMU and torque-sensor messages", None, True),
    "target_frame_id": ("bihap_device_origin", "fixed frame of /bihap/end_effect_target and the IMU orientation",
                        None, True),
    "state_rate": (100.0, "/bihap/device/state rate (Hz)", (1.0, 1000.0), True),
}


def _descriptor(name: str) -> ParameterDescriptor:
    default, text, rng, read_only = PARAMETERS[name]
    d = ParameterDescriptor(description=text, read_only=read_only)
    if rng is not None and isinstance(default, float):
        d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]), to_value=float(rng[1]))]
    elif rng is not None and isinstance(default, int) and not isinstance(default, bool):
        d.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]), step=1)]
    return d


def firmware_config(values: dict) -> FirmwareConfig:
    """The FirmwareConfig that the parameter ``values`` describe (not validated)."""
    mode = int(values["rendering_mode"])
    for name in ("pid_gains_velocity_pid", "pid_gains_feedforward"):  # both, so a later switch is valid
        g = values[name]
        if len(g) != 3 or not all(math.isfinite(float(x)) and float(x) >= 0.0 for x in g):
            raise ValueError(f"{name} must be [P, I, D], finite and >= 0")
    gains = values["pid_gains_feedforward" if mode == p.MODE_FEEDFORWARD else "pid_gains_velocity_pid"]
    return FirmwareConfig(mode=mode, vel_p=float(gains[0]), vel_i=float(gains[1]), vel_d=float(gains[2]),
                          voltage_limit=float(values["voltage_limit"]), output_ramp=float(values["output_ramp"]),
                          lpf_tf=float(values["lpf_tf"]), torque_limit=float(values["device_torque_limit"]),
                          speed_limit=float(values["speed_limit"]), washout_tau=float(values["washout_tau"]),
                          washout_deadband=float(values["washout_deadband"]))


def bridge_config(values: dict) -> BridgeConfig:
    """The BridgeConfig that the parameter ``values`` describe (validated)."""
    cfg = BridgeConfig(
        url=str(values["url"]), baudrate=int(values["baudrate"]), torque_limit=float(values["torque_limit"]),
        torque_rate_limit=float(values["torque_rate_limit"]),
        max_vibration_frequency=float(values["max_vibration_frequency"]),
        keepalive_period=float(values["keepalive_period"]), link_timeout=float(values["link_timeout"]),
        command_timeout=float(values["command_timeout"]), backoff_initial=float(values["backoff_initial"]),
        backoff_max=float(values["backoff_max"]), send_config=bool(values["send_config"]),
        device_config=firmware_config(values), calibration_time=float(values["calibration_time"]))
    cfg.validate()
    return cfg


class DeviceBridgeNode(Node):
    """ROS shell: parameters <-> BridgeConfig, messages <-> core hooks."""

    def __init__(self) -> None:
        super().__init__("device_bridge")
        for name, (default, *_rest) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name))
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frame_id = self._values["frame_id"]
        self.target_frame_id = self._values["target_frame_id"]
        self.pub_imu = self.create_publisher(Imu, "/bihap/device/imu", 10)
        self.pub_target = self.create_publisher(PoseStamped, "/bihap/end_effect_target", 10)
        self.pub_state = self.create_publisher(DeviceState, "/bihap/device/state", 10)
        self.pub_torque = self.create_publisher(WrenchStamped, "/bihap/device/torque_sensor", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_command, 10)
        self.create_service(Trigger, "/bihap/device/recentre", self._on_recentre)
        self.core = BridgeCore(bridge_config(self._values), on_imu=self._on_imu, on_torque=self._on_torque,
                               on_link=self._on_link)
        self.create_timer(1.0 / float(self._values["state_rate"]), self._publish_state)
        self.create_timer(1.0, self._publish_diagnostics)
        self._diag_prev = (time.monotonic(), 0, 0)
        self.core.start()
        self.get_logger().info(f"device bridge on {self._values['url']}")

    # ------------------------------------------------------------------ parameters

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self._values)
        for prm in params:
            if prm.name in values:
                values[prm.name] = prm.value
        try:
            cfg = bridge_config(values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values = values
        if hasattr(self, "core"):
            lim = self.core.limiter
            lim.torque_limit, lim.torque_rate_limit = cfg.torque_limit, cfg.torque_rate_limit
            lim.max_vibration_frequency = cfg.max_vibration_frequency
            if cfg.device_config != self.core.config.device_config and cfg.send_config:
                self.core.send_config(cfg.device_config)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ time

    def _stamp(self, host_time: float):
        """ROS time of a host-monotonic instant."""
        now = self.get_clock().now()
        age_ns = int((time.monotonic() - host_time) * 1e9)
        return Time(nanoseconds=max(0, now.nanoseconds - age_ns), clock_type=now.clock_type).to_msg()

    # ------------------------------------------------------------------ device -> ROS

    def _on_imu(self, est, sample: p.ImuSample, host_time: float) -> None:
        stamp = self._stamp(host_time)
        msg = Imu()
        msg.header.stamp = stamp
        msg.header.frame_id = self.frame_id
        q = est.orientation
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
        yaw_var = 1e-4 if est.source == "fused" else 1e-2
        msg.orientation_covariance = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, yaw_var]
        if not est.calibrated:
            msg.orientation_covariance[0] = -1.0  # REP-145: orientation not known yet
        w = est.angular_velocity
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = w
        msg.angular_velocity_covariance = [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6]
        a = est.linear_acceleration
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = a
        msg.linear_acceleration_covariance = [4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 4e-4]
        self.pub_imu.publish(msg)
        if est.calibrated:
            target = PoseStamped()
            target.header.stamp = stamp
            target.header.frame_id = self.target_frame_id
            yq = qt.from_euler(est.yaw)
            o = target.pose.orientation
            o.x, o.y, o.z, o.w = yq
            self.pub_target.publish(target)

    def _on_torque(self, sample: p.TorqueSensorSample, host_time: float) -> None:
        msg = WrenchStamped()
        msg.header.stamp = self._stamp(host_time)
        msg.header.frame_id = self.frame_id
        msg.wrench.torque.z = float(sample.torque_z)
        self.pub_torque.publish(msg)

    def _on_link(self, up: bool) -> None:
        if up:
            self.get_logger().info("device link up")
        else:
            self.get_logger().error(f"device link lost ({self.core.link.last_error}); reconnecting")

    def _publish_state(self) -> None:
        s = self.core.snapshot()
        msg = DeviceState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.frame_id
        msg.connected = bool(s["connected"])
        msg.rendering_mode = int(s["rendering_mode"])
        for name in ("flywheel_speed", "flywheel_speed_target", "phase_voltage", "torque_command",
                     "torque_estimate", "battery_voltage"):
            setattr(msg, name, float(s[name]))
        for name in ("faults", "watchdog_trips", "frames_received", "frames_corrupt", "commands_sent",
                     "commands_rejected", "reconnects"):
            setattr(msg, name, int(s[name]))
        self.pub_state.publish(msg)

    def _publish_diagnostics(self) -> None:
        s = self.core.snapshot()
        t, n_imu, n_torque = time.monotonic(), s["imu_samples"], s["torque_samples"]
        t0, i0, q0 = self._diag_prev
        self._diag_prev = (t, n_imu, n_torque)
        dt = max(t - t0, 1e-6)
        link = DiagnosticStatus(name="bihap_device: link", hardware_id=str(self._values["url"]))
        if s["connected"]:
            link.level = DiagnosticStatus.OK
            link.message = "connected"
            if s["faults"]:
                link.level = DiagnosticStatus.WARN
                names = [k for k, bit in p.FAULT_BITS.items() if s["faults"] & bit]
                link.message = "device faults: " + ",".join(names)
        else:
            link.level = DiagnosticStatus.ERROR
            link.message = f"link lost, reconnecting: {s['last_error'] or 'no device'}"
        values = dict(s)
        values["imu_rate_hz"] = f"{(n_imu - i0) / dt:.1f}"
        values["torque_sensor_rate_hz"] = f"{(n_torque - q0) / dt:.1f}"
        values["rtt_ms"] = "nan" if math.isnan(s["rtt_s"]) else f"{s['rtt_s'] * 1e3:.2f}"
        link.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        ori = DiagnosticStatus(name="bihap_device: orientation", hardware_id=str(self._values["url"]))
        if s["orientation_source"] == "fused":
            ori.level, ori.message = DiagnosticStatus.OK, "fused orientation from the device IMU"
        elif s["orientation_source"] == "gyro":
            ori.level = DiagnosticStatus.WARN
            ori.message = ("yaw from gyro integration (6-DoF, no fused orientation): it drifts; recentre "
                           "regularly" if s["gyro_calibrated"] else "calibrating gyro bias: hold the device still")
        else:
            ori.level, ori.message = DiagnosticStatus.WARN, "no IMU data"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [link, ori]
        self.pub_diag.publish(arr)

    # ------------------------------------------------------------------ ROS -> device

    def _on_command(self, msg: FeedbackCommand) -> None:
        if not self.core.set_command(msg.torque, msg.vibration_amplitude, msg.vibration_frequency):
            self.get_logger().warn("feedback command rejected (NaN/Inf)", throttle_duration_sec=1.0)

    def _on_recentre(self, request, response):
        self.core.recentre()
        response.success = True
        response.message = "yaw zero set at the present heading"
        return response

    def close(self) -> None:
        """Zero the device and stop the core."""
        self.core.stop()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``device_bridge``."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = DeviceBridgeNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f"device_bridge: {exc}", file=sys.stderr)
        code = 2
    except Exception:  # noqa: BLE001 - rclpy may raise from a spin interrupted by SIGINT (shutdown race)
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
