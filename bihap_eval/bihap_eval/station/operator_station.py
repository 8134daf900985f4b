"""ROS 2 node ``operator_station``: the paper's game screen in a browser (thin shell over the station core).

Serves one page over HTTP + WebSocket (aiohttp, its own thread and event loop beside
the rclpy executor; :mod:`bihap_eval.station.server`), bound to ``host:port``
(127.0.0.1 by default; a non-loopback host needs ``allow_remote:=true`` and prints a
warning). Prints ``operator station: serving http://HOST:PORT/`` once it listens.

Subscribes (and pushes to every page at ``display_rate`` Hz):

* ``/bihap/task/goal``, ``/bihap/object/pose`` (geometry_msgs/PoseStamped): the red dot
  and the hand view;
* ``/bihap/game/score`` (bihap_msgs/GameScore): score, trial timer, scene;
* ``/bihap/feedback/state`` (FeedbackState), ``/bihap/feedback/command``
  (FeedbackCommand), ``/bihap/device/state`` (DeviceState): feedback state, torque and
  vibration gauges;
* ``/bihap/end_effect_target`` (PoseStamped): EF_t as the policy sees it.

Publishes what the controlling page sends (validated, range-checked, rate-limited:
:mod:`bihap_eval.station.core`):

* with no device bridge: ``/bihap/end_effect_target`` (PoseStamped, yaw about z,
  ``frame_id``), at once per input and re-sent at ``target_rate`` Hz (the policy wants
  a fresh target), as the bridge would;
* with a device bridge (another publisher on ``/bihap/end_effect_target``, or
  ``device_present:=true``): never EF_t; with ``hand_topic`` set (the emulated
  device's ``/bihap/operator/hand_yaw``, std_msgs/Float64) the page turns the emulated
  device, otherwise it only displays. The page says which (one source at a time).

Studies: subject, condition (feedback on/off), scene and trial count as parameters or
from the page; start / next / stop with a ``countdown``; each trial is recorded by the
project's recorder (:class:`bihap_eval.bags.recorder.RecorderNode`, run inside this
process) to ``<study_dir>/<subject>/<subject>_<scene>_fb-<condition>_t<k>_<date>/``
with its metadata in ``metadata.yaml`` ``custom_data`` (``bihap.station.trial``:
subject, condition, scene, trial, seed, game config, git revision; ``bihap.operators:
people``); ``./bihap experiment game --from-bags DIR`` analyses them. A trial starts
the game node's trial through its parameters (scene, seed, trial, trial_duration,
warmup: restarts it). Feedback off with a device: the bridge's ``torque_limit`` is set
to 1e-9 N*m (it must be > 0) and the feedback node's vibration amplitudes to 0 for the
trial (restored for on; the feedback node still computes, and the bag records, what it
would render); without a device it hides the page's feedback cues (gauges, gamepad rumble).

Bad page messages are dropped and counted (``/diagnostics`` and the page).

Parameters: :data:`bihap_eval.station.params.PARAMETERS` (all read-only), validated by the pure
:func:`bihap_eval.station.params.station_config`. ``main`` is
:func:`bihap_common.node_main.run_node`: bad parameters one line on stderr, exit 2; exit 1 when
the address cannot be bound; SIGINT/SIGTERM: exit 0 (a trial still being recorded is closed,
marked interrupted, in ``destroy_node``).
"""
from __future__ import annotations

import json
import queue
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from bihap_common.angles import yaw_from_quaternion, yaw_to_quaternion
from bihap_common.diagnostics import OK, WARN, DiagnosticsPublisher
from bihap_common.node_main import publish_unless_shutting_down, run_node
from bihap_common.params import declare_parameters
from bihap_eval.bags.recorder import RecorderNode
from bihap_eval.game.rules import GameConfig
from bihap_eval.graph.runner import git_revision
from bihap_eval.station import core
from bihap_eval.station.core import FINISHING, Action, ControlArbiter, LiveState, Rejected, Study, TokenBucket
from bihap_eval.station.params import DEFAULT_RECORD, PARAMETERS, is_loopback, station_config
from bihap_eval.station.server import StationServer
from bihap_msgs.msg import DeviceState, FeedbackCommand, FeedbackState, GameScore

__all__ = ["OperatorStation", "PARAMETERS", "DEFAULT_RECORD", "main"]

NODE_NAME = "operator_station"
#: the bridge's torque_limit for feedback off (N*m; it must be > 0): nothing a device can render
OFF_TORQUE_LIMIT = 1e-9
#: custom_data keys of a station trial's bag
META_TRIAL, META_OPERATORS = "bihap.station.trial", "bihap.operators"
_RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST)
_SCORE_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST)
_STREAM = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST)


class CannotServe(Exception):
    """The station's address cannot be bound (``main`` exits 1)."""


def static_files(folder: str) -> dict[str, tuple[bytes, str]]:
    """The page's files from ``folder`` ('' = the installed share/bihap_eval/station); ValueError
    naming a missing one (a bad ``static_dir``: exit 2)."""
    if not folder:
        folder = str(Path(get_package_share_directory("bihap_eval")) / "station")
    base = Path(folder)
    names = {"/": ("index.html", "text/html"), "/station.js": ("station.js", "text/javascript"),
             "/station.css": ("station.css", "text/css")}
    out = {}
    for route, (name, ctype) in names.items():
        try:
            out[route] = ((base / name).read_bytes(), ctype)
        except OSError as exc:
            raise ValueError(f"the page's {name} is missing in {base}: {exc}") from None
    return out


def _yaw(msg: PoseStamped) -> float:
    """Yaw (rad) of a pose's orientation; NaN when not finite or of zero norm."""
    q = msg.pose.orientation
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


class OperatorStation(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        v = declare_parameters(self, PARAMETERS)
        cfg = station_config(v)   # ValueError -> run_node: one line, exit 2
        self.values = v
        self.limits = cfg.limits
        self.files = static_files(v["static_dir"])
        self._lock = threading.RLock()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.live = LiveState(page_yaw=float(v["initial_yaw"]))
        self.arbiter = ControlArbiter()
        self._buckets: dict[str, TokenBucket] = {}
        self.pages: set[str] = set()
        self.counters: dict[str, int] = {r: 0 for r in core.REJECT_REASONS}
        self.stats = {"inputs": 0, "targets_published": 0, "hand_published": 0, "connections": 0,
                      "bad_host": 0, "bad_origin": 0, "too_many_clients": 0, "oversized_frames": 0,
                      "socket_errors": 0, "display_errors": 0, "handler_errors": 0}
        self.game_config = cfg.game
        self._game_params_known = False
        self.study = Study(cfg.study, self.game_config, countdown=float(v["countdown"]), seed_base=int(v["seed"]),
                           limits=self.limits, operators=v["operators"])
        self.study_dir = Path(v["study_dir"]).expanduser().resolve()
        self._device_seen = False
        self.source = core.input_source(bool(v["device_present"]), v["hand_topic"])
        self._recorder: Any = None
        self._recorder_closing: list[Any] = []
        self._finish_score_count = 0
        self._saved_feedback: dict[str, dict[str, Any]] = {}
        self.feedback_rendering = ""
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._git = ""

        self._target_pub = self.create_publisher(PoseStamped, core.TARGET_TOPIC, _RELIABLE)
        self._hand_pub = self.create_publisher(Float64, v["hand_topic"], 10) if v["hand_topic"] else None
        self.diagnostics = DiagnosticsPublisher(self, "bihap_eval")
        self.create_subscription(PoseStamped, core.POSE_TOPIC, self._on_pose, _STREAM)
        self.create_subscription(PoseStamped, core.GOAL_TOPIC, self._on_goal, _RELIABLE)
        self.create_subscription(PoseStamped, core.TARGET_TOPIC, self._on_target, _STREAM)
        self.create_subscription(GameScore, core.SCORE_TOPIC, self._on_score, _SCORE_QOS)
        self.create_subscription(FeedbackState, core.FEEDBACK_STATE_TOPIC, self._on_feedback_state, _STREAM)
        self.create_subscription(FeedbackCommand, core.FEEDBACK_COMMAND_TOPIC, self._on_feedback_command, _STREAM)
        self.create_subscription(DeviceState, core.DEVICE_STATE_TOPIC, self._on_device_state, _STREAM)
        self._wake = self.create_guard_condition(self._drain_commands)
        if v["target_rate"] > 0:
            self.create_timer(1.0 / v["target_rate"], self._republish, clock=self._steady)
        self.create_timer(0.1, self._study_tick, clock=self._steady)
        self.create_timer(0.5, self._check_sources, clock=self._steady)
        self.create_timer(1.0, self._diagnostics, clock=self._steady)
        self._srv_clients: dict[tuple[str, str], Any] = {}
        self._get_game_params = self._client(GetParameters, v["game_node"])
        for name in (v["game_node"], v["bridge_node"], v["feedback_node"]):   # discovered from now on
            self._client(SetParametersAtomically, name)
            self._client(GetParameters, name)
        self._game_query_pending = False
        self.server: Any = None

    # ------------------------------------------------------------------ server
    def start_server(self) -> str:
        """Bind and serve; the URL. OSError when the address cannot be bound."""

        v = self.values
        self.server = StationServer(self, self.files, host=v["host"], port=int(v["port"]),
                                    display_rate=float(v["display_rate"]), allow_any_host=not is_loopback(v["host"]),
                                    max_clients=int(v["max_clients"]))
        host, port = self.server.start()
        shown = f"[{host}]" if ":" in host else host
        url = f"http://{shown}:{port}/"
        if not is_loopback(host):
            self.get_logger().warning(f"serving on non-loopback {host}: anyone who can reach {url} can take "
                                      "control of the robot hand (allow_remote is set)")
        self.get_logger().info(f"operator station: serving {url} ({self.source}: {core.SOURCE_TEXT[self.source]})")
        return url

    def destroy_node(self) -> None:
        """Stop the server and close a trial still being recorded (:meth:`close`), then destroy."""
        self.close()
        super().destroy_node()

    def close(self) -> None:
        """Stop the server; close a trial still being recorded (marked interrupted). Idempotent."""
        if self.server is not None:
            self.server.stop()
        with self._lock:
            if self._recorder is not None:
                self._close_bag("interrupted")
            for rec in self._recorder_closing:
                rec.destroy_node()
            self._recorder_closing = []

    # ------------------------------------------------------------------ server -> node (server thread)
    def on_connect(self, client: str) -> list[dict]:
        with self._lock:
            self.pages.add(client)
            self.stats["connections"] += 1
            self._buckets[client] = TokenBucket(self.values["input_rate_limit"], self.values["input_burst"])
            return [self._config_message(client)]

    def on_disconnect(self, client: str) -> None:
        with self._lock:
            self.pages.discard(client)
            self._buckets.pop(client, None)
            self.arbiter.release(client)

    def count(self, what: str) -> None:
        with self._lock:
            self.stats[what] = self.stats.get(what, 0) + 1

    def control_view(self, client: str) -> dict:
        with self._lock:
            return {"controller": self.arbiter.controller, "you": self.arbiter.is_controller(client),
                    "source": self.source, "source_text": core.SOURCE_TEXT[self.source],
                    "pages": len(self.pages)}

    def snapshot(self) -> dict:
        with self._lock:
            counters = {"rejected": {k: n for k, n in self.counters.items() if n},
                        "rejected_total": sum(self.counters.values()), "inputs": self.stats["inputs"]}
            study = self.study.view(time.monotonic())
            study["game_ready"] = self._game_params_known   # the game node answered: trials can start
            return core.page_state(self.live, self.game_config, now=time.monotonic(), control={},
                                   study=study, counters=counters)

    def _config_message(self, client: str) -> dict:
        v = self.values
        return core.page_config(self.game_config, client=client, limits=self.limits,
                                display_rate=float(v["display_rate"]), input_rate=float(v["input_rate_limit"]),
                                source=self.source, torque_range=float(v["torque_range"]))

    def _reject(self, reason: str, detail: str) -> list[dict]:
        self.counters[reason] += 1
        return [{"type": "rejected", "reason": reason, "detail": detail[:200], "count": self.counters[reason]}]

    def on_message(self, client: str, data: str | bytes) -> list[dict]:
        """One page message: validated, then acted on; never raises."""
        try:
            return self._handle(client, data)
        except Exception as exc:  # noqa: BLE001 - a page must never take the node down
            with self._lock:
                self.stats["handler_errors"] += 1
            self.get_logger().error(f"page message handler failed: {exc!r}", throttle_duration_sec=5.0)
            return [{"type": "error", "detail": "internal error"}]

    def _handle(self, client: str, data: str | bytes) -> list[dict]:
        with self._lock:
            try:
                msg = core.parse_message(data, self.limits)
            except Rejected as rej:
                return self._reject(rej.reason, rej.detail)
            kind = msg["type"]
            if kind == "ping":
                return [{"type": "pong", "t": msg["t"]}]
            if kind == "claim":
                ok = self.arbiter.claim(client)
                return [{"type": "control", "granted": ok, **self.control_view(client)}]
            if kind == "release":
                self.arbiter.release(client)
                return [{"type": "control", "granted": False, **self.control_view(client)}]
            if not self.arbiter.is_controller(client):
                return self._reject("not_controller", f"{kind}: another page controls (claim first)")
            if kind == "input":
                if self.source == core.SOURCE_DEVICE:
                    return self._reject("input_disabled", "a device bridge is the EF_t source")
                if not self._buckets[client].allow():
                    return self._reject("rate_limited", f"over {self.values['input_rate_limit']:g} inputs/s")
                self.stats["inputs"] += 1
                self.live.page_yaw = msg["yaw"]
                self.live.page_seq = msg.get("seq", self.live.page_seq)
                source = self.source
            else:   # study
                if msg["action"] == "configure":
                    changes = {k: msg[k] for k in ("subject", "condition", "scene", "trials", "trial_duration")
                               if k in msg}
                    try:
                        self.study.configure(**changes)
                    except ValueError as exc:
                        return self._reject("study_refused", str(exc))
                    return [{"type": "study", "ok": True, "study": self.study.view(time.monotonic())}]
                if msg["action"] == "start" and not self._game_params_known:
                    return self._reject("study_refused", f"no game node /{self.values['game_node']} answered yet")
                self._commands.put(msg["action"])
                self._wake.trigger()
                return []
        # publish outside the lock (an input is the latency path)
        self._publish_input(msg["yaw"], source)
        return []

    # ------------------------------------------------------------------ publishing
    def _publish_input(self, yaw: float, source: str) -> None:
        if source == core.SOURCE_PAGE:
            msg = PoseStamped()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.header.frame_id = self.values["frame_id"]
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = yaw_to_quaternion(yaw)
            self._send(self._target_pub, msg)
            self.stats["targets_published"] += 1
        elif source == core.SOURCE_EMULATED_HAND and self._hand_pub is not None:
            self._send(self._hand_pub, Float64(data=float(yaw)))
            self.stats["hand_published"] += 1

    def _send(self, publisher: Any, msg: Any) -> None:
        publish_unless_shutting_down(self, publisher, msg)

    def _republish(self) -> None:
        with self._lock:
            yaw, source = self.live.page_yaw, self.source
        self._publish_input(yaw, source)

    def _check_sources(self) -> None:
        """A device bridge: another node publishing EF_t (the page then stops publishing it)."""
        others = [i for i in self.get_publishers_info_by_topic(core.TARGET_TOPIC)
                  if (i.node_name, i.node_namespace) != (self.get_name(), self.get_namespace())]
        present = bool(self.values["device_present"]) or bool(others)
        source = core.input_source(present, self.values["hand_topic"])
        with self._lock:
            changed = source != self.source
            self.source = source
        if changed:
            self.get_logger().info(f"input source: {source} ({core.SOURCE_TEXT[source]})")
        if not self._game_params_known and not self._game_query_pending and self._get_game_params.service_is_ready():
            self._query_game()

    # ------------------------------------------------------------------ subscriptions
    def _on_pose(self, msg: PoseStamped) -> None:
        y = _yaw(msg)
        with self._lock:
            self.live.object_yaw = y
            self.live.pose_count += 1
            self.live.t_pose = time.monotonic()

    def _on_goal(self, msg: PoseStamped) -> None:
        y = _yaw(msg)
        with self._lock:
            self.live.goal_yaw = y

    def _on_target(self, msg: PoseStamped) -> None:
        y = _yaw(msg)
        with self._lock:
            self.live.target_yaw = y

    def _on_score(self, msg: GameScore) -> None:
        with self._lock:
            self.live.score = {"fit_count": msg.fit_count, "targets_completed": msg.targets_completed,
                               "elapsed": msg.elapsed, "finished": msg.finished, "trial": msg.trial,
                               "scene": msg.scene, "region": msg.region, "error": msg.error}
            self.live.t_score = time.monotonic()
            was = self.study.phase
            self.study.on_score(int(msg.trial), bool(msg.finished), int(msg.fit_count),
                                int(msg.targets_completed), time.monotonic())
            if was != FINISHING and self.study.phase == FINISHING and self._recorder is not None:
                self._finish_score_count = self._recorder.writer.counts().get(core.SCORE_TOPIC, 0)

    def _on_feedback_state(self, msg: FeedbackState) -> None:
        with self._lock:
            self.live.feedback_state = {
                "state": int(msg.task_state.state), "error": msg.error, "error_rate": msg.error_rate,
                "workload": msg.workload, "theta_s": msg.theta_s, "theta_n": msg.theta_n, "torque": msg.torque,
                "vibration_amplitude": msg.vibration_amplitude, "inputs_valid": msg.inputs_valid}

    def _on_feedback_command(self, msg: FeedbackCommand) -> None:
        with self._lock:
            self.live.feedback_command = {"torque": msg.torque, "vibration_amplitude": msg.vibration_amplitude,
                                          "vibration_frequency": msg.vibration_frequency}

    def _on_device_state(self, msg: DeviceState) -> None:
        with self._lock:
            self.live.device_state = {"connected": msg.connected, "flywheel_speed": msg.flywheel_speed,
                                      "torque_command": msg.torque_command, "torque_estimate": msg.torque_estimate}

    # ------------------------------------------------------------------ the game node's config
    def _query_game(self) -> None:
        names = [f for f in GameConfig.__dataclass_fields__]
        req = GetParameters.Request(names=names)
        self._game_query_pending = True
        fut = self._get_game_params.call_async(req)

        def done(f: Any) -> None:
            self._game_query_pending = False
            try:
                res = f.result()
                got = {n: parameter_value_to_python(val) for n, val in zip(names, res.values)}
                base = GameConfig.from_mapping({k: x for k, x in got.items() if x is not None})
                cfg = base.replace(scene=self.values["scene"], trial_duration=float(self.values["trial_duration"]),
                                   warmup=float(self.values["warmup"]))
            except Exception as exc:  # noqa: BLE001 - keep the defaults, say why
                self.get_logger().warning(f"could not read the game's parameters: {exc}")
                return
            with self._lock:
                self.game_config = cfg
                self.study.game_base = cfg
                self._game_params_known = True
            self.get_logger().info(f"game config from /{self.values['game_node']}: theta_s={cfg.theta_s:g} "
                                   f"theta_n={cfg.theta_n:g} fit_tolerance={cfg.fit_tolerance:.5f} rad")

        fut.add_done_callback(done)

    # ------------------------------------------------------------------ the study (executor thread)
    def _drain_commands(self) -> None:
        while True:
            try:
                action = self._commands.get_nowait()
            except queue.Empty:
                return
            now = time.monotonic()
            with self._lock:
                try:
                    actions = getattr(self.study, action)(now)
                except ValueError as exc:
                    self.counters["study_refused"] += 1
                    self.study.message = f"{action} refused: {exc}"
                    continue
                self._run_actions(actions)

    def _study_tick(self) -> None:
        for rec in self._recorder_closing:
            rec.destroy_node()
        self._recorder_closing = []
        with self._lock:
            actions = self.study.tick(time.monotonic(), self._recorder_ready())
            if self.study.phase == FINISHING and self._recorder is not None:
                n = self._recorder.writer.counts().get(core.SCORE_TOPIC, 0)
                if n > self._finish_score_count or time.monotonic() - self.study.finish_seen_at > 3.0:
                    actions += self.study.on_bag_has_final()
            self._run_actions(actions)

    def _recorder_ready(self) -> bool:
        rec = self._recorder
        if rec is None:
            return False
        subs = getattr(rec, "_subs", {})
        return all(t in subs and subs[t].get_publisher_count() > 0 for t in (core.POSE_TOPIC, core.SCORE_TOPIC))

    def _run_actions(self, actions: list[Action]) -> None:
        for a in actions:
            if a.kind == "open_bag":
                self._open_bag(a.args["run"])
            elif a.kind == "close_bag":
                self._close_bag(a.args["outcome"])
            elif a.kind == "apply_condition":
                self._apply_condition(a.args["condition"])
            elif a.kind == "start_game":
                self._start_game(a.args["config"], a.args["seed"], a.args["game_trial"])

    def _git_revision(self) -> str:
        if not self._git:
            self._git = git_revision()
        return self._git

    def _open_bag(self, run: core.TrialRun) -> None:
        if self._recorder is not None:
            self._close_bag("interrupted")
        st = self.study.settings
        name = f"{st.subject}_{st.scene}_fb-{st.condition}_t{run.session_trial}_{time.strftime('%Y%m%d-%H%M%S')}"
        path = self.study_dir / st.subject / name
        n = 1
        while path.exists():
            n += 1
            path = self.study_dir / st.subject / f"{name}-{n}"
        path.parent.mkdir(parents=True, exist_ok=True)
        overrides = [Parameter("output", value=str(path)),
                     Parameter("topics", value=list(self.values["record_topics"])),
                     Parameter("poll_period", value=0.1),
                     Parameter("use_sim_time", value=bool(self.get_parameter("use_sim_time").value))]
        try:
            rec = RecorderNode(parameter_overrides=overrides, context=self.context, use_global_arguments=False,
                               cli_args=["--ros-args", "-r", f"__node:={NODE_NAME}_recorder"])
        except Exception as exc:  # noqa: BLE001 - the study says why, the node goes on
            self.study.stop(time.monotonic())
            self.study.message = f"cannot record the trial: {exc}"
            self.get_logger().error(self.study.message)
            return
        run.bag = str(path)
        rec.writer.set_custom_data(META_OPERATORS, self.study.operators)
        rec.writer.set_custom_data(META_TRIAL, json.dumps(self.study.metadata(run, self._git_revision())))
        self._recorder = rec
        self.executor.add_node(rec)
        self.get_logger().info(f"recording trial {run.session_trial} to {path}")

    def _close_bag(self, outcome: str) -> None:
        rec, self._recorder = self._recorder, None
        if rec is None:
            return
        run = self.study.current
        if run is not None:
            meta = self.study.metadata(run, self._git_revision())
            meta.update(outcome=outcome, fit_count=run.fit_count, targets_completed=run.targets_completed,
                        feedback_rendering=self.feedback_rendering or "page only (no device)")
            rec.writer.set_custom_data(META_TRIAL, json.dumps(meta))
        if self.executor is not None:
            self.executor.remove_node(rec)
        rec.close_bag()
        self._recorder_closing.append(rec)   # destroyed on the next tick (not inside this spin)
        self.get_logger().info(f"trial bag closed ({outcome}): {rec.output}")

    def _start_game(self, cfg: GameConfig, seed: int, game_trial: int) -> None:
        values = {"scene": cfg.scene, "seed": int(seed), "trial": int(game_trial),
                  "trial_duration": float(cfg.trial_duration), "warmup": float(cfg.warmup)}

        def done(ok: bool, why: str) -> None:
            if not ok:
                with self._lock:
                    if self.study.phase in ("running", "countdown"):
                        self._run_actions(self.study.stop(time.monotonic()))
                    self.study.message = f"the game refused the trial: {why}"
                self.get_logger().error(f"game refused the trial: {why}")

        self._set_remote(self.values["game_node"], values, done)

    def _apply_condition(self, condition: str) -> None:
        """Feedback off with a device: torque limit and vibration 0; on: the saved values back."""
        if self.source == core.SOURCE_PAGE:
            cues = "shown" if condition == "on" else "hidden"
            self.feedback_rendering = f"page only (no device): feedback cues {cues}"
            return
        targets = {self.values["bridge_node"]: ("torque_limit",),
                   self.values["feedback_node"]: ("failure_vibration_amplitude", "overshoot_vibration_amplitude")}
        off = {"torque_limit": OFF_TORQUE_LIMIT, "failure_vibration_amplitude": 0.0,
               "overshoot_vibration_amplitude": 0.0}
        self.feedback_rendering = f"device: feedback {condition} (pending)"
        for node_name, names in targets.items():
            saved = self._saved_feedback.get(node_name)
            if condition == "off":
                if saved is None:
                    self._get_remote(node_name, names,
                                     lambda vals, n=node_name, ns=names: self._save_then_zero(n, ns, vals))
                else:
                    self._set_remote(node_name, {k: off[k] for k in names}, self._rendering_done(node_name, "off"))
            elif saved is not None:
                self._set_remote(node_name, saved, self._rendering_done(node_name, "on"))
            else:
                self.feedback_rendering = "device: feedback on (node defaults)"

    def _save_then_zero(self, node_name: str, names: tuple[str, ...], vals: dict[str, Any] | None) -> None:
        if vals is None:
            self.feedback_rendering = f"device: feedback off NOT applied ({node_name} did not answer)"
            return
        self._saved_feedback[node_name] = vals
        off = {"torque_limit": OFF_TORQUE_LIMIT, "failure_vibration_amplitude": 0.0,
               "overshoot_vibration_amplitude": 0.0}
        self._set_remote(node_name, {k: off[k] for k in names}, self._rendering_done(node_name, "off"))

    def _rendering_done(self, node_name: str, condition: str) -> Any:
        def done(ok: bool, why: str) -> None:
            with self._lock:
                self.feedback_rendering = (f"device: feedback {condition} applied" if ok else
                                           f"device: feedback {condition} NOT applied on {node_name}: {why}")
        return done

    # ------------------------------------------------------------------ remote parameters (async)
    def _client(self, srv: Any, node_name: str) -> Any:
        """A kept service client (discovered once, reused for every trial)."""
        key = (srv.__name__, node_name)
        if key not in self._srv_clients:
            suffix = "set_parameters_atomically" if srv is SetParametersAtomically else "get_parameters"
            self._srv_clients[key] = self.create_client(srv, f"/{node_name}/{suffix}")
        return self._srv_clients[key]

    def _set_remote(self, node_name: str, values: dict[str, Any], done: Any) -> None:
        """All of ``values`` at once (one parameter event: the game restarts its trial once)."""
        client = self._client(SetParametersAtomically, node_name)
        if not client.service_is_ready():
            done(False, f"/{node_name}/set_parameters_atomically is not available")
            return
        req = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=x).to_parameter_msg() for k, x in values.items()])

        def finished(f: Any) -> None:
            try:
                res = f.result().result
                done(bool(res.successful), res.reason)
            except Exception as exc:  # noqa: BLE001
                done(False, str(exc))

        client.call_async(req).add_done_callback(finished)

    def _get_remote(self, node_name: str, names: tuple[str, ...], done: Any) -> None:
        client = self._client(GetParameters, node_name)
        if not client.service_is_ready():
            done(None)
            return

        def finished(f: Any) -> None:
            try:
                done({n: parameter_value_to_python(x) for n, x in zip(names, f.result().values)})
            except Exception:  # noqa: BLE001
                done(None)

        client.call_async(GetParameters.Request(names=list(names))).add_done_callback(finished)

    # ------------------------------------------------------------------ diagnostics
    def _diagnostics(self) -> None:
        with self._lock:
            rejected = sum(self.counters.values())
            level = WARN if rejected or self.stats["handler_errors"] else OK
            message = (f"{len(self.pages)} page(s), source {self.source}, study {self.study.phase}"
                       + (f", {rejected} page messages rejected" if rejected else ""))
            vals = {"pages": len(self.pages), "controller": self.arbiter.controller or "", "source": self.source,
                    "rejected_total": rejected, **{f"rejected_{k}": n for k, n in self.counters.items()},
                    **self.stats, "study_phase": self.study.phase, "bag": self.study.current.bag
                    if self.study.current else "", "feedback_rendering": self.feedback_rendering,
                    "display_ticks": self.server.ticks if self.server else 0,
                    "display_sent": self.server.sent if self.server else 0}
        self.diagnostics.publish_status(f"{self.get_name()}: operator station", level, message, vals)


def _serving_station() -> OperatorStation:
    """The node, serving (:class:`CannotServe` when the address cannot be bound)."""
    node = OperatorStation()
    try:
        node.start_server()
    except OSError as exc:
        node.get_logger().error(f"cannot serve on {node.values['host']}:{node.values['port']}: {exc}")
        node.destroy_node()
        raise CannotServe(str(exc)) from None
    return node


def main(args: list[str] | None = None) -> int:
    """Executable entry point (``ros2 run bihap_eval operator_station``): serve until SIGINT/SIGTERM
    (exit 0); exit 2 for bad parameters, 1 when the address cannot be bound or for a crash."""
    try:
        # (the web server's thread wakes the executor with a guard condition, which rclpy 7.1's
        # events executor does not support: "Guard conditions not supported")
        return run_node(_serving_station, NODE_NAME, args, executor="single")
    except CannotServe:
        return 1


if __name__ == "__main__":
    sys.exit(main())
