"""ROS 2 node ``game``: the telemanipulation game on topics (thin shell over :mod:`bihap_eval.game.rules`).

Topics:

* in  ``/bihap/object/pose`` (geometry_msgs/PoseStamped, reliable): the cube; its yaw
  is scored. With ``trigger:=pose`` (default) every message is one control step at
  its ``header.stamp`` (on wall time: the node clock when the stamp is zero), so a lockstep run
  (one pose per ``/clock`` step) is scored deterministically.
* out ``/bihap/task/goal`` (geometry_msgs/PoseStamped, reliable, volatile): the goal
  in force after each step (orientation = rotation by the goal yaw about z), stamped
  with the step's time; also re-sent every ``goal_republish_period`` s (steady clock)
  so late joiners and the feedback node always hold it.
* out ``/bihap/game/score`` (bihap_msgs/GameScore, reliable): one per step; the final
  one has ``finished = true``. ``elapsed`` is negative during the warm-up.
* out ``/diagnostics`` (1 Hz, steady clock).
* service ``/bihap/game/restart`` (std_srvs/Trigger): start the trial again.

With ``trigger:=timer`` the game steps on a timer of the node clock at ``rate`` Hz
with the latest pose (older than ``input_timeout``: a step without a point).

Parameters (see :data:`PARAMETERS`): every field of
:class:`bihap_eval.game.rules.GameConfig` plus ``trial``, ``seed``, ``trigger``, ``rate``,
``input_timeout``, ``goal_republish_period``, ``exit_on_finish``, ``frame_id``. A
change of a game parameter at run time is validated as a whole and restarts the
trial. Invalid parameters at start-up: exit code 2 with the reason. With
``exit_on_finish`` the node exits with code 0 once the final score is acknowledged
by its subscribers (at most 2 s), so an experiment runner can wait for it.
"""
from __future__ import annotations

import math
import sys
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from bihap_msgs.msg import GameScore
from bihap_eval.param_change import change_error, merged
from bihap_eval.param_error import exit_bad_parameters
from bihap_eval.game.rules import FIT_TOLERANCE_RAD, SCENES, Game, GameConfig, GameError, GameStep

NODE_NAME = "game"
GOAL_TOPIC = "/bihap/task/goal"
SCORE_TOPIC = "/bihap/game/score"
POSE_TOPIC = "/bihap/object/pose"
TRIGGERS = ("pose", "timer")

_RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
_POSE_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


class ConfigError(ValueError):
    """Invalid node parameters (the message says which and why)."""


def _double(desc: str, low: float, high: float) -> ParameterDescriptor:
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_DOUBLE,
                               floating_point_range=[FloatingPointRange(from_value=low, to_value=high,
                                                                        step=0.0)])


def _integer(desc: str, low: int, high: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_INTEGER,
                               integer_range=[IntegerRange(from_value=low, to_value=high, step=1)])


def _string(desc: str, choices: tuple[str, ...] | None = None, read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_STRING, read_only=read_only)
    if choices:
        d.additional_constraints = "one of: " + ", ".join(choices)
    return d


def _bool(desc: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=desc, type=ParameterType.PARAMETER_BOOL)


_D = GameConfig()
#: name -> (default, descriptor). Game fields first (their defaults are GameConfig's).
PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "scene": (_D.scene, _string("target schedule", SCENES)),
    "trial": (0, _integer("trial index (reported in GameScore.trial)", 0, 2**31 - 1)),
    "seed": (0, _integer("seed of the target schedule", 0, 2**31 - 1)),
    "trial_duration": (_D.trial_duration, _double("scored length of the trial (s)", 0.04, 86400.0)),
    "warmup": (_D.warmup, _double("unscored lead-in with the goal at the start goal (s)", 0.0, 3600.0)),
    "theta_s": (_D.theta_s, _double("WHITE region: |e| < theta_s (rad)", 1e-4, 1.0)),
    "theta_n": (_D.theta_n, _double("BLUE region: |e| < theta_n (rad)", 1e-4, 1.0)),
    "fit_tolerance": (FIT_TOLERANCE_RAD, _double("fit band of Eq. 10: a point when |e| <= this (rad; 1.6 deg)",
                                                 1e-4, 1.0)),
    "hold_time": (_D.hold_time, _double("hold within the fit band that completes a target (s)", 0.0, 600.0)),
    "center": (_D.center, _double("centre of the target schedule (rad)", -math.pi, math.pi)),
    "target_range": (_D.target_range, _double("discrete: targets within center +- this (rad)", 0.0,
                                              math.pi / 2)),
    "min_jump": (_D.min_jump, _double("discrete: smallest jump between targets (rad)", 0.0, math.pi)),
    "max_jump": (_D.max_jump, _double("discrete: largest jump between targets (rad)", 1e-4, math.pi)),
    "target_timeout": (_D.target_timeout, _double("discrete: next target after this long without completion "
                                                  "(s); 0 = never", 0.0, 86400.0)),
    "continuous_amplitude": (_D.continuous_amplitude, _double("continuous: bound of |target - center| (rad)",
                                                              0.0, math.pi / 2)),
    "continuous_frequency": (_D.continuous_frequency, _double("continuous: frequency of the slowest sine (Hz)",
                                                              0.0, 10.0)),
    "trigger": ("pose", _string("pose: one step per object pose (lockstep); timer: steps at 'rate'", TRIGGERS,
                                read_only=True)),
    "rate": (25.0, _double("trigger=timer: control rate on the node clock (Hz)", 0.1, 1000.0)),
    "input_timeout": (0.2, _double("trigger=timer: a pose older than this gives a step without a point (s)",
                                   0.001, 10.0)),
    "goal_republish_period": (0.5, _double("re-send the goal this often (s, steady clock); 0 = only per step",
                                           0.0, 60.0)),
    "exit_on_finish": (False, _bool("exit with code 0 once the trial is finished and the final score is acked")),
    "frame_id": ("world", _string("header.frame_id of the goal and score")),
}
#: Parameters this node declares (tests/launch_check.py reads this).
DECLARED_PARAMETERS: tuple[str, ...] = tuple(PARAMETERS)
#: Parameters whose change restarts the trial.
_GAME_KEYS = ("scene", "trial", "seed") + tuple(f for f in GameConfig.__dataclass_fields__)


def config_from(values: dict[str, Any]) -> GameConfig:
    """Validate the node's parameter values; the game part as a GameConfig."""
    try:
        cfg = GameConfig.from_mapping(values)
    except GameError as exc:
        raise ConfigError(str(exc)) from None
    if values["trigger"] not in TRIGGERS:
        raise ConfigError(f"trigger must be one of {TRIGGERS}, got {values['trigger']!r}")
    if not isinstance(values["frame_id"], str) or not values["frame_id"]:
        raise ConfigError("frame_id must be a non-empty string")
    return cfg


def yaw_of(q: Any) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion; NaN when not finite or of zero norm."""
    x, y, z, w = q.x, q.y, q.z, q.w
    if not all(math.isfinite(v) for v in (x, y, z, w)) or x * x + y * y + z * z + w * w < 1e-12:
        return math.nan
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _stamp_seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _to_stamp(t: float, msg_stamp: Any) -> None:
    ns = max(int(round(t * 1e9)), 0)
    msg_stamp.sec, msg_stamp.nanosec = divmod(ns, 1_000_000_000)


class GameNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self._config = config_from(self._values)   # ConfigError -> main exits 2
        self._game = self._new_game()
        self.done = Future()   #: completed once the trial is over and exit_on_finish is set
        self._latest_pose: tuple[float, float] | None = None   # (receipt time on the node clock, yaw)
        self.counters = {"poses": 0, "steps": 0, "dropped": 0, "invalid": 0, "restarts": 0,
                         "stale_after_restart": 0}
        self._restart_time = -math.inf  # node-clock time (s) of the last restart
        self._steps_at_diag = 0
        self._goal_pub = self.create_publisher(PoseStamped, GOAL_TOPIC, _RELIABLE)
        self._score_pub = self.create_publisher(GameScore, SCORE_TOPIC, _RELIABLE)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(PoseStamped, POSE_TOPIC, self._on_pose, _POSE_QOS)
        self.create_service(Trigger, "/bihap/game/restart", self._on_restart)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = None
        if self._values["trigger"] == "timer":
            self._timer = self.create_timer(1.0 / self._values["rate"], self._on_timer)
        self._republish_timer = None
        self._make_republish_timer()
        self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(f"game up: {self._describe()}")

    def _send(self, publisher: Any, msg: Any) -> None:
        """Publish, except while the context shuts down (a signal between a callback's start and end)."""
        try:
            publisher.publish(msg)
        except Exception:  # noqa: BLE001 - rclpy raises RCLError once the context is invalid
            if self.context.ok():
                raise

    # ------------------------------------------------------------ parameters
    def _describe(self) -> str:
        c = self._config
        return (f"scene={c.scene} trial={self._values['trial']} seed={self._values['seed']} "
                f"duration={c.trial_duration:g} s warmup={c.warmup:g} s trigger={self._values['trigger']}")

    def _new_game(self) -> Game:
        return Game(self._config, int(self._values["seed"]))

    def _make_republish_timer(self) -> None:
        if self._republish_timer is not None:
            self.destroy_timer(self._republish_timer)
            self._republish_timer = None
        period = float(self._values["goal_republish_period"])
        if period > 0.0:
            self._republish_timer = self.create_timer(period, self._republish_goal, clock=self._steady)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        reason = change_error(self._values, params, config_from)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        self._values = merged(self._values, params)
        self._config = config_from(self._values)
        if names & set(_GAME_KEYS):
            self._restart("parameters changed")
        if "rate" in names and self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = self.create_timer(1.0 / self._values["rate"], self._on_timer)
        if "goal_republish_period" in names:
            self._make_republish_timer()

    def _restart(self, why: str) -> None:
        # poses stamped up to now belong to the previous trial (one may still be in flight)
        self._restart_time = self._now()
        self._game = self._new_game()
        self.counters["restarts"] += 1
        self.get_logger().info(f"trial restarted ({why}): {self._describe()}")
        self._republish_goal()

    def _on_restart(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self._restart("service call")
        resp.success, resp.message = True, f"restarted: {self._describe()}"
        return resp

    # ------------------------------------------------------------ stepping
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_pose(self, msg: PoseStamped) -> None:
        self.counters["poses"] += 1
        yaw = yaw_of(msg.pose.orientation)
        now = self._now()
        self._latest_pose = (now, yaw)
        if self._values["trigger"] != "pose":
            return
        t = _stamp_seconds(msg.header.stamp)
        if t <= 0.0 and not self._use_sim_time():
            t = now   # an unstamped pose on wall time (on sim time, 0 is the first lockstep step)
        if 0.0 < t <= self._restart_time:
            self.counters["stale_after_restart"] += 1
            return
        self._update(t, yaw)

    def _use_sim_time(self) -> bool:
        try:
            return bool(self.get_parameter("use_sim_time").value)
        except ParameterException:
            return False

    def _on_timer(self) -> None:
        now = self._now()
        if now <= 0.0:
            return  # waiting for /clock
        yaw = math.nan
        if self._latest_pose is not None and now - self._latest_pose[0] <= self._values["input_timeout"]:
            yaw = self._latest_pose[1]
        self._update(now, yaw)

    def _update(self, t: float, yaw: float) -> None:
        if self._game.finished:
            last = self._game.last_step
            if last is not None:
                self._publish(last)   # the final score again, for late subscribers
            return
        step = self._game.update(t, yaw)
        if step is None:
            self.counters["dropped"] += 1
            self.get_logger().warning(f"dropped a sample at t={t:.3f} s (time not increasing)",
                                      throttle_duration_sec=2.0)
            return
        self.counters["steps"] += 1
        if not step.valid:
            self.counters["invalid"] += 1
        self._publish(step)
        if step.finished:
            self.get_logger().info(
                f"trial finished: scene={self._config.scene} trial={self._values['trial']} "
                f"fit_count={step.fit_count} targets_completed={step.targets_completed}")
            if self._values["exit_on_finish"]:
                timeout = Duration(seconds=2.0)
                self._score_pub.wait_for_all_acked(timeout)
                self._goal_pub.wait_for_all_acked(timeout)
                if not self.done.done():
                    self.done.set_result(step.fit_count)

    def _publish(self, step: GameStep) -> None:
        self._publish_goal(step.next_goal, step.t)
        msg = GameScore()
        _to_stamp(step.t, msg.header.stamp)
        msg.header.frame_id = self._values["frame_id"]
        msg.scene = self._config.scene
        msg.trial = int(self._values["trial"])
        msg.region = int(step.region)
        msg.error = float(step.error)
        msg.fit_count = int(step.fit_count)
        msg.targets_completed = int(step.targets_completed)
        msg.elapsed = float(step.elapsed)
        msg.finished = bool(step.finished)
        self._send(self._score_pub, msg)

    def _publish_goal(self, yaw: float, t: float) -> None:
        msg = PoseStamped()
        _to_stamp(t, msg.header.stamp)
        msg.header.frame_id = self._values["frame_id"]
        msg.pose.orientation.z = math.sin(yaw / 2.0)
        msg.pose.orientation.w = math.cos(yaw / 2.0)
        self._send(self._goal_pub, msg)

    def _republish_goal(self) -> None:
        last = self._game.last_step
        self._publish_goal(self._game.goal, last.t if last is not None else max(self._now(), 0.0))

    # ------------------------------------------------------------ diagnostics
    def _diagnostics(self) -> None:
        c = dict(self.counters)
        g = self._game
        last = g.last_step
        st = DiagnosticStatus(name=f"{self.get_name()}: telemanipulation game", hardware_id="bihap_eval")
        new_steps = c["steps"] - self._steps_at_diag
        self._steps_at_diag = c["steps"]
        if g.finished:
            st.level = DiagnosticStatus.OK
            st.message = f"trial finished: fit count {g.fit_count}, {g.targets_completed} targets"
        elif new_steps == 0:
            st.level = DiagnosticStatus.WARN
            st.message = f"waiting for {POSE_TOPIC}" if self._values["trigger"] == "pose" else \
                "no steps (waiting for /clock?)"
        elif c["invalid"] or c["dropped"]:
            st.level = DiagnosticStatus.WARN
            st.message = f"{c['invalid']} steps without a valid pose, {c['dropped']} samples dropped"
        else:
            st.level = DiagnosticStatus.OK
            st.message = f"playing: fit count {g.fit_count}, {g.targets_completed} targets"
        st.values = [KeyValue(key=k, value=str(v)) for k, v in c.items()]
        st.values += [
            KeyValue(key="scene", value=self._config.scene),
            KeyValue(key="trial", value=str(self._values["trial"])),
            KeyValue(key="seed", value=str(self._values["seed"])),
            KeyValue(key="elapsed", value=f"{last.elapsed:.2f}" if last else "nan"),
            KeyValue(key="fit_count", value=str(g.fit_count)),
            KeyValue(key="targets_completed", value=str(g.targets_completed)),
            KeyValue(key="finished", value=str(g.finished)),
            KeyValue(key="goal", value=f"{g.goal:.4f}"),
        ]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self._send(self._diag_pub, arr)


def main(args: list[str] | None = None) -> int:
    """Run until SIGINT / shutdown (exit 0), or until the trial ends with ``exit_on_finish`` (exit 0).

    Exit code 2 for invalid parameters at start-up.
    """
    rclpy.init(args=args)
    node: GameNode | None = None
    try:
        try:
            node = GameNode()
        except (ConfigError, ParameterException) as exc:
            return exit_bad_parameters(NODE_NAME, exc)
        rclpy.spin_until_future_complete(node, node.done)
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
