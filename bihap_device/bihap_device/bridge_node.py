"""``device_bridge`` node: ROS 2 shell over :class:`~bihap_device.bridge_core.BridgeCore`.

Publishes ``/bihap/device/imu`` (sensor_msgs/Imu, REP-145: orientation of the device
frame in a fixed, recentred frame; angular velocity rad/s and specific force m/s^2 in the
device frame), ``/bihap/end_effect_target`` (geometry_msgs/PoseStamped: pure yaw of the
device relative to the recentred zero), ``/bihap/device/state`` (bihap_msgs/DeviceState,
``state_rate`` Hz), ``/bihap/device/torque_sensor`` (geometry_msgs/WrenchStamped, torque
about z, N*m) and ``/diagnostics`` (1 Hz: link ERROR while down, with why and since when;
WARN for device faults, a refused configuration or an unauthenticated TCP link;
orientation WARN when yaw comes from gyro integration). ``DeviceState.connected`` is
true only while a session (a handshake the device answered) is up and frames arrive.
Subscribes ``/bihap/feedback/command`` (bihap_msgs/FeedbackCommand). Service
``/bihap/device/recentre`` (std_srvs/Trigger).

Bad parameters: one line on stderr, exit 2. SIGINT/SIGTERM: the core (and its link
thread) stops before the ROS context goes, so a clean stop logs no link loss and no
publisher error.
"""

from __future__ import annotations

import math
import signal
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from bihap_msgs.msg import DeviceState, FeedbackCommand

from . import protocol as p
from . import quaternion as qt
from .bridge_core import BridgeConfig, BridgeCore
from .firmware import DEFAULT_GAINS, HARD_LIMITS, ConfigRejected, FirmwareConfig
from .params import exit_bad_parameters
from .session import load_key

_MAX = {name: float(f"{v:.6g}") for name, v in HARD_LIMITS.maximum.items()}  # 0.2, not 0.2000000030
_MIN = {name: float(f"{v:.6g}") for name, v in HARD_LIMITS.minimum.items()}

# name: (default, description, range (lo, hi) or None, read_only)
PARAMETERS: dict[str, tuple] = {
    "url": ("/tmp/bihap_device", "device link for serial_for_url: /dev/ttyUSB0, a pty path or symlink, "
            "socket://HOST:PORT, loop://", None, True),
    "baudrate": (921600, "serial baud rate (real UARTs only)", (1200, 12000000), True),
    "torque_limit": (0.05, "host-side |torque| limit forwarded to the device (N*m)",
                     (0.0, _MAX["torque_limit"]), False),
    "torque_rate_limit": (100.0, "host-side torque slew limit (N*m/s; 100: a full +-0.05 N*m reversal in 1 ms, "
                          "the motor's electrical time constant L/R = 0.4 ms; the firmware's output_ramp is the "
                          "device's own slew protection, see bihap_device/README.md)", (0.0, 1000.0), False),
    "max_vibration_frequency": (400.0, "vibration frequency clamp (Hz)", (1.0, 1000.0), False),
    "keepalive_period": (0.05, "ping period; must stay below the device watchdog 0.2 s (s)", (0.005, 0.19), True),
    "link_timeout": (0.5, "device silence that counts as link loss (s)", (0.05, 10.0), True),
    "handshake_timeout": (1.0, "longest wait for the device's announce and handshake answers before the port "
                          "is reopened (s)", (0.05, 30.0), True),
    "device_id": ("", "the device to talk to (its handshake id); '' = any Bi-Hap device", None, True),
    "key_file": ("", "shared key file (hex or raw bytes, chmod 600) for an authenticated link; '' = none "
                 "(then only devices that need no key)", None, True),
    "command_timeout": (0.5, "age after which the last feedback command is replaced by zero (s)", (0.01, 60.0), True),
    "backoff_initial": (0.05, "first reconnect delay (s)", (0.001, 10.0), True),
    "backoff_max": (1.0, "longest reconnect delay (s)", (0.001, 60.0), True),
    "calibration_time": (1.0, "gyro-bias calibration at rest when no fused orientation (s)", (0.05, 60.0), True),
    "send_config": (True, "send the firmware configuration below at every (re)connection", None, False),
    "rendering_mode": (0, "0: velocity PID (paper), 1: model feed-forward + PID correction", (0, 1), False),
    "pid_gains_velocity_pid": (list(DEFAULT_GAINS[0]), "velocity PID [P V/(rad/s), I V/rad, D V*s/rad], mode 0",
                               None, False),
    "pid_gains_feedforward": (list(DEFAULT_GAINS[1]), "correction PID [P, I, D], mode 1", None, False),
    # firmware values: ranges = the firmware's hard limits (compared in float32 on both ends)
    "voltage_limit": (6.0, "firmware phase-voltage limit (V)", (_MIN["voltage_limit"], _MAX["voltage_limit"]),
                      False),
    "output_ramp": (1000.0, "firmware PID output ramp (V/s)", (_MIN["output_ramp"], _MAX["output_ramp"]), False),
    "lpf_tf": (0.01, "firmware velocity low-pass time constant (s)", (_MIN["lpf_tf"], _MAX["lpf_tf"]), False),
    "device_torque_limit": (0.05, "firmware torque clamp (N*m)", (_MIN["torque_limit"], _MAX["torque_limit"]),
                            False),
    "speed_limit": (120.0, "firmware flywheel speed-target limit (rad/s)",
                    (_MIN["speed_limit"], _MAX["speed_limit"]), False),
    "washout_tau": (0.5, "firmware momentum desaturation time constant (s)",
                    (_MIN["washout_tau"], _MAX["washout_tau"]), False),
    "washout_deadband": (50.0, "flywheel speed below which no desaturation acts (rad/s)",
                         (_MIN["washout_deadband"], _MAX["washout_deadband"]), False),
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


def _ranges_text() -> dict[str, str]:
    return {name: f"[{rng[0]:g}, {rng[1]:g}]" for name, (_d, _t, rng, _ro) in PARAMETERS.items() if rng}


_GAIN_FIELDS = ("vel_p", "vel_i", "vel_d")
_PARAM_OF_FIELD = {"mode": "rendering_mode", "torque_limit": "device_torque_limit"}


def firmware_config(values: dict) -> FirmwareConfig:
    """The FirmwareConfig that the parameter ``values`` describe, validated against the
    firmware's hard limits exactly as the device will (ValueError naming the parameter)."""
    mode = int(values["rendering_mode"])
    for name in ("pid_gains_velocity_pid", "pid_gains_feedforward"):  # both, so a later switch is valid
        g = list(values[name])
        allowed = ", ".join(f"{_MIN[f]:g}..{_MAX[f]:g}" for f in _GAIN_FIELDS)
        if len(g) != 3:
            raise ValueError(f"{name} = {g}: needs [P, I, D] within [{allowed}]")
        try:
            FirmwareConfig(**dict(zip(_GAIN_FIELDS, (float(x) for x in g)))).validate()
        except ConfigRejected as exc:
            raise ValueError(f"{name} = {g}: {exc}") from None
    gains = values["pid_gains_feedforward" if mode == p.MODE_FEEDFORWARD else "pid_gains_velocity_pid"]
    cfg = FirmwareConfig(mode=mode, vel_p=float(gains[0]), vel_i=float(gains[1]), vel_d=float(gains[2]),
                         voltage_limit=float(values["voltage_limit"]), output_ramp=float(values["output_ramp"]),
                         lpf_tf=float(values["lpf_tf"]), torque_limit=float(values["device_torque_limit"]),
                         speed_limit=float(values["speed_limit"]), washout_tau=float(values["washout_tau"]),
                         washout_deadband=float(values["washout_deadband"]))
    try:
        cfg.validate()
    except ConfigRejected as exc:
        raise ValueError(f"{_PARAM_OF_FIELD.get(exc.field, exc.field)}: {exc}") from None
    return cfg


def bridge_config(values: dict, key: bytes | None = None) -> BridgeConfig:
    """The BridgeConfig that the parameter ``values`` describe (validated); ``key`` from ``key_file``."""
    cfg = BridgeConfig(
        url=str(values["url"]), baudrate=int(values["baudrate"]), torque_limit=float(values["torque_limit"]),
        torque_rate_limit=float(values["torque_rate_limit"]),
        max_vibration_frequency=float(values["max_vibration_frequency"]),
        keepalive_period=float(values["keepalive_period"]), link_timeout=float(values["link_timeout"]),
        command_timeout=float(values["command_timeout"]), backoff_initial=float(values["backoff_initial"]),
        backoff_max=float(values["backoff_max"]), send_config=bool(values["send_config"]),
        device_config=firmware_config(values), calibration_time=float(values["calibration_time"]),
        device_id=str(values["device_id"]), key=key, handshake_timeout=float(values["handshake_timeout"]))
    cfg.validate()
    return cfg


class DeviceBridgeNode(Node):
    """ROS shell: parameters <-> BridgeConfig, messages <-> core hooks."""

    def __init__(self) -> None:
        super().__init__("device_bridge")
        for name, (default, *_rest) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(name))
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._key = load_key(self._values["key_file"]) if self._values["key_file"] else None  # ValueError
        cfg = bridge_config(self._values, self._key)  # ValueError -> main: one line, exit 2
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frame_id = self._values["frame_id"]
        self.target_frame_id = self._values["target_frame_id"]
        self._make_messages()
        self.pub_imu = self.create_publisher(Imu, "/bihap/device/imu", 10)
        self.pub_target = self.create_publisher(PoseStamped, "/bihap/end_effect_target", 10)
        self.pub_state = self.create_publisher(DeviceState, "/bihap/device/state", 10)
        self.pub_torque = self.create_publisher(WrenchStamped, "/bihap/device/torque_sensor", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_command, 10)
        self.create_service(Trigger, "/bihap/device/recentre", self._on_recentre)
        self.core = BridgeCore(cfg, on_imu=self._on_imu, on_torque=self._on_torque, on_link=self._on_link,
                               on_config_result=self._on_config_result)
        self.create_timer(1.0 / float(self._values["state_rate"]), self._publish_state)
        self.create_timer(1.0, self._publish_diagnostics)
        self._diag_prev = (time.monotonic(), 0, 0)
        self._skipped_prev = 0
        self.core.start()
        self.get_logger().info(f"device bridge on {self._values['url']}")

    # ------------------------------------------------------------------ parameters

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self._values)
        for prm in params:
            if prm.name in values:
                values[prm.name] = prm.value
        try:
            cfg = bridge_config(values, self._key)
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

    def _make_messages(self) -> None:
        """One message object per stream, filled and published again and again from the link
        thread (publish serialises at once; building rclpy messages anew costs more than the
        whole frame decode at 900 messages/s)."""
        self._imu_msg = Imu()
        self._imu_msg.header.frame_id = self.frame_id
        self._imu_msg.orientation_covariance = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-2]
        self._imu_msg.angular_velocity_covariance = [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6]
        self._imu_msg.linear_acceleration_covariance = [4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 4e-4]
        self._target_msg = PoseStamped()
        self._target_msg.header.frame_id = self.target_frame_id
        self._torque_msg = WrenchStamped()
        self._torque_msg.header.frame_id = self.frame_id

    def _on_imu(self, est, sample: p.ImuSample, host_time: float) -> None:
        stamp = self._stamp(host_time)
        msg = self._imu_msg
        msg.header.stamp = stamp
        q = est.orientation
        msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = q
        cov = msg.orientation_covariance
        cov[8] = 1e-4 if est.source == "fused" else 1e-2
        cov[0] = 1e-4 if est.calibrated else -1.0  # REP-145: -1 = orientation not known yet
        w = est.angular_velocity
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = w
        a = est.linear_acceleration
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = a
        self.pub_imu.publish(msg)
        if est.calibrated:
            target = self._target_msg
            target.header.stamp = stamp
            o = target.pose.orientation
            o.x, o.y, o.z, o.w = qt.from_euler(est.yaw)
            self.pub_target.publish(target)

    def _on_torque(self, sample: p.TorqueSensorSample, host_time: float) -> None:
        msg = self._torque_msg
        msg.header.stamp = self._stamp(host_time)
        msg.wrench.torque.z = float(sample.torque_z)
        self.pub_torque.publish(msg)

    def _on_link(self, up: bool, reason: str) -> None:
        if up:
            self.get_logger().info(f"device link up: {reason}")
        else:
            self.get_logger().error(f"device link lost: {reason}; reconnecting")

    def _on_config_result(self, msg: p.ConfigResult) -> None:
        if not msg.ok:
            self.get_logger().error(self.core.config_error)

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
        skipped, self._skipped_prev = s["bytes_skipped"] - self._skipped_prev, s["bytes_skipped"]
        if s["connected"]:
            warnings = []
            if s["faults"]:
                warnings.append("device faults: " + ",".join(k for k, bit in p.FAULT_BITS.items()
                                                              if s["faults"] & bit))
            if s["config_error"]:
                warnings.append(s["config_error"])
            if skipped:
                warnings.append(f"the host fell behind: skipped {skipped} bytes of stale telemetry in the last "
                                "second (to stay real time)")
            if not s["authenticated"] and str(self._values["url"]).startswith("socket://"):
                warnings.append("unauthenticated TCP link: any local process can reach this device (set key_file)")
            link.level = DiagnosticStatus.WARN if warnings else DiagnosticStatus.OK
            link.message = "; ".join([s["link_reason"], *warnings])
        else:
            link.level = DiagnosticStatus.ERROR
            detail = "" if s["link_reason"] == s["down_cause"] else f"; now {s['link_state']}: {s['link_reason']}"
            link.message = f"link down for {s['down_for_s']:.1f} s: {s['down_cause']}{detail}"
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


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(args: list[str] | None = None) -> int:
    """Entry point of ``device_bridge``: 0 after SIGINT/SIGTERM, 2 for bad parameters."""
    # our own signal handling: the ROS context must outlive the core's link thread, which
    # publishes; rclpy's handler would shut the context down under it
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    node = None
    code = 0
    try:
        node = DeviceBridgeNode()
        # Python runs our SIGINT/SIGTERM handlers only between bytecodes of the main thread: a
        # wait with no timeout never returns under use_sim_time once /clock stops (the timers
        # are on the node clock), so a stopped lockstep graph could not stop the bridge. Wake
        # at least every 0.2 s of wall time.
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while True:
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:
        code = exit_bad_parameters("device_bridge", exc, _ranges_text())
    finally:
        if node is not None:
            node.close()  # link thread joined: nothing publishes after this
            node.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGTERM, previous)
    return code


if __name__ == "__main__":
    sys.exit(main())
