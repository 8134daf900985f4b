"""Experiment ``game`` over the ROS graph in lockstep (Table III), recorded to a bag.

**All numbers come from simulated operators (bihap_eval.simulated_operator.model), not from people.**

Graph (every node its own process, one set of processes for the whole experiment, one
bag; ``sim_node`` in lockstep drives ``/clock``, 0.04 s per step; every other node has
``use_sim_time``)::

    simulated_operator (clock:=lockstep: integrates up to each /clock tick)
        --/bihap/operator/hand_yaw--> device_emulator (clock:=lockstep: 1 kHz firmware +
        physics advanced with /clock; pty) ==wire protocol==> device_bridge
        --/bihap/device/end_effect_target (remapped)--> [conductor]
        --/bihap/end_effect_target (stamped = the observation's stamp)--> policy_node
        (wait_for_target) --/bihap/hand/command--> sim_node
        --/bihap/object/pose--> game (trigger:=pose), feedback_node, operator
    game --/bihap/task/goal--> feedback_node, operator;  --/bihap/game/score-->
    feedback_node --/bihap/feedback/command--> device_bridge --> emulator flywheel
        --> /bihap/device/torque_sensor --> operator (the torque on the hand)
    recorder: the topics of :data:`RECORDED` -> <out>/bags/game/

**The conductor** (this process's node) is the lockstep barrier. Under sim time the
bridge stamps EF_t with the sim clock minus a wall-clock age computed from a device
clock that runs at the lockstep's pace, not the wall's (lower-envelope offset, reset
past 1 s of disagreement), so its stamps can lag the sim time by up to ~1 s and cannot
tell which step an EF_t belongs to. The conductor therefore answers observation k
(stamp t_k) with the bridge's latest yaw, re-stamped t_k, only once the step is
complete: the emulator has advanced to t_k (the bridge delivered the EF_t sample on the
40 ms step's end: IMU 25 Hz, below), the game scored pose k (GameScore stamped t_k), the
feedback node published its command for t_k and the operator published its hand yaw
for the tick. Only then does the policy answer and the sim step, so the next /clock
tick starts with every node done with the last one. A part missing for
``barrier_timeout`` s (wall) releases the step anyway and is counted
(``barrier_misses``; ``barrier_missed_steps`` lists (episode, step, parts) of the first 200;
``ef_unreadable`` counts EF_t messages whose bytes were not a little-endian PoseStamped, dropped).
Until session 10 every trial's first step missed one EF_t sample: the operator is put back to
rest in one step, and the emulated IMU reported that jump as a rate beyond its range, a frame
the bridge rejects; the emulated IMU now saturates at its range as the chip does, and the quick
game went from 17 misses in 20 trials (2 s each) and 20.8 steps/s to none and 71.9 steps/s.
**One torque sample a step.** The operator stamps every torque sample with its clock, the tick
it arrives in, and uses the latest sample at or before its time, so of the rig sensor's 20
samples a step (500 Hz) it used only the last, the one on the step's end (firmware tick
40 (n+1)). The emulator here samples at 25 Hz (``torque_sensor_rate``, :data:`TORQUE_SENSOR_RATE`),
on exactly those ticks (the sensor's filter still runs every 1 ms; only its noise draws
differ): the bridge publishes, and the operator and the recorder take, 1 sample a step
instead of 20. On a 2-core machine (session 12) the quick game went from 63-64 to 75-92
steps/s (95 with 100 Hz), the full run from 81.5 to 82.3, and to 86.0 with the conductor below.
**One IMU sample a step** (session 13), for the same reason: the conductor answers observation k
with the bridge's *latest* yaw once the step is complete, so of the IMU's 8 samples a step (200 Hz)
only the last, on the step's end, ever reached the policy. The emulator here samples the IMU at
25 Hz (``imu_rate``, :data:`IMU_RATE`) on exactly those ticks: its fused quaternion is the hand's
orientation at the sample's tick plus noise whose law does not depend on the rate (the yaw walk
grows with the time between samples, the tilt noise and quantisation are per sample), and the
bridge's fused path keeps no state across samples. The barrier waits for 1 EF_t instead of 8;
the emulator, the bridge, the conductor and the recorder handle 7 frames or messages fewer a step.
Fewer feedback commands (session 13): the feedback node's keep-alive fired on every /clock tick
(the pose it waited for is on the same tick: a step exactly one period old), and a game goal that
repeats the one in force no longer steps the feedback node; both sent a command that changed
nothing, each to the bridge (a frame to the emulator), the recorder, the conductor and the
operator.
The conductor is its own node on rclpy's events executor (:class:`bihap_eval.graph.client.EventsNode`;
the classic executor rebuilt its wait set for each of its ~12 messages a step, ~6 ms of CPU a
step), its subscriptions carry no QoS-event handlers and EF_t arrives as bytes (only the stamp
and the orientation are read).
What the barrier does not fix: the feedback node steps on pose k with the goal in force before
it (the in-process loop uses the goal scored from pose k; the same value unless the goal moves)
and, when the goal moves, once more on goal k at the same stamp; since session 14 that second
step replaces the first (``FeedbackStrategy.update``: a repeated stamp replaces its step), so the
command for the step is the in-process one, but the bridge has already sent the first (until
session 13 its keep-alive timer also stepped on most ticks before pose k arrived, on pose k-1); the emulator
holds the operator's hand yaw for the whole 40 ms step (the in-process loop interleaves operator
and device every 1 ms); the torque samples of a step reach the operator stamped at the
tick they arrive in. Those are the graph's inherent 25 Hz couplings, and small races
between runs remain.

Between trials the conductor holds the last step, sets the game's parameters (scene,
seed, trial, trial_duration, warmup: restarts the trial), the operator's (subject,
seed, feedback_enabled) and calls ``/bihap/operator/reset`` (hand back to rest at yaw
0), then resets the sim (``/bihap/sim/reset``: seed, initial yaw 0). The game's first
pose after the restart is the reset observation's, so t0 of trial n is that stamp. The
device emulator, the bridge and the feedback node run on across trials (flywheel state
and the feedback strategy's filters carry over; the game's warm-up lets them settle).
Seeds as in the in-process version: trial i of every (subject, scene, feedback) cell
has game and sim seed ``seed + i`` and operator seed ``(seed + i) * 7919 + 1``.

**Fit counts from the bag**: per trial, the poses on ``/bihap/object/pose`` stamped
from the trial's t0 (its first ``/bihap/game/score``, which carries the trial index; it must be the
sim reset's observation, ``t0_is_reset_observation``) to its final score are replayed through a fresh
:class:`bihap_eval.game.rules.Game` with the trial's config and seed
(:func:`bihap_eval.game.rules.play`); its Eq. 10 count is the trial's fit count. Cross-checks,
also from the bag: the node's final ``/bihap/game/score`` fit count must equal it, and
the replayed goal of every step must equal the goal recorded on ``/bihap/task/goal``
with the step's stamp (``goal_max_abs_diff``).
"""
from __future__ import annotations

import json
import math
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bihap_common.angles import yaw_from_quaternion
from bihap_common.graph_match import reaches_wanted_reader
from bihap_common.qos import recorded_stream_qos
from bihap_common.serialized_stamped import StampedTailReader
from bihap_common.stamps import observation_key, stamp_to_ns
from bihap_eval.bags.storage import read_bag_decoded
from bihap_eval.experiments.cli import Options
from bihap_eval.experiments.tables import fill_yaw_pose
from bihap_eval.game.game import yaw_of
from bihap_eval.game.rules import GameConfig, play, wrap_angle
from bihap_eval.graph.client import EventsNode
from bihap_eval.graph.runner import Graph, GraphClient, NodeSpec, Progress, wait_on_condition
from bihap_eval.metrics import is_tipped
from bihap_sim.hand_sim import CONTROL_DT

#: Log lines of a step that waited out a timeout instead of its answer (each node throttles them
#: to one a second or two, so counts are lower bounds): the sim stepped without a command, the
#: policy answered without its step's EF_t
TIMEOUT_WARNINGS = {"sim_node": ("no command for step",), "policy_node": ("no target stamped at or after",)}

#: s (wall) the warm-up waits for the policy's answer before it sends the step's EF_t again
WARM_UP_REPUBLISH = 0.25

#: Hz, the emulated IMU's rate in this graph: one sample a lockstep step, on the step's end (see the
#: module docstring: the conductor uses no other)
IMU_RATE = 1.0 / CONTROL_DT
EF_PER_STEP = int(round(CONTROL_DT * IMU_RATE))   # EF_t samples the bridge sends per lockstep step
#: Hz, the emulated rig torque sensor's rate in this graph: one sample a lockstep step, on the step's
#: end (see the module docstring: the operator uses no other)
TORQUE_SENSOR_RATE = 1.0 / CONTROL_DT
DEVICE_TARGET_TOPIC = "/bihap/device/end_effect_target"
TARGET_TOPIC = "/bihap/end_effect_target"
POSE_TOPIC = "/bihap/object/pose"
GOAL_TOPIC = "/bihap/task/goal"
SCORE_TOPIC = "/bihap/game/score"
#: GameScore.trial of the warm-up before the first trial (trials are numbered from 0)
WARM_UP_TRIAL = 2**31 - 1
#: s: the warm-up trial's unscored lead-in, the game parameter's maximum: for the whole start-up
#: warm-up the goal holds at the start goal (the centre) and the simulated operator stays at rest.
#: With the game's default 2 s, a warm-up that lasted longer (the device's first data came only
#: after 115 steps in one clean run at 744064d) showed the operator its first target while the
#: cube, answered with yaw 0 until the device spoke, could not follow: the operator's hand wound
#: up to +1.5 rad, the bridge took its zero there, and every trial's reset to rest read as
#: EF_t = -1.5 rad (91 of 100 trials dropped the cube).
WARM_UP_HOLD_S = 3600.0
RECORDED = [POSE_TOPIC, GOAL_TOPIC, SCORE_TOPIC, TARGET_TOPIC, DEVICE_TARGET_TOPIC,
            "/bihap/feedback/command", "/bihap/device/torque_sensor", "/bihap/operator/hand_yaw", "/clock"]


@dataclass
class TrialPlan:
    """One trial as run: its condition and where it lies in the bag."""

    index: int
    scene: str
    subject: str
    feedback: bool
    rep: int
    seed: int
    episode: int = -1
    t0_ns: int = -1
    t_end_ns: int = -1
    node_fit_count: int = -1
    dropped: bool = False
    tipped: bool = False  #: tilted past metrics.TIP_TILT_RAD at some step without falling
    wall_s: float = 0.0
    steps: int = 0


@dataclass
class _Barrier:
    """What the conductor has seen since the last released step."""

    ef_count: int = 0
    ef_yaw: float | None = None
    ef_base: int = 0
    hand_count: int = 0
    hand_base: int = 0
    score_ns: int = -1
    score_trial: int = -1
    score_finished: bool = False
    score_fit: int = 0
    score_elapsed: float = math.nan
    score_count: int = 0
    feedback_ns: int = -1
    pending: tuple[int, int, int] | None = None     # (episode, step, stamp ns) waiting
    pending_since: float = 0.0
    misses: dict[str, int] = field(default_factory=lambda: {"ef": 0, "score": 0, "feedback": 0, "hand": 0})
    missed_steps: list[tuple[int, int, str]] = field(default_factory=list)  # (episode, step, parts) released incomplete
    part_at: dict[str, float] = field(default_factory=dict)  # part -> s after the pending observation
    part_ms: dict[str, list[float]] = field(default_factory=lambda: {
        "ef": [], "score": [], "feedback": [], "hand": [], "release_to_next_obs": []})
    released_at: float | None = None


class GameConductor:
    """The lockstep barrier and EF_t relay (see the module docstring); callbacks on its node's thread."""

    def __init__(self, barrier_timeout: float = 2.0) -> None:
        self._cond = threading.Condition()
        self.b = _Barrier()
        self.barrier_timeout = barrier_timeout
        self.hold = True                   # main thread: do not release (reconfiguring)
        self.episode: int | None = None    # release only observations of this episode (None: any)
        self.stop_trial: int | None = None  # hold when this trial's final score is in
        self.trial_done = threading.Event()
        # the held step's pose came after the trial's final one (that step was released by the
        # barrier timeout): the game has to have seen it before it is reconfigured, or that pose,
        # still in flight, would score as the next trial's first. The finished game answers every
        # later pose with its final score again: wait for one more score than this count.
        self.pose_after_final: int | None = None
        self.last_obs: tuple[int, int, int] = (-1, -1, -1)
        self.obs_count = 0
        self.released = 0
        self.dropped_episodes: set[int] = set()
        self.tipped_episodes: set[int] = set()
        self.step_wall: list[float] = []
        self._ef_reader = StampedTailReader(7)
        self._last_release: tuple[int, float, float] | None = None  # (stamp ns, yaw, monotonic s) of the last EF_t
        self.warm_up_republished = 0
        self.repeated_observations = 0  # copies of an observation already seen (the sim's start re-send)
        self.ef_unreadable = 0
        # its own node on rclpy's events executor (the conductor takes ~12 messages a step; the
        # classic executor rebuilds its wait set for each); the service calls between trials go
        # through the experiment's GraphClient
        self.events = EventsNode("bihap_game_conductor", self._build)

    def _build(self, node: Any) -> None:
        from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time
        from std_msgs.msg import Float64  # noqa: PLC0415 - lazy: rclpy-free at import time

        from bihap_msgs.msg import FeedbackCommand, GameScore, HandObservation  # noqa: PLC0415 - lazy: rclpy-free at import time

        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self._PoseStamped = PoseStamped
        self._node = node
        self.pub = node.create_publisher(PoseStamped, TARGET_TOPIC, recorded_stream_qos())
        # no QoS-event handlers on these subscriptions (the nodes' own endpoints still report
        # incompatible QoS), and EF_t (8 a step) arrives as bytes: only its stamp and
        # orientation are read (StampedTailReader)
        ev = SubscriptionEventCallbacks(use_default_callbacks=False)
        node.create_subscription(HandObservation, "/bihap/hand/observation", self._on_obs, qos, event_callbacks=ev)
        node.create_subscription(PoseStamped, DEVICE_TARGET_TOPIC, self._on_ef, qos, raw=True, event_callbacks=ev)
        node.create_subscription(GameScore, SCORE_TOPIC, self._on_score, qos, event_callbacks=ev)
        node.create_subscription(FeedbackCommand, "/bihap/feedback/command", self._on_feedback, qos,
                                 event_callbacks=ev)
        node.create_subscription(Float64, "/bihap/operator/hand_yaw", self._on_hand, qos, event_callbacks=ev)
        node.create_timer(0.05, self._on_timer)

    def target_reaches_policy(self) -> bool:
        """The EF_t this conductor publishes will reach the policy: the graph shows the policy
        node subscribing to it, and every subscription the graph shows is matched to the
        publisher. (An EF_t published before that is lost, and the policy waits its
        ``target_wait``, 10 s, for the warm-up's first step.)"""
        readers = [r.node_name for r in self._node.get_subscriptions_info_by_topic(TARGET_TOPIC)]
        return reaches_wanted_reader(readers, self.pub.get_subscription_count(), ["policy_node"])

    def close(self) -> None:
        """Stop the conductor's node."""
        self.events.close()

    # ------------------------------------------------------------ inputs
    def _on_obs(self, msg: Any) -> None:
        with self._cond:
            key = observation_key(msg)
            if key == self.last_obs:
                # the sim's re-send of an unanswered observation 0 (sim_node.START_RESEND): the
                # step is already pending or released; the policy answers the copy itself
                self.repeated_observations += 1
                return
            self.last_obs = key
            self.obs_count += 1
            if msg.object_dropped:
                self.dropped_episodes.add(int(msg.episode))
            elif is_tipped(*msg.object_orientation):
                self.tipped_episodes.add(int(msg.episode))
            self.b.pending = self.last_obs
            self.b.pending_since = now = time.monotonic()
            if self.b.released_at is not None:  # policy + sim: the release to this observation
                self.b.part_ms["release_to_next_obs"].append(1e3 * (now - self.b.released_at))
                self.b.released_at = None
            self.b.part_at = {}
            self._try_release()
            self._cond.notify_all()

    def _on_ef(self, data: bytes) -> None:
        try:
            _sec, _ns, (_x, _y, _z, qx, qy, qz, qw) = self._ef_reader.read(data)
        except ValueError:
            self.ef_unreadable += 1
            return
        y = yaw_from_quaternion(qx, qy, qz, qw)
        with self._cond:
            if math.isfinite(y):
                self.b.ef_yaw = y
            self.b.ef_count += 1
            self._try_release()

    def _on_score(self, msg: Any) -> None:
        with self._cond:
            b = self.b
            b.score_ns, b.score_trial = stamp_to_ns(msg.header.stamp), int(msg.trial)
            b.score_finished, b.score_fit, b.score_elapsed = bool(msg.finished), int(msg.fit_count), float(msg.elapsed)
            b.score_count += 1
            self._try_release()
            self._cond.notify_all()

    def _on_feedback(self, msg: Any) -> None:
        with self._cond:
            self.b.feedback_ns = max(self.b.feedback_ns, stamp_to_ns(msg.header.stamp))
            self._try_release()

    def _on_hand(self, _msg: Any) -> None:
        with self._cond:
            self.b.hand_count += 1
            self._try_release()

    def _on_timer(self) -> None:
        with self._cond:
            self._try_release(check_timeout=True)
            last = self._last_release
            if (self.episode is None and self.b.pending is None and last is not None
                    and time.monotonic() - last[2] > WARM_UP_REPUBLISH):
                # warm-up: the policy has not answered the last EF_t; the first one can be lost
                # (published the moment the publisher matched, before the policy's reader had
                # matched it back), and the policy would wait its target_wait (10 s) for it
                self._publish(last[0], last[1])
                self.warm_up_republished += 1

    # ------------------------------------------------------------ barrier
    def _missing(self, ns: int) -> list[str]:
        b = self.b
        out = []
        if (b.ef_count - b.ef_base < EF_PER_STEP or b.ef_yaw is None) and not self._before_device():
            out.append("ef")
        if b.score_ns < ns and not (b.score_finished and b.score_trial == self.stop_trial):
            out.append("score")
        if b.feedback_ns < ns:
            out.append("feedback")
        if b.hand_count - b.hand_base < 1:
            out.append("hand")
        return out

    def _before_device(self) -> bool:
        """The warm-up (any episode) before the device's first EF_t: the emulator's time starts
        at the first /clock tick, which therefore brings no sample, and the bridge may still be
        connecting. Such a step is answered with the device's rest yaw (0) at once: it waited for
        a sample that could not come (~60 s for the game graph's first step until session 14)."""
        return self.episode is None and self.b.ef_yaw is None

    def _try_release(self, check_timeout: bool = False) -> None:
        """Release the pending step when complete (or after the barrier timeout). Caller holds the lock."""
        b = self.b
        if b.pending is None:
            return
        episode, _step, ns = b.pending
        missing = self._missing(ns)
        now = time.monotonic()
        for part in ("ef", "score", "feedback", "hand"):
            if part not in missing and part not in b.part_at:
                b.part_at[part] = now - b.pending_since
        timed_out = check_timeout and time.monotonic() - b.pending_since > self.barrier_timeout
        if missing and not timed_out:
            return
        # the step is complete (or given up on): the current trial may be over
        if (self.stop_trial is not None and b.score_trial == self.stop_trial and b.score_finished
                and b.score_ns <= ns and not self.trial_done.is_set()):
            b.ef_base, b.hand_base = b.ef_count, b.hand_count
            self.pose_after_final = b.score_count if b.score_ns < ns else None
            self.trial_done.set()
            self.hold = True
            self._cond.notify_all()
            return
        if self.hold or (self.episode is not None and episode != self.episode):
            return
        if b.ef_yaw is None and not self._before_device():
            return
        for m in missing:
            b.misses[m] += 1
        if missing:
            b.missed_steps.append((episode, _step, "+".join(missing)))
        self._publish(ns, 0.0 if b.ef_yaw is None else b.ef_yaw)
        b.ef_base, b.hand_base = b.ef_count, b.hand_count
        b.pending = None
        self.released += 1
        self.step_wall.append(now)
        b.released_at = now
        for part, at in b.part_at.items():
            b.part_ms[part].append(1e3 * at)

    def _publish(self, stamp_ns: int, yaw: float) -> None:
        self._last_release = (stamp_ns, yaw, time.monotonic())
        self.pub.publish(fill_yaw_pose(self._PoseStamped(), stamp_ns, yaw, "bihap_device_origin"))

    def release_now(self) -> None:
        """Let the held step go (the main thread is done reconfiguring)."""
        with self._cond:
            self.hold = False
            self._try_release()

    def wait(self, pred: Callable[[], Any], timeout: float, what: str, graph: Graph | None = None,
             tick: Callable[[], None] | None = None) -> None:
        """Wait for ``pred()`` (under the lock), nodes watched, ``tick()`` every 0.5 s."""
        wait_on_condition(self._cond, pred, timeout, lambda: (
            f"{what} within {timeout:g} s (last observation {self.last_obs}, "
            f"score trial {self.b.score_trial} elapsed {self.b.score_elapsed:.2f})"), graph, tick)


# ------------------------------------------------------------------ graph
def bag_metadata(plans: list[TrialPlan], duration: float | None, warmup: float | None) -> dict[str, str]:
    """The bag's ``custom_data``: who played and every trial's plan, so that
    ``./bihap experiment game --from-bags`` can replay it (:mod:`bihap_eval.experiments.game.from_bags`)."""

    return {"bihap.operators": "simulated operators",
            "bihap.game.plans": json.dumps([{"index": p.index, "scene": p.scene, "subject": p.subject,
                                             "feedback": "on" if p.feedback else "off", "trial": p.rep,
                                             "seed": p.seed} for p in plans]),
            "bihap.game.config": json.dumps({"trial_duration": duration, "warmup": warmup})}


def graph_specs(work: Path, bag: Path, checkpoint: str, seed: int, metadata: dict[str, str] | None = None) -> list:
    """The experiment's nodes (recorder first, so it stops last); ``metadata`` goes into the bag."""
    link = work / "device.pty"
    return [
        NodeSpec("bihap_eval", "recorder", params={"output": str(bag), "poll_period": 0.1, "topics": RECORDED,
                                                   "metadata": json.dumps(metadata or {})}),
        NodeSpec("bihap_sim", "sim_node", params={
            "mode": "lockstep", "seed": int(seed), "lockstep_timeout": 30.0, "max_steps": 0,
            "wait_for_commander": True, "reset_on_drop": False, "initial_yaw": 0.0}),
        NodeSpec("bihap_device", "device_emulator", use_sim_time=True, params={
            "transport": "pty", "pty_link": str(link), "clock": "lockstep", "seed": int(seed),
            "torque_sensor_rate": TORQUE_SENSOR_RATE, "imu_rate": IMU_RATE}),
        NodeSpec("bihap_device", "device_bridge", use_sim_time=True,
                 params={"url": str(link), "link_timeout": 5.0, "command_timeout": 5.0},
                 remaps={TARGET_TOPIC: DEVICE_TARGET_TOPIC}),
        NodeSpec("bihap_policy", "policy_node", use_sim_time=True, params={
            "checkpoint": checkpoint, "wait_for_target": True, "target_wait": 10.0,
            "target_timeout": 0.5, "torch_threads": 1}),
        NodeSpec("bihap_feedback", "feedback_node", use_sim_time=True),
        NodeSpec("bihap_eval", "game", use_sim_time=True, params={
            "trigger": "pose", "seed": int(seed), "trial": WARM_UP_TRIAL, "warmup": WARM_UP_HOLD_S}),
        NodeSpec("bihap_eval", "simulated_operator", use_sim_time=True, params={
            "clock": "lockstep", "subject": "A", "seed": int(seed), "initial_yaw": 0.0}),
    ]


def _game_config(scene: str, duration: float | None, warmup: float | None) -> Any:
    kw: dict[str, Any] = {"scene": scene}
    if duration is not None:
        kw["trial_duration"] = float(duration)
    if warmup is not None:
        kw["warmup"] = float(warmup)
    return GameConfig(**kw)


def run_graph(opts: Options, plans: list[TrialPlan], duration: float | None, warmup: float | None,
              progress_label: str = "game") -> dict:
    """Start the graph, play every trial of ``plans`` (filled in), stop; run info."""
    from std_srvs.srv import Trigger  # noqa: PLC0415 - lazy: rclpy-free at import time

    from bihap_msgs.srv import ResetSim  # noqa: PLC0415 - lazy: rclpy-free at import time


    work = opts.out / "game"
    bag = opts.out / "bags" / "game"
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    base = int(plans[0].seed - plans[0].rep) if plans else 0
    info: dict[str, Any] = {"bag": str(bag)}
    t_start = time.monotonic()
    with Graph(work, verbose=not opts.quiet) as graph:
        cond: GameConductor | None = None
        client: GraphClient | None = None
        try:
            # the conductor before the nodes: the sim sends observation 0 once the subscriptions
            # the graph shows are matched, and one that appeared later missed it (the policy then
            # waited its target_wait, 10 s, for the warm-up's first EF_t)
            cond = GameConductor()
            graph.start_all(graph_specs(work.resolve(), bag, opts.checkpoint, base,
                                        bag_metadata(plans, duration, warmup)))
            client = GraphClient("bihap_game_experiment")
            rec = graph.get("recorder")
            cond.wait(lambda: cond.obs_count > 0, 180.0, "the sim published no observation", graph)
            for topic in (POSE_TOPIC, TARGET_TOPIC, "/clock"):
                rec.wait_for_output(rf"recording {topic} ", timeout=90.0)
            cond.wait(cond.target_reaches_policy, 60.0, "the policy's EF_t subscription did not match", graph)
            # warm-up: the loop runs (any episode) until the device's EF_t flows in full bursts
            cond.episode = None
            cond.release_now()
            cond.wait(lambda: cond.released >= 25 and cond.b.ef_count >= 4 * EF_PER_STEP, 120.0,
                      "the lockstep loop did not start (no EF_t from the device bridge?)", graph)
            with cond._cond:
                cond.hold = True
            # quiet: the held step is complete everywhere (its pose scored), so no pose of the
            # warm-up can reach the game after its restart and become the first trial's t0
            cond.wait(lambda: cond.b.pending is not None and not cond._missing(cond.b.pending[2]), 30.0,
                      "the warm-up's last step did not complete", graph)
            info["warm_up_misses"] = dict(cond.b.misses)
            info["warm_up_republished"] = cond.warm_up_republished
            info["repeated_observations"] = cond.repeated_observations
            cond.b.misses = {k: 0 for k in cond.b.misses}
            info["startup_s"] = round(time.monotonic() - t_start, 2)
            game_cfg0 = _game_config("discrete", duration, warmup)
            steps_per_trial = int(round((game_cfg0.trial_duration + game_cfg0.warmup) / CONTROL_DT)) + 1
            prog = Progress(progress_label, len(plans) * steps_per_trial, enabled=not opts.quiet)
            t_run = time.monotonic()
            released0 = cond.released
            for n, plan in enumerate(plans):
                t_trial = time.monotonic()
                if cond.pose_after_final is not None:
                    seen = cond.pose_after_final
                    cond.wait(lambda seen=seen: cond.b.score_count > seen, 30.0,
                              "the game did not answer the pose after its final one", graph)
                    info["poses_after_final"] = info.get("poses_after_final", 0) + 1
                    cond.pose_after_final = None
                # the graph is held at the last step: reconfigure the game and the operator
                cfg = _game_config(plan.scene, duration, warmup)
                client.set_parameters("game", {
                    "scene": cfg.scene, "seed": int(plan.seed), "trial": int(plan.index),
                    "trial_duration": float(cfg.trial_duration), "warmup": float(cfg.warmup)})
                client.set_parameters("simulated_operator", {
                    "subject": plan.subject, "seed": int(plan.seed) * 7919 + 1,
                    "feedback_enabled": bool(plan.feedback)})
                client.call(Trigger, "/bihap/operator/reset", Trigger.Request(), timeout=30.0)
                with cond._cond:
                    cond.trial_done.clear()
                    cond.stop_trial = plan.index
                    cond.episode = -2            # nothing released until the reset's episode is known
                with cond._cond:     # this step's EF_t burst and hand yaw count from here
                    cond.b.ef_base, cond.b.hand_base = cond.b.ef_count, cond.b.hand_count
                req = ResetSim.Request()
                req.seed, req.initial_yaw = int(plan.seed), 0.0
                resp = client.call(ResetSim, "/bihap/sim/reset", req, timeout=30.0)
                if not resp.success:
                    raise RuntimeError(f"sim reset refused: {resp.message}")
                plan.episode = int(resp.episode)
                with cond._cond:
                    cond.episode = plan.episode
                cond.wait(lambda plan=plan: cond.last_obs[0] == plan.episode, 30.0,
                          f"no observation of episode {plan.episode}", graph)
                plan.t0_ns = cond.last_obs[2] if cond.last_obs[1] == 0 else -1
                r0 = cond.released
                cond.release_now()

                def tick(n: int = n, plan: TrialPlan = plan, r0: int = r0) -> None:
                    b = cond.b
                    prog.update(n * steps_per_trial + (cond.released - r0),
                                f"{plan.scene} {plan.subject} feedback {'on' if plan.feedback else 'off'} "
                                f"rep {plan.rep + 1}: fit {b.score_fit if b.score_trial == plan.index else 0}")

                limit = max(120.0, steps_per_trial * 1.5)
                cond.wait(cond.trial_done.is_set, limit, f"trial {plan.index} did not finish", graph, tick)
                with cond._cond:
                    plan.t_end_ns = cond.b.score_ns
                    plan.node_fit_count = cond.b.score_fit
                    plan.steps = cond.released - r0 + 1
                plan.dropped = plan.episode in cond.dropped_episodes
                plan.tipped = plan.episode in cond.tipped_episodes and not plan.dropped
                plan.wall_s = round(time.monotonic() - t_trial, 2)
                tick()
            run_s = time.monotonic() - t_run
            prog.update(len(plans) * steps_per_trial, "done", force=True)
            info["run_s"] = round(run_s, 2)
            info["steps_released"] = cond.released - released0
            info["steps_per_s"] = round((cond.released - released0) / run_s, 2) if run_s > 0 else None
            info["barrier_misses"] = dict(cond.b.misses)
            info["ef_unreadable"] = cond.ef_unreadable
            info["barrier_missed_steps"] = [list(x) for x in cond.b.missed_steps[:200]]
            w = np.diff(np.asarray(cond.step_wall[released0:]))
            info["step_wall_ms_median"] = round(float(np.median(w)) * 1e3, 1) if w.size else None
            # where a step's wall time goes: each part's arrival after the step's observation
            # (ef: the step's EF_PER_STEP EF_t samples; score: the game; feedback: its command for the
            # step; hand: the operator), and policy + sim from the release to the next observation
            info["barrier_part_ms"] = {
                part: {"p50": round(float(np.percentile(v, 50)), 2), "p90": round(float(np.percentile(v, 90)), 2),
                       "n": len(v)} for part, v in cond.b.part_ms.items() if v}
        finally:
            if cond is not None:
                cond.close()
            if client is not None:
                client.close()
        info["exit_codes"] = graph.stop()
        info["timeout_warnings"] = {
            name: sum(graph.get(name).output().count(text) for text in texts)
            for name, texts in TIMEOUT_WARNINGS.items()}
    return info


# ------------------------------------------------------------------ analysis (bag only)
@dataclass
class GameTopics:
    """The game's topics of one bag, by header stamp (ns): what every trial is replayed from."""

    poses: dict[int, float]       #: object yaw per pose stamp
    goals: dict[int, float]       #: the first goal per stamp (the step's own goal)
    firsts: dict[int, int]        #: GameScore.trial -> its first score's stamp (the trial's t0)
    finals: dict[int, Any]        #: GameScore.trial -> its first finished score
    stamps: np.ndarray            #: the pose stamps, sorted


def read_game_topics(bag: Path) -> GameTopics:
    """Poses, goals and scores of a bag (any number of trials, told apart by GameScore.trial)."""

    poses: dict[int, float] = {}
    goals: dict[int, float] = {}
    finals: dict[int, Any] = {}
    firsts: dict[int, int] = {}
    for m in read_bag_decoded(bag, [POSE_TOPIC, GOAL_TOPIC, SCORE_TOPIC]):
        if m.topic == POSE_TOPIC:
            poses[stamp_to_ns(m.msg.header.stamp)] = yaw_of(m.msg.pose.orientation)
        elif m.topic == GOAL_TOPIC:
            # first per stamp: the step's own goal (a restart re-sends the new start goal with the
            # previous trial's last stamp; periodic re-sends repeat the same value)
            goals.setdefault(stamp_to_ns(m.msg.header.stamp), yaw_of(m.msg.pose.orientation))
        else:
            k, s = int(m.msg.trial), stamp_to_ns(m.msg.header.stamp)
            firsts[k] = min(firsts.get(k, s), s)
            if m.msg.finished and k not in finals:
                finals[k] = m.msg
    return GameTopics(poses, goals, firsts, finals, np.asarray(sorted(poses), dtype=np.int64))


#: how far a GameScore's stamp may lie from its pose's stamp (ns): float rounding of wall-clock times
STAMP_TOLERANCE_NS = 2_000


def replay_trial(topics: GameTopics, index: int, cfg: Any, seed: int) -> dict:
    """Trial ``index`` (GameScore.trial) replayed through a fresh game (``cfg``, ``seed``), and its cross-checks.

    The trial's steps are the poses stamped from its first score (t0) to its final one;
    their Eq. 10 count is the fit count. ``node_matches_bag``: the node's final score
    equals it; ``goal_max_abs_diff``: the replayed goal against the recorded one.
    """

    final = topics.finals.get(index)
    t0 = topics.firsts.get(index, -1)
    t1 = stamp_to_ns(final.header.stamp) if final is not None else -1
    st = topics.stamps
    # a score's stamp is the game's float step time rounded to ns: on wall-clock stamps (~1.8e9 s, a
    # double's step there is ~240 ns) it can miss its pose's stamp by that much (poses are 40 ms apart)
    tol = STAMP_TOLERANCE_NS
    sel = st[(st >= t0 - tol) & (st <= t1 + tol)] if t0 >= 0 and t1 >= 0 else st[:0]
    # step times exactly as the game node computes them (sec + nanosec * 1e-9), so the replay decides alike
    times = [int(s) // 1_000_000_000 + (int(s) % 1_000_000_000) * 1e-9 for s in sel]
    steps = play(cfg, seed, times, [topics.poses[int(s)] for s in sel])
    last = steps[-1] if steps else None
    scored = [s for s in steps if s.scoring]
    err = np.asarray([s.error for s in scored if math.isfinite(s.error)])
    diffs = [abs(wrap_angle(topics.goals[int(round(s.t * 1e9))] - s.next_goal)) for s in steps
             if int(round(s.t * 1e9)) in topics.goals]
    return {
        "t0_ns": t0, "t0_s": t0 * 1e-9,
        "fit_count": int(last.fit_count) if last is not None else 0,
        "targets_completed": int(last.targets_completed) if last is not None else 0,
        "scored_steps": len(scored), "finished": bool(last is not None and last.finished),
        "rmse_error": float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan,
        "node_fit_count": int(final.fit_count) if final is not None else None,
        "node_matches_bag": bool(final is not None and last is not None
                                 and int(final.fit_count) == int(last.fit_count)),
        "goal_steps_checked": len(diffs),
        "goal_max_abs_diff": float(max(diffs)) if diffs else None,
    }


def trials_from_bag(bag: Path, plans: list[TrialPlan], duration: float | None, warmup: float | None) -> list[dict]:
    """Per trial: the fit count replayed from the bag's poses, and the cross-checks."""
    topics = read_game_topics(bag)
    rows = []
    for p in plans:
        r = replay_trial(topics, p.index, _game_config(p.scene, duration, warmup), p.seed)
        t0 = r.pop("t0_ns")
        rows.append({
            "scene": p.scene, "subject": p.subject, "feedback": "on" if p.feedback else "off", "trial": p.rep,
            "seed": p.seed, "episode": p.episode, "t0_s": r.pop("t0_s"), "t0_is_reset_observation": t0 == p.t0_ns,
            "reset_observation_s": p.t0_ns * 1e-9 if p.t0_ns >= 0 else None,
            **r, "dropped": p.dropped, "tipped": p.tipped, "wall_s": p.wall_s,
            "source": "simulated operator, ROS graph in lockstep (MuJoCo hand + policy), from the bag",
        })
    return rows


def make_plans(subjects: str, scenes: tuple[str, ...], trials: int, seed: int) -> list[TrialPlan]:
    """Every (scene, subject, feedback, rep), in the in-process version's order."""
    plans = []
    for sc in scenes:
        for s in subjects:
            for fb in (True, False):
                for i in range(trials):
                    plans.append(TrialPlan(len(plans), sc, s, fb, i, seed + i))
    return plans


__all__ = ["EF_PER_STEP", "GameConductor", "GameTopics", "RECORDED", "TrialPlan", "trials_from_bag", "bag_metadata",
           "graph_specs", "make_plans", "read_game_topics", "replay_trial", "run_graph"]
