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

Parameters: :data:`bihap_eval.game.params.PARAMETERS` (every field of
:class:`bihap_eval.game.rules.GameConfig` plus ``trial``, ``seed``, ``trigger``, ``rate``,
``input_timeout``, ``goal_republish_period``, ``exit_on_finish``, ``frame_id``). A
change of a game parameter at run time is validated as a whole
(:func:`bihap_eval.game.params.game_node_config`) and restarts the trial. Bad parameters at
start-up: one line on stderr, exit 2; SIGINT/SIGTERM: exit 0 (bihap_common.node_main.run_node).
With ``exit_on_finish`` the node shuts its context down once the final score is acknowledged
by its subscribers (at most 2 s): exit 0, so an experiment runner can wait for it.
"""
from __future__ import annotations

import math
import sys
from typing import Any

from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from bihap_common.angles import yaw_from_quaternion, yaw_to_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import publish_unless_shutting_down, run_node
from bihap_common.param_change import change_error, merged
from bihap_common.params import declare_parameters
from bihap_common.qos import recorded_stream_qos
from bihap_common.stamps import stamp_to_seconds
from bihap_eval.game.params import GAME_KEYS, PARAMETERS, TRIGGERS, game_node_config
from bihap_eval.game.rules import Game, GameStep
from bihap_msgs.msg import GameScore

__all__ = ["GameNode", "PARAMETERS", "TRIGGERS", "main", "yaw_of"]

NODE_NAME = "game"
GOAL_TOPIC = "/bihap/task/goal"
SCORE_TOPIC = "/bihap/game/score"
POSE_TOPIC = "/bihap/object/pose"

_RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
_POSE_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


def yaw_of(q: Any) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion (:func:`bihap_common.angles.yaw_from_quaternion`);
    NaN when not finite or of zero norm."""
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def _to_stamp(t: float, msg_stamp: Any) -> None:
    ns = max(int(round(t * 1e9)), 0)
    msg_stamp.sec, msg_stamp.nanosec = divmod(ns, 1_000_000_000)


class GameNode(Node):
    """See the module docstring."""

    SIM_TIME_PACED = True  # its rate timer on sim time: the classic executor (bihap_common.node_main)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        # trigger:=pose (read-only) steps on pose messages, no sim-time timer: the events executor then
        self.SIM_TIME_PACED = self._values["trigger"] == "timer"
        self._config = game_node_config(self._values).game   # ValueError -> run_node: one line, exit 2
        self._game = self._new_game()
        self._latest_pose: tuple[float, float] | None = None   # (receipt time on the node clock, yaw)
        self.counters = {"poses": 0, "steps": 0, "dropped": 0, "invalid": 0, "restarts": 0,
                         "stale_after_restart": 0}
        self._restart_time = -math.inf  # node-clock time (s) of the last restart
        self._steps_at_diag = 0
        self._goal_pub = self.create_publisher(PoseStamped, GOAL_TOPIC, recorded_stream_qos())
        self._score_pub = self.create_publisher(GameScore, SCORE_TOPIC, recorded_stream_qos())
        self.diagnostics = DiagnosticsPublisher(self, "bihap_eval")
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
        publish_unless_shutting_down(self, publisher, msg)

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
        reason = change_error(self._values, params, game_node_config)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _apply(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        self._values = merged(self._values, params)
        self._config = game_node_config(self._values).game
        if names & GAME_KEYS:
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
        t = stamp_to_seconds(msg.header.stamp)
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
                self.get_logger().info("exit_on_finish: stopping")
                self.context.try_shutdown()   # run_node: the spin ends, the node goes, exit 0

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
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = yaw_to_quaternion(yaw)
        self._send(self._goal_pub, msg)

    def _republish_goal(self) -> None:
        last = self._game.last_step
        self._publish_goal(self._game.goal, last.t if last is not None else max(self._now(), 0.0))

    # ------------------------------------------------------------ diagnostics
    def _diagnostics(self) -> None:
        c = dict(self.counters)
        g = self._game
        last = g.last_step
        new_steps = c["steps"] - self._steps_at_diag
        self._steps_at_diag = c["steps"]
        if g.finished:
            level, message = OK, f"trial finished: fit count {g.fit_count}, {g.targets_completed} targets"
        elif new_steps == 0:
            level = WARN
            message = f"waiting for {POSE_TOPIC}" if self._values["trigger"] == "pose" else \
                "no steps (waiting for /clock?)"
        elif c["invalid"] or c["dropped"]:
            level, message = WARN, f"{c['invalid']} steps without a valid pose, {c['dropped']} samples dropped"
        else:
            level, message = OK, f"playing: fit count {g.fit_count}, {g.targets_completed} targets"
        values: dict[str, object] = dict(c)
        values.update({
            "scene": self._config.scene, "trial": self._values["trial"], "seed": self._values["seed"],
            "elapsed": f"{last.elapsed:.2f}" if last else "nan", "fit_count": g.fit_count,
            "targets_completed": g.targets_completed, "finished": g.finished, "goal": f"{g.goal:.4f}"})
        if self.context.ok():   # not while the context shuts down (exit_on_finish)
            self.diagnostics.publish_status(f"{self.get_name()}: telemanipulation game", level, message, values)


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_eval game``): exit 0 after SIGINT/SIGTERM or after the
    trial with ``exit_on_finish``, 2 for bad parameters, 1 for a crash."""
    return run_node(GameNode, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
