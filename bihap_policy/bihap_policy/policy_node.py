"""ROS 2 node ``policy_node``: the trained DDPG+HER policy on topics (thin shell over Policy).

Subscribes ``/bihap/hand/observation`` (bihap_msgs/HandObservation) and
``/bihap/end_effect_target`` (geometry_msgs/PoseStamped: EF_t, goal yaw about z); publishes
``/bihap/hand/command`` (bihap_msgs/HandCommand) answering each observation's ``step``, and
``/diagnostics``. The 68 inputs are built exactly as in training (bihap_policy.obs_builder,
bihap_policy.features).

Goal choice per observation: the newest EF_t target whose stamp is not older than
``target_timeout`` s before the observation's stamp; with ``wait_for_target`` (lockstep
experiments) an observation waits up to ``target_wait`` s (wall clock) for a target stamped at
or after it, so goal timing is deterministic. Without a fresh target the sim's own goal in the
observation is used and the stale target is counted (diagnostics WARN). Malformed
observations get no command (counted); a command is never NaN and always within [-1, 1].
An EF_t target whose quaternion has no finite, non-zero norm (NaN/Inf, or squares that overflow
like (0, 0, 1e200, 1e200)) is rejected and counted, never read as yaw 0. Bad parameters: one
line on stderr, exit 2.
"""
from __future__ import annotations

import math
import re
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bihap_msgs.msg import HandCommand, HandObservation
from bihap_policy.obs_builder import ObservationError, build_goal, build_observation, yaw_from_xyzw
from bihap_policy.policy import Policy, PolicyLoadError


def _secs(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _finite_norm(x: float, y: float, z: float, w: float) -> bool:
    """True when the quaternion's norm is finite and not ~0 (checked before anything normalises it)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return math.isfinite(n) and n > 1e-9


def _bad_parameters(node: str, exc: Exception) -> int:
    """The house rule for bad parameters: one stderr line naming the parameter, its value and what is
    allowed (rclpy's range/type messages rephrased, a ValueError as is); exit code 2."""
    text = " ".join(str(exc).split())
    text = re.sub(r"^Invalid parameter value \((.*)\) for parameter\. Reason: Parameter (\S+) out of range\.? "
                  r"Min: (\S+), Max: (\S+), value: .*$", r"\2 = \1: outside the allowed range [\3, \4]", text)
    text = re.sub(r"^Trying to set parameter '(.*)' to '(.*)' of type '(\w+)', expecting type '(\w+)': .*$",
                  lambda m: f"{m[1]} = '{m[2]}' ({m[3].lower()}): wrong type, allowed: {m[4].lower()}", text)
    print(f"{node}: invalid parameters: {text}", file=sys.stderr, flush=True)
    return 2


class PolicyNode(Node):
    """See module docstring."""

    def __init__(self) -> None:
        super().__init__("policy_node")
        self.declare_parameter("checkpoint", "", ParameterDescriptor(
            description="policy.pt or training checkpoint to load; empty: the shipped policy", read_only=True))
        self.declare_parameter("torch_threads", 1, ParameterDescriptor(
            description="torch intra-op threads for inference (1 keeps latency flat on a busy machine)",
            integer_range=[IntegerRange(from_value=1, to_value=16, step=1)], read_only=True))
        self.declare_parameter("target_timeout", 0.5, ParameterDescriptor(
            description="EF_t targets older than this (s) before the observation are stale",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=60.0, step=0.0)]))
        self.declare_parameter("wait_for_target", False, ParameterDescriptor(
            description="lockstep: hold an observation until a target stamped at or after it arrives"))
        self.declare_parameter("target_wait", 0.5, ParameterDescriptor(
            description="with wait_for_target: longest wall-clock wait (s) before using the sim's goal",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0, step=0.0)]))
        import torch

        torch.set_num_threads(int(self.get_parameter("torch_threads").value))
        path = str(self.get_parameter("checkpoint").value) or None
        self.policy = Policy.load(path)
        self.counters = {"observations": 0, "commands": 0, "malformed": 0, "stale_target": 0,
                         "no_target": 0, "targets_rejected": 0, "nonfinite_action": 0}
        self._last_error = ""
        self._target: tuple[float, float] | None = None  # (stamp s, yaw rad)
        self._held: tuple[HandObservation, float] | None = None  # observation waiting for its target
        self._latency_ms: list[float] = []
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.cmd_pub = self.create_publisher(HandCommand, "/bihap/hand/command", qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(HandObservation, "/bihap/hand/observation", self._on_obs, qos)
        self.create_subscription(PoseStamped, "/bihap/end_effect_target", self._on_target, 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self.create_timer(0.01, self._check_held)
        meta = self.policy.metadata
        self.get_logger().info(f"policy_node up: {path or 'shipped policy'} "
                               f"(env steps {meta.get('env_steps', '?')})")

    # ----------------------------------------------------------- callbacks
    def _on_target(self, msg: PoseStamped) -> None:
        q = msg.pose.orientation
        yaw = yaw_from_xyzw(q.x, q.y, q.z, q.w) if _finite_norm(q.x, q.y, q.z, q.w) else math.nan
        if math.isnan(yaw):
            self.counters["targets_rejected"] += 1
            return
        self._target = (_secs(msg.header.stamp), yaw)
        if self._held is not None and self._target[0] >= _secs(self._held[0].header.stamp):
            obs, _ = self._held
            self._held = None
            self._answer(obs, yaw)

    def _on_obs(self, msg: HandObservation) -> None:
        self.counters["observations"] += 1
        if self._held is not None:  # a newer observation supersedes one still waiting
            self._answer(self._held[0])
            self._held = None
        t_obs = _secs(msg.header.stamp)
        if bool(self.get_parameter("wait_for_target").value) and self.count_publishers("/bihap/end_effect_target"):
            if self._target is None or self._target[0] < t_obs:
                self._held = (msg, time.monotonic())
                return
        self._answer(msg)

    def _check_held(self) -> None:
        if self._held is None:
            return
        if time.monotonic() - self._held[1] >= float(self.get_parameter("target_wait").value):
            obs, _ = self._held
            self._held = None
            self._answer(obs)

    # ------------------------------------------------------------- policy
    def _goal_for(self, msg: HandObservation) -> float:
        """Goal yaw (rad) for ``msg``: the fresh EF_t target, else the sim's goal."""
        t_obs = _secs(msg.header.stamp)
        timeout = float(self.get_parameter("target_timeout").value)
        if self._target is not None and t_obs - self._target[0] <= timeout:
            return self._target[1]
        self.counters["stale_target" if self._target is not None else "no_target"] += 1
        g = msg.goal_orientation
        if len(g) != 4 or not _finite_norm(g[0], g[1], g[2], g[3]):
            raise ObservationError("goal_orientation has no finite, non-zero norm")
        return yaw_from_xyzw(g[0], g[1], g[2], g[3])

    def _answer(self, msg: HandObservation, goal_yaw: float | None = None) -> None:
        """Validate, pick the goal (unless given), run the policy and publish the command."""
        t0 = time.perf_counter()
        try:
            obs = build_observation(msg.joint_position, msg.joint_velocity, msg.object_linear_velocity,
                                    msg.object_angular_velocity, msg.object_position, msg.object_orientation)
            goal = build_goal(msg.goal_position, self._goal_for(msg) if goal_yaw is None else goal_yaw)
        except ObservationError as exc:
            self.counters["malformed"] += 1
            self._last_error = str(exc)
            self.get_logger().warning(f"observation {msg.step} rejected: {exc}", throttle_duration_sec=1.0)
            return
        action = self.policy.act(obs, goal)
        if not np.all(np.isfinite(action)):
            self.counters["nonfinite_action"] += 1
            self._last_error = "policy produced a non-finite action"
            return
        cmd = HandCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.step = msg.step
        cmd.action = np.clip(action, -1.0, 1.0).tolist()
        self.cmd_pub.publish(cmd)
        self.counters["commands"] += 1
        self._latency_ms = (self._latency_ms + [1e3 * (time.perf_counter() - t0)])[-500:]

    def _publish_diagnostics(self) -> None:
        c = self.counters
        st = DiagnosticStatus(name="bihap_policy: policy_node", hardware_id="cpu")
        bad = c["malformed"] + c["stale_target"] + c["nonfinite_action"]
        st.level = DiagnosticStatus.WARN if bad else DiagnosticStatus.OK
        st.message = f"{c['malformed']} malformed observations, {c['stale_target']} stale targets" if bad else "ok"
        if self._last_error:
            st.message += f" (last: {self._last_error})"
        lat = np.percentile(self._latency_ms, [50, 99]) if self._latency_ms else [float("nan")] * 2
        st.values = [KeyValue(key=k, value=str(v)) for k, v in c.items()]
        st.values += [KeyValue(key="latency_p50_ms", value=f"{lat[0]:.3f}"),
                      KeyValue(key="latency_p99_ms", value=f"{lat[1]:.3f}")]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args: list[str] | None = None) -> None:
    """Executable entry point (``ros2 run bihap_policy policy_node``)."""
    rclpy.init(args=args)
    node = None
    try:
        node = PolicyNode()
        rclpy.spin(node)
    except PolicyLoadError as exc:
        print(f"policy_node: invalid parameters: checkpoint: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    except (ValueError, ParameterException) as exc:
        raise SystemExit(_bad_parameters("policy_node", exc)) from None
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - rclpy may raise RCLError from a spin interrupted by SIGINT
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
