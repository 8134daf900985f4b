"""ROS 2 node ``policy_node``: the trained DDPG+HER policy on topics (thin shell over Policy).

Subscribes ``/bihap/hand/observation`` (bihap_msgs/HandObservation) and
``/bihap/end_effect_target`` (geometry_msgs/PoseStamped: EF_t, goal yaw about z); publishes
``/bihap/hand/command`` (bihap_msgs/HandCommand) answering each observation's ``step``, and
``/diagnostics``. The 68 inputs are built exactly as in training (bihap_policy.obs_builder,
bihap_policy.features).

Goal choice per observation (:class:`bihap_policy.target_buffer.TargetBuffer`): the newest EF_t
target whose stamp is not older than ``target_timeout`` s before the observation's stamp; with
``wait_for_target`` (lockstep experiments) every observation waits up to ``target_wait`` s (wall
clock) for a target stamped at or after it, whether or not an EF_t publisher is known yet (a
lockstep graph without one waits ``target_wait`` per step: leave the parameter false there), and
takes the newest target stamped at or before it (never one from its future: a generator may
publish a step ahead), so goal timing is deterministic. Without a fresh target the sim's own goal in the
observation is used and the stale target is counted (diagnostics WARN). Malformed
observations get no command (counted); a command is never NaN and always within [-1, 1].
An EF_t target whose quaternion has no finite, non-zero norm (NaN/Inf, or squares that overflow
like (0, 0, 1e200, 1e200)) is rejected and counted, never read as yaw 0. Parameters:
:data:`bihap_policy.params.PARAMETERS`. Bad parameters (an unloadable checkpoint included): one
line on stderr, exit 2; SIGINT/SIGTERM: exit 0 (bihap_common.node_main.run_node).
"""
from __future__ import annotations

import math
import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bihap_common.angles import yaw_from_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.params import declare_parameters
from bihap_common.qos import recorded_stream_qos
from bihap_common.stamps import observation_key, stamp_to_ns
from bihap_msgs.msg import HandCommand, HandObservation
from bihap_policy.obs_builder import ObservationError, build_goal, build_observation
from bihap_policy.params import PARAMETERS, policy_node_config
from bihap_policy.policy import Policy, PolicyLoadError
from bihap_policy.target_buffer import TargetBuffer

__all__ = ["PolicyNode", "main"]

#: squared norm below which a quaternion has no yaw (norm 1e-9; NaN/Inf and overflowing squares too)
_MIN_NORM_SQ = 1e-18


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad) of a ROS-order quaternion; NaN when it has no finite, non-zero norm."""
    return yaw_from_quaternion(x, y, z, w, min_norm_sq=_MIN_NORM_SQ)


class PolicyNode(Node):
    """See module docstring."""

    def __init__(self) -> None:
        super().__init__("policy_node")
        self.config = policy_node_config(declare_parameters(self, PARAMETERS))
        import torch  # noqa: PLC0415 - lazy: torch is slow to import

        torch.set_num_threads(self.config.torch_threads)
        path = self.config.checkpoint
        try:
            self.policy = Policy.load(path)
        except PolicyLoadError as exc:  # a bad checkpoint parameter: run_node prints the one line, exit 2
            raise ValueError(f"checkpoint: {exc}") from None
        self.counters = {"observations": 0, "commands": 0, "malformed": 0, "stale_target": 0,
                         "no_target": 0, "targets_rejected": 0, "nonfinite_action": 0, "target_wait_expired": 0,
                         "repeated_observations": 0}
        self._last_error = ""
        self._targets = TargetBuffer()
        self._held: tuple[HandObservation, float] | None = None  # observation waiting for its target
        self._latency_ms: list[float] = []
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # the inputs first: a lockstep sim starts once it sees our command publisher (and, since
        # it checks, our observation subscription matched)
        self.create_subscription(HandObservation, "/bihap/hand/observation", self._on_obs, qos)
        self.create_subscription(PoseStamped, "/bihap/end_effect_target", self._on_target, 10)
        self.cmd_pub = self.create_publisher(HandCommand, "/bihap/hand/command", recorded_stream_qos())
        self.diagnostics = DiagnosticsPublisher(self, "cpu")
        self.create_timer(1.0, self._publish_diagnostics)
        # target_wait is wall time: under sim time a node-clock timer stands still with the
        # clock it waits on (a lockstep graph whose first target never came waited for the sim's
        # watchdog instead, ~60 s)
        self.create_timer(0.01, self._check_held, clock=Clock(clock_type=ClockType.STEADY_TIME))
        meta = self.policy.metadata
        steps = f"env steps {meta.get('env_steps', '?')}"
        if meta.get("env_steps_in_all", meta.get("env_steps")) != meta.get("env_steps"):
            steps = f"env steps {meta['env_steps_in_all']} in all, {meta['env_steps']} in its last run"
        self.get_logger().info(f"policy_node up: {path or 'shipped policy'} ({steps})")

    # ----------------------------------------------------------- callbacks
    def _on_target(self, msg: PoseStamped) -> None:
        q = msg.pose.orientation
        yaw = _yaw(q.x, q.y, q.z, q.w)
        if math.isnan(yaw):
            self.counters["targets_rejected"] += 1
            return
        self._targets.add(stamp_to_ns(msg.header.stamp), yaw)
        if self._held is not None and self._targets.ready_for(stamp_to_ns(self._held[0].header.stamp)):
            obs, _ = self._held
            self._held = None
            self._answer(obs)

    def _on_obs(self, msg: HandObservation) -> None:
        self.counters["observations"] += 1
        if self._held is not None:
            if observation_key(self._held[0]) == observation_key(msg):
                # the sim's re-send of an unanswered observation 0 (sim_node.START_RESEND) while
                # it waits here for its target: still the same step. (A copy of one already
                # answered is answered again below: that answer may be the one that was lost.)
                self.counters["repeated_observations"] += 1
                return
            self._answer(self._held[0])  # a newer observation supersedes one still waiting
            self._held = None
        # Always held in lockstep, never only "while an EF_t publisher is seen": the graph cache
        # learns of a new publisher asynchronously, so a policy that asked it answered the first
        # observations of a fresh conductor without waiting and the sim stepped on without the
        # targets (a fresh-clone suite run: 2 steps of a tracking test without their goals).
        if self._lockstep() and not self._targets.ready_for(stamp_to_ns(msg.header.stamp)):
            self._held = (msg, time.monotonic())
            return
        self._answer(msg)

    def _check_held(self) -> None:
        if self._held is None:
            return
        wait = float(self.get_parameter("target_wait").value)
        if time.monotonic() - self._held[1] >= wait:
            obs, _ = self._held
            self._held = None
            self.counters["target_wait_expired"] += 1
            self.get_logger().warning(
                f"observation {obs.step}: no target stamped at or after it within target_wait {wait:g} s; "
                "answered with the newest earlier target or the sim's goal", throttle_duration_sec=1.0)
            self._answer(obs)

    # ------------------------------------------------------------- policy
    def _lockstep(self) -> bool:
        return bool(self.get_parameter("wait_for_target").value)

    def _goal_for(self, msg: HandObservation) -> float:
        """Goal yaw (rad) for ``msg``: the fresh EF_t target, else the sim's goal."""
        timeout_ns = int(round(float(self.get_parameter("target_timeout").value) * 1e9))
        choice = self._targets.choose(stamp_to_ns(msg.header.stamp), timeout_ns, causal=self._lockstep())
        if choice.yaw is not None:
            return choice.yaw
        self.counters["stale_target" if choice.why == "stale" else "no_target"] += 1
        g = msg.goal_orientation
        yaw = _yaw(g[0], g[1], g[2], g[3]) if len(g) == 4 else math.nan
        if math.isnan(yaw):
            raise ObservationError("goal_orientation has no finite, non-zero norm")
        return yaw

    def _answer(self, msg: HandObservation) -> None:
        """Validate, pick the goal, run the policy and publish the command."""
        t0 = time.perf_counter()
        try:
            obs = build_observation(msg.joint_position, msg.joint_velocity, msg.object_linear_velocity,
                                    msg.object_angular_velocity, msg.object_position, msg.object_orientation)
            goal = build_goal(msg.goal_position, self._goal_for(msg), obs)  # on the cube's side of ±pi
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
        bad = c["malformed"] + c["stale_target"] + c["nonfinite_action"]
        message = f"{c['malformed']} malformed observations, {c['stale_target']} stale targets" if bad else "ok"
        if self._last_error:
            message += f" (last: {self._last_error})"
        lat = np.percentile(self._latency_ms, [50, 99]) if self._latency_ms else [float("nan")] * 2
        values: dict[str, object] = dict(c)
        values["latency_p50_ms"] = f"{lat[0]:.3f}"
        values["latency_p99_ms"] = f"{lat[1]:.3f}"
        self.diagnostics.publish_status("bihap_policy: policy_node", WARN if bad else OK, message, values)


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_policy policy_node``): exit 0 after SIGINT/SIGTERM,
    2 for bad parameters (an unloadable checkpoint included), 1 for a crash."""
    return run_node(PolicyNode, "policy_node", args)


if __name__ == "__main__":
    sys.exit(main())
