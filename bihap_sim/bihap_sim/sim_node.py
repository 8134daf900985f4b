"""ROS 2 node ``sim_node``: the hand + cube simulation on topics (thin shell over HandSim).

Modes (parameter ``mode``):
- ``realtime``: a wall-clock timer steps the sim every ``control_period`` s, zero-order
  holding the latest valid command.
- ``lockstep``: publish observation k and ``/clock``, wait for the HandCommand answering k
  (up to ``lockstep_timeout`` s, then step with the last command and count a warning), step.
  Deterministic for a seed; runs as fast as the graph answers. Observation 0 alone is sent
  again, unchanged, every :data:`START_RESEND` s while unanswered (counted ``start_resends``).

Topics: subscribes ``/bihap/hand/command`` (bihap_msgs/HandCommand) and
``/bihap/end_effect_target`` (geometry_msgs/PoseStamped, goal yaw); publishes
``/clock`` (lockstep only; first), ``/bihap/object/pose``, ``/bihap/hand/observation`` and
``/bihap/hand/joint_states`` (only while someone subscribes), in that order, all with one stamp,
and ``/diagnostics`` (realtime: WARN with the age when no valid command
arrived for ``command_timeout`` s: a dead policy is not "ok"). Service ``/bihap/sim/reset``
(bihap_msgs/ResetSim). Parameters: :data:`bihap_sim.params.PARAMETERS`. Bad parameters (at
start-up only): one line on stderr, exit 2; SIGINT/SIGTERM: exit 0 (bihap_common.node_main.run_node).
A bad message or request in a callback is dropped and counted, never an exit.
"""
from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from bihap_common.angles import unwrap, yaw_from_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import run_node
from bihap_common.params import declare_parameters
from bihap_common.qos import recorded_stream_qos
from bihap_msgs.msg import HandCommand, HandObservation
from bihap_msgs.srv import ResetSim
from bihap_sim.command_check import CommandCheck, check_command
from bihap_sim.commander import commander_ready
from bihap_sim.hand_sim import CONTROL_DT, N_ACTIONS, HandSim, SimState
from bihap_sim.params import MODES, PARAMETERS, check_initial_yaw, sim_node_config
from bihap_sim.rotations import wxyz_to_xyzw

__all__ = ["SimNode", "MODES", "main", "START_SETTLE", "START_RESEND"]

#: s (wall) the commander must stay ready before observation 0 goes out. Matching is per side:
#: our writer can match a reader before that reader has matched us back, and a sample sent in
#: between is lost to it (observation 0 missed the policy or the game's conductor in about one
#: quick game of four, and the graph waited ``lockstep_timeout`` or the policy's ``target_wait``);
#: both sides of a localhost match complete within milliseconds of each other.
START_SETTLE = 0.5

#: s (wall) after which an unanswered observation 0 is sent again, the same message with the same
#: stamp (no new /clock tick), until it is answered or ``lockstep_timeout`` steps on. The graph
#: shows only our side of each match: the commander's reader may not have matched our writer yet
#: (observation 0 is dropped there) or its command writer may not have matched our reader (its
#: answer is lost), and START_SETTLE cannot see either; a clean game run at cdea067 waited the 30 s
#: lockstep timeout at its first step. A commander answers the copy; an answer to both is one
#: stale command. Only observation 0: later steps run on matched endpoints.
START_RESEND = 1.0


def _stamp(seconds: float) -> Time:
    sec = int(math.floor(seconds))
    return Time(sec=sec, nanosec=int(round((seconds - sec) * 1e9)) % 1_000_000_000)


class SimNode(Node):
    """See module docstring."""

    def __init__(self) -> None:
        super().__init__("sim_node")
        # checked before the (slow, chatty) simulator loads; ValueError -> run_node: one line, exit 2
        self.config = sim_node_config(declare_parameters(self, PARAMETERS))
        self.mode = self.config.mode
        self.sim = HandSim()
        self._lock = threading.Lock()
        self._pending: HandCommand | None = None
        self._last_action = np.zeros(N_ACTIONS)
        self._episode = 0
        self._total_steps = 0
        self._seed = self.config.seed
        self._next_seed = self._seed
        self._goal_yaw: float | None = None
        self.counters = {"steps": 0, "commands": 0, "rejected": 0, "stale": 0, "timeouts": 0, "resets": 0,
                         "drops": 0, "goals_rejected": 0, "start_resends": 0}
        self._last_reject = ""
        self._last_command_at: float | None = None  # monotonic time of the last valid command
        self._started_at = time.monotonic()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        recorded = recorded_stream_qos()  # a stalled recorder must not lose a lockstep step
        self.obs_pub = self.create_publisher(HandObservation, "/bihap/hand/observation", recorded)
        self.js_pub = self.create_publisher(JointState, "/bihap/hand/joint_states", recorded)
        self.pose_pub = self.create_publisher(PoseStamped, "/bihap/object/pose", recorded)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.diagnostics = DiagnosticsPublisher(self, "mujoco")
        self._cmd_sub = self.create_subscription(HandCommand, "/bihap/hand/command", self._on_command, qos)
        self.create_subscription(PoseStamped, "/bihap/end_effect_target", self._on_target, 10)
        self.create_service(ResetSim, "/bihap/sim/reset", self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)
        self._reset(self._take_seed(), self._initial_yaw())
        self._started = self._finished = False
        self._ready_since: float | None = None  # wall time the commander was first seen ready
        self._tick = 0
        self._published_at = time.monotonic()
        self._first_obs: HandObservation | None = None  # observation 0 until it is answered
        self._resend_timer = None
        if self.mode == "realtime":
            self.create_timer(self.config.control_period, self._realtime_tick)
        else:
            self._start_timer = self.create_timer(0.02, self._lockstep_start_check)
            # re-armed at every publish: fires only when an answer is late (no idle wake-ups)
            self._watchdog = self.create_timer(self.config.lockstep_timeout, self._lockstep_watchdog)
        self.get_logger().info(f"sim_node up: mode={self.mode} seed={self._seed}")

    # -------------------------------------------------------------- params
    def _on_set_parameters(self, params) -> SetParametersResult:
        """Run-time changes: only ``reset_on_drop`` and ``initial_yaw`` (ranges are checked by rclpy)."""
        for p in params:
            if p.name == "initial_yaw":
                try:
                    check_initial_yaw(p.value)
                except ValueError:
                    return SetParametersResult(successful=False, reason="initial_yaw must be finite or NaN")
        return SetParametersResult(successful=True)

    def _initial_yaw(self) -> float | None:
        y = float(self.get_parameter("initial_yaw").value)
        return None if math.isnan(y) else y

    def _take_seed(self) -> int:
        s = self._next_seed
        self._next_seed += 1
        return s

    # ------------------------------------------------------------ callbacks
    def _on_command(self, msg: HandCommand) -> None:
        check = check_command(msg.action)
        with self._lock:
            if check is not CommandCheck.OK:
                self.counters["rejected"] += 1
                self._last_reject = check.value
                self.get_logger().warning(f"rejected hand command for step {msg.step}: {check.value}",
                                          throttle_duration_sec=1.0)
                return
            self.counters["commands"] += 1
            self._last_command_at = time.monotonic()
            if self.mode == "realtime":
                self._pending = msg
                return
        self._lockstep_command(msg)

    def _on_target(self, msg: PoseStamped) -> None:
        q = msg.pose.orientation
        # NaN for NaN/Inf, a norm below 1e-6, or squares that overflow: (0, 0, 1e200, 1e200)
        yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        if math.isnan(yaw):
            with self._lock:
                self.counters["goals_rejected"] += 1
            return
        with self._lock:
            self._goal_yaw = yaw if self._goal_yaw is None else unwrap(self._goal_yaw, yaw)
            self.sim.set_goal_yaw(self._goal_yaw, near_object=True)  # the operator's target, the short way

    def _on_reset(self, req: ResetSim.Request, resp: ResetSim.Response) -> ResetSim.Response:
        seed = int(req.seed) if req.seed >= 0 else self._take_seed()
        yaw = None if math.isnan(req.initial_yaw) else float(req.initial_yaw)
        if yaw is not None and math.isinf(yaw):  # a bad request is refused, never a crash of the node
            resp.success, resp.message, resp.episode, resp.seed_used = (
                False, f"initial_yaw = {yaw}: allowed a finite yaw (rad), or NaN", self._episode, seed)
            return resp
        with self._lock:
            self._reset(seed, yaw if yaw is not None else self._initial_yaw())
            self._publish_state(self.sim.state())
            self._mark_published()
        resp.success, resp.message, resp.episode, resp.seed_used = True, f"reset with seed {seed}", self._episode, seed
        return resp

    # ------------------------------------------------------------- stepping
    def _reset(self, seed: int, yaw: float | None) -> None:
        st = self.sim.reset(seed=seed, initial_yaw=yaw, goal_yaw=self._goal_yaw)
        self._episode = self.counters["resets"]  # episode 0 is the state after the start-up reset
        self.counters["resets"] += 1
        self._last_action = np.zeros(N_ACTIONS)
        self._pending = None
        self._last_state = st
        self._first_obs = None  # a reset's observation is a new one: observation 0 is not re-sent

    def _step_once(self, action: np.ndarray) -> SimState:
        st = self.sim.step(action)
        self._total_steps += 1
        self.counters["steps"] += 1
        if st.dropped:
            self.counters["drops"] += 1
            if bool(self.get_parameter("reset_on_drop").value):
                self._reset(self._take_seed(), self._initial_yaw())
                st = self.sim.state()
        self._last_state = st
        return st

    def _realtime_tick(self) -> None:
        with self._lock:
            if self._pending is not None:
                self._last_action = np.asarray(self._pending.action, dtype=np.float64)
                self._pending = None
            st = self._step_once(self._last_action)
            self._publish_state(st)

    # lockstep: everything happens in executor callbacks (no thread hand-off on the hot path)
    def _lockstep_start_check(self) -> None:
        """Publish the first observation once a commander is matched (or at once if not waiting)."""
        if self._started:
            return
        if bool(self.get_parameter("wait_for_commander").value):
            now = time.monotonic()
            if not self._commander_ready():
                self._ready_since = None
                return
            if self._ready_since is None:
                self._ready_since = now
            if now - self._ready_since < START_SETTLE:
                return
        self._started = True
        self._start_timer.cancel()
        with self._lock:
            self._first_obs = self._publish_state(self.sim.state())
            self._mark_published()
        self._resend_timer = self.create_timer(START_RESEND, self._resend_first_observation)

    def _resend_first_observation(self) -> None:
        """Observation 0 still unanswered after START_RESEND: send the same message again."""
        with self._lock:
            msg = self._first_obs
            if msg is None or self._finished:
                self._resend_timer.cancel()
                return
            self.obs_pub.publish(msg)
            self.counters["start_resends"] += 1
            if self.counters["start_resends"] == 1:
                self.get_logger().info(f"observation 0 unanswered for {START_RESEND:g} s: sent again "
                                       "(an endpoint of the commander not matched yet)")

    def _mark_published(self) -> None:
        """An observation went out: its answer is due within ``lockstep_timeout`` from now. The
        watchdog timer is re-armed too: its period is the timeout, so a timer left running from
        before (e.g. from the node's start while it waited for a commander) would find the answer
        not yet late and look again only a whole period later (observation 0 of a game graph
        waited ~60 s, not 30)."""
        self._published_at = time.monotonic()
        if self.mode == "lockstep":
            self._watchdog.reset()

    def _commander_ready(self) -> bool:
        """Observation 0 will reach the commander and its answer will reach us
        (:func:`bihap_sim.commander.commander_ready` over the graph). Only "some observation
        reader matched" let a recorder's reader start the sim while the policy's subscription did
        not exist yet: observation 0 never reached the policy, and an experiment's graph waited
        ``lockstep_timeout`` (30 s) for its answer (2 of 6 runs of a 1-test tracking graph)."""
        return commander_ready(
            self._cmd_sub.get_publisher_count(),
            [(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(self._cmd_sub.topic_name)],
            [(i.node_namespace, i.node_name) for i in self.get_subscriptions_info_by_topic(self.obs_pub.topic_name)],
            self.obs_pub.get_subscription_count())

    def _lockstep_command(self, msg: HandCommand) -> None:
        """A valid command arrived: step if it answers the current observation."""
        with self._lock:
            if not self._started or self._finished:
                return
            if msg.step != self.sim.step_index:
                self.counters["stale"] += 1
                return
            self._lockstep_advance(np.asarray(msg.action, dtype=np.float64))

    def _lockstep_watchdog(self) -> None:
        """No answer within ``lockstep_timeout``: step with the last command and count a warning."""
        with self._lock:
            if not self._started or self._finished:
                return
            timeout = float(self.get_parameter("lockstep_timeout").value)
            if time.monotonic() - self._published_at < timeout:
                return
            self.counters["timeouts"] += 1
            self.get_logger().warning(
                f"no command for step {self.sim.step_index} within {timeout:.3f} s; stepping with the last one",
                throttle_duration_sec=2.0)
            self._lockstep_advance(self._last_action)

    def _lockstep_advance(self, action: np.ndarray) -> None:
        """Step once and publish (caller holds the lock)."""
        self._first_obs = None  # answered (or given up on): no more re-sends
        self._last_action = action
        st = self._step_once(action)
        self._publish_state(st)
        self._mark_published()
        max_steps = int(self.get_parameter("max_steps").value)
        if max_steps and self._total_steps >= max_steps:
            self._finished = True
            self.get_logger().info(f"lockstep finished after {self._total_steps} steps")

    # ------------------------------------------------------------ publishing
    def _publish_state(self, st: SimState) -> HandObservation:
        """Publish /clock (lockstep), pose, observation and joint states of ``st``; returns the
        observation message."""
        if self.mode == "lockstep":
            # one /clock tick per published observation, from 0.04 s on (rclpy reads t = 0 as
            # "no time yet"; a reset observation gets a tick of its own, never a repeated stamp)
            self._tick += 1
            stamp = _stamp(self._tick * CONTROL_DT)
            self.clock_pub.publish(Clock(clock=stamp))
        else:
            stamp = self.get_clock().now().to_msg()
        o = st.observation
        # the pose before the observation: in a lockstep graph the pose starts the longer chains
        # (the game's score, the feedback command) and the observation the shorter one (the
        # policy, which waits for the step's target anyway); every reader pairs them by stamp
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, "world"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in o[54:57])
        xyzw = wxyz_to_xyzw(o[57:61])
        x, y, z, w = (float(v) for v in xyzw)
        pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z, pose.pose.orientation.w = x, y, z, w
        self.pose_pub.publish(pose)
        msg = HandObservation()
        msg.header.stamp, msg.header.frame_id = stamp, "world"
        msg.step, msg.episode = st.step, self._episode
        msg.joint_position, msg.joint_velocity = o[0:24], o[24:48]
        msg.object_linear_velocity, msg.object_angular_velocity = o[48:51], o[51:54]
        msg.object_position = o[54:57]
        msg.object_orientation = xyzw
        msg.goal_position = st.goal[0:3]
        msg.goal_orientation = wxyz_to_xyzw(st.goal[3:7])
        msg.object_yaw, msg.object_dropped = st.object_yaw, st.dropped
        self.obs_pub.publish(msg)
        if self.js_pub.get_subscription_count():  # (2 us; a JointState with 24 names is not free)
            js = JointState()
            js.header.stamp = stamp
            js.name = self.sim.joint_names
            js.position, js.velocity = o[0:24].tolist(), o[24:48].tolist()
            self.js_pub.publish(js)
        return msg

    def _publish_diagnostics(self) -> None:
        with self._lock:
            c = dict(self.counters)
        problems = c["rejected"] + c["timeouts"] + c["goals_rejected"]
        level = WARN if problems else OK
        message = (f"{c['timeouts']} lockstep timeouts, {c['rejected']} commands rejected"
                   + (f" (last: {self._last_reject})" if self._last_reject else "")) if problems else "ok"
        values: dict[str, object] = dict(c)
        if self.mode == "realtime":
            now = time.monotonic()
            age = now - (self._last_command_at if self._last_command_at is not None else self._started_at)
            if age > float(self.get_parameter("command_timeout").value):
                level = WARN
                stale = (f"command stream stale: last valid command {age:.1f} s ago" if self._last_command_at
                         is not None else f"no valid command received in {age:.1f} s")
                message = stale + ("; " + message if problems else "; holding the last command")
            values["command_age_s"] = f"{age:.3f}"
        values["mode"] = self.mode
        values["episode"] = self._episode
        self.diagnostics.publish_status("bihap_sim: sim_node", level, message, values)


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_sim sim_node``): exit 0 after SIGINT/SIGTERM, 2 for
    bad parameters, 1 for a crash."""
    return run_node(SimNode, "sim_node", args)


if __name__ == "__main__":
    sys.exit(main())
