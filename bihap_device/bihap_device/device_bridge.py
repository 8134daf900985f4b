"""``device_bridge`` node: ROS 2 shell over :class:`~bihap_device.bridge_core.BridgeCore`.

Publishes ``/bihap/device/imu`` (sensor_msgs/Imu, REP-145: orientation of the device
frame in a fixed, recentred frame; angular velocity rad/s and specific force m/s^2 in the
device frame), ``/bihap/end_effect_target`` (geometry_msgs/PoseStamped: pure yaw of the
device relative to the recentred zero), ``/bihap/device/state`` (bihap_msgs/DeviceState: from
the link thread when the device reports its motor (each MotorState frame, the GY-95T's samples
for ``transport:=stock``), at most ``state_rate`` Hz; at once on a link change; at
:data:`STATE_KEEPALIVE_HZ` while the device is silent), ``/bihap/device/torque_sensor``
(geometry_msgs/WrenchStamped, torque about z, N*m) and ``/diagnostics`` (1 Hz: link ERROR
while down, with why and since when; WARN for device faults, a refused configuration or an unauthenticated TCP link;
orientation WARN when yaw comes from gyro integration). ``DeviceState.connected`` is
true only while a session (a handshake the device answered) is up and frames arrive.
Subscribes ``/bihap/feedback/command`` (bihap_msgs/FeedbackCommand, read from its bytes). Service
``/bihap/device/recentre`` (std_srvs/Trigger).

``transport:=stock`` (the tethered stock-parts configuration): the same topics from a GY-95T
on ``imu_url`` and a stock SimpleFOC board on ``motor_url``
(:class:`~bihap_device.stock_bridge_core.StockBridgeCore`; no torque sensor, no vibration).

Parameters: :data:`bihap_device.params.BRIDGE_PARAMETERS`. Bad parameters: one line on stderr,
exit 2. SIGINT/SIGTERM: exit 0; the core (and its link thread) stops in ``destroy_node``, before
the ROS context goes (bihap_common.node_main.run_node installs no rclpy signal handler), so a
clean stop logs no link loss and no publisher error.
"""

from __future__ import annotations

import math
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from bihap_common.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.params import allowed_texts, declare_parameters
from bihap_common.serialized_stamped import StampedTailReader, checked_template
from bihap_msgs.msg import DeviceState, FeedbackCommand

from . import protocol as p
from . import quaternion as qt
from .bridge_core import BridgeCore
from .params import BRIDGE_PARAMETERS, bridge_config, check_transport, stock_config
from .report_pacer import ReportPacer
from .session import load_key
from .stock_bridge_core import StockBridgeCore

__all__ = ["DeviceBridgeNode", "main", "STATE_KEEPALIVE_HZ"]

#: /bihap/device/state at least this often, also while no device frames drive it (link down,
#: device silent), Hz: four messages within the feedback node's 0.2 s input_timeout
STATE_KEEPALIVE_HZ = 20.0


COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""The feedback command: reliable, only the newest kept. Each command holds the whole state
(torque, vibration, task state), so one that a newer one overtook is worth nothing; with a
deeper queue a bridge that fell behind a 200 Hz stream would render every torque up to
depth x 5 ms late instead of catching up at once (the likely cause of a feed-forward rise time
of 59 ms instead of ~18 ms in one device-torque test run on a loaded machine)."""


COMMAND_FIELDS = StampedTailReader("3dB")
"""A FeedbackCommand's fields after its header, read from its bytes: torque (N*m), vibration
amplitude (0..1) and frequency (Hz), float64, then the task state (uint8) - the feedback node's
``COMMAND_TAIL``, whose layout it checks against rclpy when it starts."""

POSE_DOUBLES = 7      #: PoseStamped's trailing float64 fields: position (3), orientation (4)
WRENCH_DOUBLES = 6    #: WrenchStamped's: force (3), torque (3)
IMU_DOUBLES = 37      #: Imu's: orientation (4), angular velocity (3), acceleration (3), each + covariance (9)
ANGULAR_VELOCITY_COVARIANCE = (1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6)    #: (rad/s)^2
LINEAR_ACCELERATION_COVARIANCE = (4e-4, 0.0, 0.0, 0.0, 4e-4, 0.0, 0.0, 0.0, 4e-4)  #: (m/s^2)^2

#: How long the link thread trusts its last look at the subscriber counts and the clock source, s
#: (a subscriber that joins is served from at most this much later; DDS discovery takes longer)
GRAPH_LOOK_PERIOD = 0.1


class GraphLook:
    """What the link thread asks of the ROS graph for every sample (is anyone subscribed to
    the IMU and torque-sensor streams, is sim time active), looked up at most every
    :data:`GRAPH_LOOK_PERIOD` s instead of per sample: at the device's ~600 reads a second the
    lookups were ~1/12 of the link thread's Python time."""

    def __init__(self, node: Node, imu: Publisher, torque: Publisher) -> None:
        self._node, self._imu, self._torque = node, imu, torque
        self._next = -math.inf
        self.imu_wanted = self.torque_wanted = self.sim_time = False

    def refresh(self, now: float) -> None:
        """Look again when the last look is older than the period (``now``: monotonic s)."""
        if now < self._next:
            return
        self._next = now + GRAPH_LOOK_PERIOD
        self.imu_wanted = self._imu.get_subscription_count() > 0
        self.torque_wanted = self._torque.get_subscription_count() > 0
        self.sim_time = bool(getattr(self._node.get_clock(), "ros_time_is_active", False))


def pose_message(frame_id: str, sec: int, nanosec: int, v) -> PoseStamped:
    """A PoseStamped with this frame id, stamp and trailing float64 values, field by field (what each
    :class:`bihap_common.serialized_stamped.SerializedStamped` template is checked against)."""
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame_id, sec, nanosec
    p_, o = msg.pose.position, msg.pose.orientation
    p_.x, p_.y, p_.z, o.x, o.y, o.z, o.w = v
    return msg


def wrench_message(frame_id: str, sec: int, nanosec: int, v) -> WrenchStamped:
    """A WrenchStamped with this frame id, stamp and trailing float64 values, field by field (what each
    :class:`bihap_common.serialized_stamped.SerializedStamped` template is checked against)."""
    msg = WrenchStamped()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame_id, sec, nanosec
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = v
    return msg


def imu_message(frame_id: str, sec: int, nanosec: int, v) -> Imu:
    """An Imu with this frame id, stamp and trailing float64 values, field by field (what each
    :class:`bihap_common.serialized_stamped.SerializedStamped` template is checked against)."""
    msg = Imu()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame_id, sec, nanosec
    o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
    o.x, o.y, o.z, o.w = v[0:4]
    msg.orientation_covariance = list(v[4:13])
    w.x, w.y, w.z = v[13:16]
    msg.angular_velocity_covariance = list(v[16:25])
    a.x, a.y, a.z = v[25:28]
    msg.linear_acceleration_covariance = list(v[28:37])
    return msg


_STATE_FLOATS = ("flywheel_speed", "flywheel_speed_target", "phase_voltage", "torque_command",
                 "torque_estimate", "battery_voltage")
_STATE_INTS = ("faults", "watchdog_trips", "frames_received", "frames_corrupt", "commands_sent",
               "commands_rejected", "reconnects")


class DeviceBridgeNode(Node):
    """ROS shell: parameters <-> BridgeConfig, messages <-> core hooks."""

    def __init__(self) -> None:
        super().__init__("device_bridge")
        self._values = declare_parameters(self, BRIDGE_PARAMETERS)
        self._key = load_key(self._values["key_file"]) if self._values["key_file"] else None  # ValueError
        cfg = bridge_config(self._values, self._key)  # ValueError -> main: one line, exit 2
        self.transport = check_transport(self._values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.frame_id = self._values["frame_id"]
        self.target_frame_id = self._values["target_frame_id"]
        self._make_messages()
        self.pub_imu = self.create_publisher(Imu, "/bihap/device/imu", 10)
        self.pub_target = self.create_publisher(PoseStamped, "/bihap/end_effect_target", 10)
        self.pub_state = self.create_publisher(DeviceState, "/bihap/device/state", 10)
        self.pub_torque = self.create_publisher(WrenchStamped, "/bihap/device/torque_sensor", 10)
        self._graph = GraphLook(self, self.pub_imu, self.pub_torque)
        self._commands_unreadable = 0  # FeedbackCommand bytes that were not one (dropped)
        where = (f"GY-95T {self._values['imu_url']} + SimpleFOC {self._values['motor_url']}"
                 if self.transport == "stock" else str(self._values["url"]))
        self.diagnostics = DiagnosticsPublisher(self, where)
        self.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_command_bytes, COMMAND_QOS,
                                 raw=True)
        self.create_service(Trigger, "/bihap/device/recentre", self._on_recentre)
        # DeviceState rides on the device's own reports (no 100 Hz timer waking the executor)
        self._state_pacer = ReportPacer(float(self._values["state_rate"]), 1.0 / STATE_KEEPALIVE_HZ)
        if self.transport == "stock":
            self.core = StockBridgeCore(stock_config(self._values), on_imu=self._on_stock_imu, on_link=self._on_link)
        else:
            self.core = BridgeCore(cfg, on_imu=self._on_imu, on_torque=self._on_torque,
                                   torque_wanted=self._torque_wanted,
                                   on_link=self._on_link,
                                   on_motor_state=self._on_motor_state, on_config_result=self._on_config_result)
        self.create_timer(1.0 / STATE_KEEPALIVE_HZ, self._state_keepalive)
        self.create_timer(1.0, self._publish_diagnostics)
        self._diag_prev = (time.monotonic(), 0, 0)
        self._skipped_prev = 0
        try:
            self.core.start()
            self.get_logger().info(f"device bridge on {where}")
        except BaseException:  # e.g. Ctrl-C right here: no link thread may outlive the node
            self.core.stop()
            raise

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
            if self.transport == "bihap" and cfg.device_config != self.core.config.device_config and cfg.send_config:
                self.core.send_config(cfg.device_config)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ time

    def _stamp(self, host_time: float, stamp) -> None:
        """Set ``stamp`` (builtin_interfaces/Time) to the ROS time of a host-monotonic instant."""
        stamp.sec, stamp.nanosec = self._stamp_parts(host_time)

    def _stamp_parts(self, host_time: float) -> tuple[int, int]:
        """(sec, nanosec) of the ROS time of a host-monotonic instant (s).

        On the system clock (no sim time) that is ``time.time_ns()`` less the instant's age, with
        no rclpy Clock or Time object on the way (they were ~15 % of the link thread's Python time
        at the device's 800 samples/s); under sim time the node clock's now, less the age."""
        mono = time.monotonic()
        self._graph.refresh(mono)
        now_ns = self.get_clock().now().nanoseconds if self._graph.sim_time else time.time_ns()
        ns = max(0, now_ns - int((mono - host_time) * 1e9))
        return divmod(ns, 1_000_000_000)

    # ------------------------------------------------------------------ device -> ROS

    def _make_messages(self) -> None:
        """The link thread's streams as CDR templates (:mod:`bihap_common.serialized_stamped`):
        each publish packs the stamp and the values into bytes serialised once, with no rclpy
        message on the way (filling one costs more than the frame's decode at 900 messages/s).
        Each template is checked against rclpy's own serialisation here."""
        self._imu_raw = checked_template(Imu, IMU_DOUBLES, imu_message, self.frame_id)
        self._target_raw = checked_template(PoseStamped, POSE_DOUBLES, pose_message, self.target_frame_id)
        self._torque_raw = checked_template(WrenchStamped, WRENCH_DOUBLES, wrench_message, self.frame_id)
        self._state_msg = DeviceState()
        self._state_msg.header.frame_id = self.frame_id
        self._state_lock = threading.Lock()

    def _on_imu(self, est, sample: p.ImuSample, host_time: float) -> None:
        sec, nanosec = self._stamp_parts(host_time)
        if self._graph.imu_wanted:
            cov = (1e-4 if est.calibrated else -1.0,  # REP-145: -1 = orientation not known yet
                   0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4 if est.source == "fused" else 1e-2)
            self.pub_imu.publish(self._imu_raw.pack(sec, nanosec, (
                *est.orientation, *cov, *est.angular_velocity, *ANGULAR_VELOCITY_COVARIANCE,
                *est.linear_acceleration, *LINEAR_ACCELERATION_COVARIANCE)))
        if est.calibrated:
            self.pub_target.publish(self._target_raw.pack(sec, nanosec, (0.0, 0.0, 0.0, *qt.from_euler(est.yaw))))

    def _torque_wanted(self) -> bool:
        """Decode the torque-sensor stream? (the link thread asks before every read burst)"""
        self._graph.refresh(time.monotonic())
        return self._graph.torque_wanted

    def _on_stock_imu(self, est, sample: p.ImuSample, host_time: float) -> None:
        self._on_imu(est, sample, host_time)
        self._publish_state(at=host_time)

    def _on_motor_state(self, msg: p.MotorState, host_time: float) -> None:
        self._publish_state(at=host_time)

    def _state_keepalive(self) -> None:
        if self._state_pacer.keepalive_due(time.monotonic()):
            self._publish_state()

    def _on_torque(self, sample: p.TorqueSensorSample, host_time: float) -> None:
        # (called only while someone subscribes: the core's torque_wanted skips the stream otherwise)
        sec, nanosec = self._stamp_parts(host_time)
        self.pub_torque.publish(self._torque_raw.pack(sec, nanosec, (0.0, 0.0, 0.0, 0.0, 0.0, sample.torque_z)))

    def _on_link(self, up: bool, reason: str) -> None:
        if up:
            self.get_logger().info(f"device link up: {reason}")
        else:
            self.get_logger().error(f"device link lost: {reason}; reconnecting")
        self._publish_state()  # after the log line: a reader that sees the change finds it logged

    def _on_config_result(self, msg: p.ConfigResult) -> None:
        if not msg.ok:
            self.get_logger().error(self.core.config_error)

    def _publish_state(self, at: float | None = None) -> None:
        """Publish /bihap/device/state (from any thread). ``at``: the host time of the device
        report that drives it (s, monotonic): only when the pacer says it is due (at most
        state_rate Hz). None: now, unconditionally (keep-alive, link change)."""
        now = time.monotonic()
        if at is None:
            self._state_pacer.sent(now)
        elif not self._state_pacer.report(at, now):
            return
        s = self.core.snapshot()
        with self._state_lock:  # one message object, filled from the link thread or the keep-alive timer
            msg = self._state_msg
            self._stamp(now, msg.header.stamp)
            msg.connected = bool(s["connected"])
            msg.rendering_mode = int(s["rendering_mode"])
            for name in _STATE_FLOATS:
                setattr(msg, name, float(s[name]))
            for name in _STATE_INTS:
                setattr(msg, name, int(s[name]))
            self.pub_state.publish(msg)

    def _publish_diagnostics(self) -> None:
        s = self.core.snapshot()
        t, n_imu, n_torque = time.monotonic(), s["imu_samples"], s["torque_samples"]
        t0, i0, q0 = self._diag_prev
        self._diag_prev = (t, n_imu, n_torque)
        dt = max(t - t0, 1e-6)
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
            link_level = WARN if warnings else OK
            link_message = "; ".join([s["link_reason"], *warnings])
        else:
            link_level = ERROR
            detail = "" if s["link_reason"] == s["down_cause"] else f"; now {s['link_state']}: {s['link_reason']}"
            link_message = f"link down for {s['down_for_s']:.1f} s: {s['down_cause']}{detail}"
        values = dict(s)
        values["imu_rate_hz"] = f"{(n_imu - i0) / dt:.1f}"
        values["torque_sensor_rate_hz"] = f"{(n_torque - q0) / dt:.1f}"
        values["commands_unreadable"] = str(self._commands_unreadable)
        values["rtt_ms"] = "nan" if math.isnan(s["rtt_s"]) else f"{s['rtt_s'] * 1e3:.2f}"
        if s["orientation_source"] == "fused":
            ori_level, ori_message = OK, "fused orientation from the device IMU"
        elif s["orientation_source"] == "gyro":
            ori_level = WARN
            ori_message = ("yaw from gyro integration (6-DoF, no fused orientation): it drifts; recentre "
                           "regularly" if s["gyro_calibrated"] else "calibrating gyro bias: hold the device still")
        else:
            ori_level, ori_message = WARN, "no IMU data"
        d = self.diagnostics
        d.publish(d.status("bihap_device: link", link_level, link_message, values),
                  d.status("bihap_device: orientation", ori_level, ori_message))

    # ------------------------------------------------------------------ ROS -> device

    def _on_command_bytes(self, data: bytes) -> None:
        """A FeedbackCommand as CDR bytes (``raw=True``): its torque and vibration read with one
        ``struct.unpack_from`` (:data:`COMMAND_FIELDS`); rclpy's conversion of the message into
        Python objects cost ~35 us a command, on the path from a pose to the torque frame (issue
        18). Unreadable bytes are dropped and counted (``commands_unreadable`` on /diagnostics)."""
        try:
            torque, amplitude, frequency, _state = COMMAND_FIELDS.read(data)[2]
        except ValueError as exc:
            self._commands_unreadable += 1
            self.get_logger().warn(f"unreadable feedback command dropped: {exc}", throttle_duration_sec=1.0)
            return
        if not self.core.set_command(torque, amplitude, frequency):
            self.get_logger().warn("feedback command rejected (NaN/Inf)", throttle_duration_sec=1.0)

    def _on_recentre(self, request, response):
        self.core.recentre()
        response.success = True
        response.message = "yaw zero set at the present heading"
        return response

    def close(self) -> None:
        """Zero the device and stop the core (and its link thread, which publishes)."""
        if hasattr(self, "core"):
            self.core.stop()

    def destroy_node(self) -> None:
        """Stop the core first: nothing publishes once the publishers go."""
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``device_bridge``: 0 after SIGINT/SIGTERM, 2 for bad parameters, 1 for a crash.

    ``run_node`` wakes from the executor's wait at least every 0.2 s of wall time: the timers are
    on the node clock, so under use_sim_time a wait without a timeout would never return once
    /clock stops, and Python runs the signal handler only between bytecodes of the main thread.
    """
    return run_node(DeviceBridgeNode, "device_bridge", args, spin_timeout_s=0.2,
                    allowed=allowed_texts(BRIDGE_PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
