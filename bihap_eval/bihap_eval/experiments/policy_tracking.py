"""Experiment ``policy-tracking``: the paper's Tables I and II over the ROS graph, in lockstep.

Graph (one set of processes for the whole experiment, one bag, one sim reset per test)::

    reference_generator (use_sim_time) --/bihap/experiment/reference--> [conductor]
        --/bihap/end_effect_target--> policy_node (wait_for_target) --/bihap/hand/command-->
    sim_node (lockstep, publishes /clock) --/bihap/hand/observation, /bihap/object/pose--> ...
    recorder: every /bihap/** topic and /clock -> <out>/bags/policy_tracking/

The *conductor* is this process's node. It relays the generator's EF_t to
``/bihap/end_effect_target`` only inside the current test's window of sim time, and
between tests it resets the sim (``/bihap/sim/reset``: seed, initial yaw = centre) and
re-configures the generator (waveform, A, ω, offset = centre, time_origin = the reset's
sim time) through its parameter service. While no target is relayed the lockstep graph
waits (the policy holds its observation, ``target_wait``), so every test starts from the
same state and the run is deterministic for a seed. The generator cannot publish at the
reset instant itself (its clock does not advance there), so the conductor publishes the
test's first targets θ(0) .. θ(LEAD_STEPS) with the same formula
(:func:`bihap_eval.reference.waveforms.reference_yaw`); from then on the generator publishes each
step's target one step ahead of the clock (:data:`LEAD_STEPS`). Before the first test the
conductor answers observations itself until it has seen the policy take its targets
(:meth:`Conductor.warm_up`); a test in which a step's target was not relayed (the sim stepped
without it) is run again from its reset (``repeated_tests`` in the result).

Test j of row i: seed = base + 1000 i + j, centre c ~ U(-π, π) from that seed (the same
convention as the in-process :func:`run_tracking_test`), goal θ(k) = c + A sin(ω k)
(sine) or c + A sgn(sin(ω k)) (square), k the control step (time base: ω per control
step, Δt = 0.04 s), ``steps`` steps.

Metrics are computed from the bag only: object yaw from ``/bihap/hand/observation``
(``object_yaw``, with ``episode`` and ``step`` to cut the tests apart) against the goal
yaw on ``/bihap/end_effect_target`` with the same header stamp (the target the policy
answered that observation with); t = k · 0.04 s. RMSE, latency, overshoot and rise time
as in :func:`row_metrics`, averaged over the tests of a row.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import shutil
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bihap_common.qos import recorded_stream_qos
from bihap_common.stamps import stamp_to_ns
from bihap_eval import metrics, paper
from bihap_eval.bags.signals import extract_signals
from bihap_eval.bags.storage import read_bag_decoded
from bihap_eval.experiments.cli import Options
from bihap_eval.experiments.tables import fill_yaw_pose, fmt_cell, with_interval
from bihap_eval.graph.runner import Graph, GraphClient, GraphError, NodeSpec, Progress, wait_on_condition
from bihap_eval.reference.waveforms import ReferenceConfig, reference_yaw
from bihap_policy.seeds import REPORT_BASE
from bihap_sim.goals import GoalSchedule
from bihap_sim.hand_sim import CONTROL_DT

NAME = "policy-tracking"
RAW_TOPIC = "/bihap/experiment/reference"
LEAD_STEPS = 1
"""Steps the generator publishes each target ahead of the clock (``lead_periods``). With 1, a
step's target travels generator -> conductor -> policy while the simulator computes the step
before (two hops off the critical path): the quick run 235 -> 321 steps/s at 1097b17, tables
equal. It was 0 for a while: with 1, a fresh-clone suite run at 41d5238 had the 1-test graph
answered with wrong goals (RMSE 0.45 against the in-process 0.042); the same happened with 0
(0.0439 against 0.0419, session 10), and its cause was the policy's not waiting for targets
while it had not yet discovered the conductor's publisher (fixed in 1097b17; 15 of 15 1-test
runs equal to the in-process test with 1 after it)."""
TARGET_TOPIC = "/bihap/end_effect_target"
DT_NS = int(round(CONTROL_DT * 1e9))
"""One control step in integer nanoseconds (stamps are matched exactly)."""
FULL = {"tests": 20, "steps": 250}
QUICK = {"tests": 2, "steps": 250}
DEFAULT_SEED = 2_000_000


def paper_rows() -> list[dict]:
    """Table I/II conditions and the paper's numbers (:data:`bihap_eval.paper.POLICY_TRACKING_ROWS`)."""
    return [dict(r) for r in paper.POLICY_TRACKING_ROWS]


def test_seed(base: int, row: int, test: int) -> int:
    """Seed of test ``test`` of row ``row``."""
    return base + 1000 * row + test


def test_centre(seed: int) -> float:
    """Centre yaw c (rad) of a test, drawn from its seed (as :func:`run_tracking_test` does)."""
    return float(np.random.default_rng(seed).uniform(-np.pi, np.pi))


@dataclass
class TrackingTestPlan:
    """One test as run: where it lies in the bag."""

    row: int
    index: int
    seed: int
    centre: float
    episode: int = -1
    t0_ns: int = -1


TARGET_WAIT_S = 10.0
"""The policy's ``target_wait`` (s, wall clock) in this graph: how long it holds an observation
whose target has not come before it answers with an older one."""
PROMPT_S = 2.0
"""An observation that follows the one before it within this (s, wall clock, well under
:data:`TARGET_WAIT_S`) was answered with a target, not after the policy's wait ran out."""


@dataclass
class _ObsState:
    episode: int = -1
    step: int = -1
    stamp_ns: int = -1
    count: int = 0
    at: float = 0.0  # monotonic arrival time (s)


class Conductor:
    """Relays EF_t inside the current test window; resets and re-configures between tests."""

    def __init__(self, client: GraphClient) -> None:
        from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 - lazy: rclpy-free at import time
        from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415 - lazy: rclpy-free at import time

        from bihap_msgs.msg import HandObservation  # noqa: PLC0415 - lazy: rclpy-free at import time

        self.client = client
        node = client.node
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self._PoseStamped = PoseStamped
        self.pub = node.create_publisher(PoseStamped, TARGET_TOPIC, recorded_stream_qos())
        node.create_subscription(PoseStamped, RAW_TOPIC, self._on_reference, qos)
        node.create_subscription(HandObservation, "/bihap/hand/observation", self._on_obs, qos)
        self._cond = threading.Condition()
        self.obs = _ObsState()
        self.episode_start: dict[int, int] = {}  # episode -> stamp (ns) of its step-0 observation
        self.window: tuple[int, int] | None = None  # (lo exclusive, hi inclusive) ns
        self.relayed = 0
        self.relayed_stamps: set[int] = set()  # of the current test window
        self.dropped_outside = 0
        self.repeated_tests = 0

    def _on_reference(self, msg: Any) -> None:
        s = stamp_to_ns(msg.header.stamp)
        with self._cond:
            w = self.window
            ok = w is not None and w[0] < s <= w[1]
        if ok:
            self.pub.publish(msg)
            self.relayed += 1
            self.relayed_stamps.add(s)
        else:
            self.dropped_outside += 1

    def _on_obs(self, msg: Any) -> None:
        with self._cond:
            self.obs = _ObsState(int(msg.episode), int(msg.step), stamp_to_ns(msg.header.stamp),
                                 self.obs.count + 1, time.monotonic())
            if self.obs.step == 0:
                # kept, not only the latest state: a waiter woken late must still find the reset
                self.episode_start.setdefault(self.obs.episode, self.obs.stamp_ns)
            self._cond.notify_all()

    def wait_obs(self, pred: Callable[[_ObsState], Any], timeout: float, what: str, graph: Graph | None = None,
                 tick: Callable[[], None] | None = None) -> _ObsState:
        """Wait for an observation state satisfying ``pred`` (nodes watched, ``tick()`` every 0.5 s)."""
        wait_on_condition(self._cond, lambda: pred(self.obs), timeout, lambda: (
            f"{what} within {timeout:g} s (last observation: episode {self.obs.episode}, step {self.obs.step})"),
            graph, tick)
        with self._cond:
            return self.obs

    def publish_target(self, stamp_ns: int, yaw: float) -> None:
        """Publish one EF_t (pure yaw) stamped ``stamp_ns``."""
        self.pub.publish(fill_yaw_pose(self._PoseStamped(), stamp_ns, yaw, "world"))

    def warm_up(self, graph: Graph, timeout: float = 60.0) -> int:
        """Step the graph past sim time 0 until the generator publishes on sim time and the policy
        is seen to take the conductor's targets.

        The conductor answers each observation with a target (yaw 0) stamped like it, so the
        lockstep loop advances. It stops once (a) two generator messages with non-zero stamps
        have arrived (its sim-time timer runs) and (b) an observation followed the conductor's
        last answered one within :data:`PROMPT_S`: a policy on ``wait_for_target`` answers an
        observation before its ``target_wait`` (:data:`TARGET_WAIT_S`) runs out only with a
        target stamped at or after it, and with the relay window closed only the conductor
        publishes those. (The policy's subscription matches the conductor's publisher some time
        after the conductor sees it matched; a target sent before is lost, and is sent again
        after 1 s.) The sim has then also stepped past the last answered observation, which the
        first reset needs: a reset observation stamped at or before that answer would find it
        waiting in the policy and be answered with yaw 0 instead of the test's θ(0). Returns the
        answers published.
        """

        deadline = time.monotonic() + timeout
        # sim, policy and recorder must have matched the EF_t publisher (else targets are lost)
        graph.wait_until(lambda: self.pub.get_subscription_count() >= 3, timeout,
                         "the EF_t relay did not match sim, policy and recorder")
        mine: _ObsState | None = None  # the observation last answered
        last_pub = 0.0
        seen0 = self.dropped_outside + self.relayed
        answers = 0
        while True:
            with self._cond:
                st = self.obs
            generator_runs = self.dropped_outside + self.relayed - seen0 >= 2
            stepped = mine is not None and st.stamp_ns > mine.stamp_ns
            if stepped and generator_runs and st.at - mine.at < PROMPT_S:
                return answers  # answered with the conductor's target: the policy takes them
            if time.monotonic() > deadline:
                raise GraphError(f"warm-up did not finish within {timeout:g} s: " + (
                    "the reference_generator published nothing on sim time" if not generator_runs else
                    f"no observation followed the conductor's answer within {PROMPT_S:g} s (does the "
                    "policy receive its targets?)"))
            if st.count and (mine is None or stepped or time.monotonic() - last_pub > 1.0):
                mine, last_pub = st, time.monotonic()  # (re-)answer this observation
                self.publish_target(st.stamp_ns, 0.0)
                answers += 1
            try:
                self.wait_obs(lambda o, c=st.count: o.count > c, 1.0, "no observation during warm-up", graph)
            except GraphError:
                continue

    def _reset(self, plan: TrackingTestPlan, graph: Graph, attempts: int = 3) -> tuple[int, int]:
        """Reset the sim to the test's seed and centre; (episode, stamp ns of its step-0 observation).

        The reset observation is held by the policy until the conductor publishes the test's
        first targets, so the sim must still be at step 0 when the conductor gets there. If it
        is not (it stepped on without the test's targets: seen once in a stressed run), the test
        would start from a state no seed reproduces: the sim is reset again, up to ``attempts``."""
        from bihap_msgs.srv import ResetSim  # noqa: PLC0415 - lazy: rclpy-free at import time

        for attempt in range(1, attempts + 1):
            with self._cond:
                self.window = None
            req = ResetSim.Request()
            req.seed, req.initial_yaw = int(plan.seed), float(plan.centre)
            resp = self.client.call(ResetSim, "/bihap/sim/reset", req, timeout=30.0)
            if not resp.success:
                raise RuntimeError(f"sim reset refused: {resp.message}")
            episode = int(resp.episode)
            wait_on_condition(self._cond, lambda e=episode: e in self.episode_start, 30.0, lambda e=episode: (
                f"no observation of episode {e} within 30 s (last observation: episode {self.obs.episode}, "
                f"step {self.obs.step})"), graph)
            with self._cond:
                st, t0 = self.obs, self.episode_start[episode]
            if st.episode == episode and st.step == 0:
                return episode, t0
            print(f"[policy-tracking] episode {episode} stepped on to step {st.step} (episode {st.episode}) "
                  f"before its first targets (attempt {attempt} of {attempts}); resetting again",
                  file=sys.stderr, flush=True)
        raise GraphError(f"the sim stepped on after {attempts} resets before the conductor published "
                         "a test's first targets")

    def run_test(self, plan: TrackingTestPlan, row: dict, steps: int, graph: Graph, timeout: float,
                 on_step: Any = None, attempts: int = 3) -> None:
        """Reset, configure, release one test of ``steps`` steps; fills plan.episode/t0_ns.

        A test is complete when the relay forwarded the generator's target of every step
        LEAD_STEPS + 1 .. ``steps`` (the conductor publishes those before): the loop waits for each, so a
        missing one means the sim stepped on without it and the test no longer reproduces its
        seed. Such a test is run again (reset to the same seed), up to ``attempts`` times, with a
        line on stderr; :attr:`repeated_tests` counts them.
        """
        for attempt in range(1, attempts + 1):
            t0 = self._run_once(plan, row, steps, graph, timeout, on_step)
            with self._cond:
                missing = sorted(k for k in range(LEAD_STEPS + 1, steps + 1)
                                 if t0 + k * DT_NS not in self.relayed_stamps)
            if not missing:
                return
            self.repeated_tests += 1
            print(f"[policy-tracking] test {plan.index + 1} of row {plan.row} (seed {plan.seed}, episode "
                  f"{plan.episode}): the generator's targets of {len(missing)} steps (first: step {missing[0]}) "
                  f"were not relayed; running it again (attempt {attempt} of {attempts})",
                  file=sys.stderr, flush=True)
        raise GraphError(f"test {plan.index + 1} of row {plan.row} (seed {plan.seed}) stepped without its "
                         f"targets in {attempts} attempts")

    def _run_once(self, plan: TrackingTestPlan, row: dict, steps: int, graph: Graph, timeout: float,
                  on_step: Any) -> int:
        """One attempt of :meth:`run_test`; the stamp (ns) of its reset observation."""
        episode, t0 = self._reset(plan, graph)
        cfg = ReferenceConfig(waveform=row["waveform"], amplitude=float(row["amplitude"]),
                              omega=float(row["omega"]), time_base="step", control_period=CONTROL_DT,
                              offset=float(plan.centre))
        self.client.set_parameters("reference_generator", {
            "waveform": cfg.waveform, "amplitude": cfg.amplitude, "omega": cfg.omega,
            "time_base": "step", "control_period": CONTROL_DT, "phase": 0.0,
            "offset": cfg.offset, "time_origin": t0 * 1e-9})
        plan.episode, plan.t0_ns = episode, t0
        hi = t0 + int(round(steps * CONTROL_DT * 1e9)) + 1000
        # the generator's answers to the reset's tick (stamped t0 + LEAD_STEPS dt) may have been
        # computed before its new parameters: the conductor publishes the targets up to there.
        # Under the lock the relay checks its window with: no relayed target can go out between
        # them. (Outside it, a conductor descheduled after θ(0) let the relay's θ(LEAD_STEPS + 1)
        # reach the policy before θ(1), which then answered step 1 with θ(0): a policy on
        # wait_for_target takes any later target as the sign that its own will not come. One test
        # of 120 differed between two clean full runs at cd8e6ae and 33434c2 that way.)
        with self._cond:
            self.relayed_stamps = set()
            self.window = (t0 + LEAD_STEPS * DT_NS, hi)
            for k in range(LEAD_STEPS + 1):
                self.publish_target(t0 + k * DT_NS, float(reference_yaw(k * CONTROL_DT, cfg)))
        def tick() -> None:
            if on_step is not None:
                on_step(max(self.obs.step, 0) if self.obs.episode == episode else 0)

        # wait for observation steps + 1: the sim has stepped past the last scored one, so
        # no observation of this test is still held by the policy when the next reset comes
        st = self.wait_obs(lambda o: o.episode != episode or o.step > steps, timeout,
                           f"test (episode {episode}) did not finish {steps} steps", graph, tick)
        if st.episode != episode:
            raise RuntimeError(f"episode changed to {st.episode} during a test (drop reset?)")
        with self._cond:
            self.window = None
        return t0


# ------------------------------------------------------------------ in-process (the simulation core)
ActFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class TrackRun:
    """One test's time series: t (s), goal and object yaw (rad), dropped flag, and whether the
    cube tipped (tilted past :data:`bihap_eval.metrics.TIP_TILT_RAD` at some step without falling: its yaw then
    says little, and the drop test, the cube's height, does not see it)."""

    t: np.ndarray
    goal: np.ndarray
    yaw: np.ndarray
    dropped: bool
    tipped: bool = False


def align_branch(goal: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """``goal`` (rad) unwrapped and shifted by the multiple of 2π that puts it on ``yaw``'s branch.

    The measured yaw starts wrapped to (-π, π]: a test centred near ±π can read its start 2π
    away from the schedule's centre, which is the same orientation, not an error of 2π.
    """
    g = np.unwrap(np.asarray(goal, dtype=float))
    y = np.asarray(yaw, dtype=float)
    if g.size == 0:
        return g
    return g + 2 * np.pi * round(float(np.mean(y - g)) / (2 * np.pi))


def run_tracking_test(sim: Any, act: ActFn, waveform: str, amplitude: float, omega: float,
                      seed: int, steps: int = 250) -> TrackRun:
    """One test on a :class:`bihap_sim.hand_sim.HandSim`: reset (seeded), the cube at the centre
    yaw c drawn from the seed, goal θ(k) = c + A·shape(ω k) for ``steps`` control steps."""
    centre = test_centre(seed)
    sched = GoalSchedule(waveform, centre, amplitude, omega)
    sim.reset(seed=seed, initial_yaw=centre)
    sim.set_goal_yaw(sched.yaw(0), near_object=True)  # the target as the sim node sets EF_t: the short way
    st = sim.state()
    t, goal, yaw = [0.0], [sched.yaw(0)], [st.object_yaw]
    dropped = tipped = False
    for k in range(steps):
        a = act(st.observation, st.goal)
        sim.set_goal_yaw(sched.yaw(k + 1), near_object=True)
        st = sim.step(a)
        dropped |= st.dropped
        w, x, y, z = st.achieved_goal[3:]  # the cube's quaternion, MuJoCo order
        tipped |= metrics.is_tipped(x, y, z, w)
        t.append((k + 1) * CONTROL_DT)
        goal.append(sched.yaw(k + 1))
        yaw.append(st.object_yaw)
    return TrackRun(np.asarray(t), align_branch(goal, yaw), np.asarray(yaw), dropped, tipped)


#: Per-test values that a row sums instead of averaging.
COUNTS = ("steps_reached", "steps_total")


def per_test_metrics(runs: list[TrackRun], waveform: str, amplitude: float) -> dict[str, list[float]]:
    """The paper's metrics of each run of one condition (NaN where a run does not define one)."""
    out: dict[str, list[float]] = {"rmse": []}
    for r in runs:
        out["rmse"].append(metrics.rmse(r.yaw, r.goal))
        if waveform == "sine":
            out.setdefault("latency", []).append(metrics.latency(r.t, r.yaw, r.goal))
        else:
            centre = float(r.goal[0])
            out.setdefault("overshoot", []).append(metrics.overshoot(r.yaw, amplitude, reference=centre))
            rise = metrics.rise_time_summary(r.t, r.yaw, r.goal)
            out.setdefault("rise_time", []).append(rise["mean_reached"])
            out.setdefault("rise_time_censored", []).append(rise["censored_mean"])
            out.setdefault("steps_reached", []).append(rise["reached"])
            out.setdefault("steps_total", []).append(rise["steps"])
            for k, v in metrics.edge_delays(r.t, r.yaw, r.goal).items():  # pure delay, beside Eq. 8
                out.setdefault(k, []).append(v)
    return out


def row_metrics(runs: list[TrackRun], waveform: str, amplitude: float,
                per_test: dict[str, list[float]] | None = None) -> dict[str, float]:
    """The paper's metrics of one condition, averaged over its runs.

    A metric a run does not define (no rise, no lag found) is left out of the mean and counted
    in ``<metric>_undefined``; ``drops`` counts the runs in which the cube fell. Square rows also
    carry ``rise_time_censored`` (a step never reached counts as the time to the next edge) and
    ``steps_reached`` of ``steps_total``. ``per_test``: :func:`per_test_metrics` of ``runs`` when
    the caller already has it.
    """
    res: dict[str, float] = {}
    if per_test is None:
        per_test = per_test_metrics(runs, waveform, amplitude)
    for k, v in per_test.items():
        if k in COUNTS:  # summed over the runs: steps reached of steps in all
            res[k] = int(sum(v))
            continue
        a = np.asarray(v, dtype=float)
        ok = np.isfinite(a)
        res[k] = float(a[ok].mean()) if ok.any() else float("nan")
        if k != "rmse":
            res[f"{k}_undefined"] = int((~ok).sum())
    res["drops"] = int(sum(r.dropped for r in runs))
    res["tipped"] = int(sum(r.tipped and not r.dropped for r in runs))  # tipped, but not dropped
    return res


def row_uncertainty(per_test: dict[str, list[float]]) -> dict[str, dict]:
    """Per metric of one condition (:func:`per_test_metrics`): the per-test values and the 95 %
    bootstrap interval of their mean over tests (:func:`bihap_eval.metrics.mean_interval`)."""
    return {k: {"per_test": v, **metrics.mean_interval(v)} for k, v in per_test.items() if k not in COUNTS}


def run_paper_tracking(act: ActFn, *, tests: int = 20, steps: int = 250, seed: int = DEFAULT_SEED,
                       rows: list[dict] | None = None, progress: bool = False) -> list[dict]:
    """All Table I/II rows in-process: our metrics beside the paper's (``tests`` seeded tests each).

    Test ``j`` of row ``i`` uses seed ``seed + 1000 i + j`` (:func:`test_seed`), as over the graph.
    """
    from bihap_sim.hand_sim import HandSim  # noqa: PLC0415 - lazy: bihap_sim imports gymnasium (and MuJoCo)

    sim = HandSim()
    results = []
    for i, row in enumerate(rows or paper_rows()):
        runs = []
        for j in range(tests):
            runs.append(run_tracking_test(sim, act, row["waveform"], row["amplitude"], row["omega"],
                                          test_seed(seed, i, j), steps))
            if progress:
                print(f"[track] {row['waveform']} A={row['amplitude']} w={row['omega']}: test {j + 1}/{tests}",
                      file=sys.stderr, flush=True)
        per = per_test_metrics(runs, row["waveform"], row["amplitude"])  # once: means and intervals
        ours, spread = row_metrics(runs, row["waveform"], row["amplitude"], per), row_uncertainty(per)
        results.append({"waveform": row["waveform"], "amplitude": row["amplitude"], "omega": row["omega"],
                        "time_base": "per control step (0.04 s)", "tests": tests, "steps": steps,
                        "ours": ours, "paper": row["paper"], "ci95": spread,
                        "ratio": {k: ours[k] / v for k, v in row["paper"].items() if k in ours and v}})
    sim.close()
    return results


def _load_policy(checkpoint: str | None) -> Any:
    """The policy of ``checkpoint`` (default: the shipped one), one torch thread."""
    import torch  # noqa: PLC0415 - lazy: torch is slow to import

    from bihap_policy.policy import Policy, PolicyLoadError  # noqa: PLC0415 - lazy: bihap_policy imports torch

    torch.set_num_threads(1)
    try:
        return Policy.load(checkpoint or None)
    except PolicyLoadError as exc:
        print(f"bihap policy: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc


def run_in_process(opts: Options) -> dict:
    """The experiment on the simulation core, no ROS graph (labelled ``over_ros_graph: false``)."""
    size = dict(QUICK if opts.quick else FULL)
    if opts.tests:
        size["tests"] = int(opts.tests)
    if opts.steps:
        size["steps"] = int(opts.steps)
    base = DEFAULT_SEED if opts.seed is None else int(opts.seed)
    policy = _load_policy(opts.checkpoint)
    rows = run_paper_tracking(policy.act, tests=size["tests"], steps=size["steps"], seed=base,
                              progress=not opts.quiet)
    for r in rows:
        r["table"] = "I" if r["waveform"] == "sine" else "II"
    return {"experiment": NAME, "tables": ["I", "II"], "rows": rows, "over_ros_graph": False,
            "mode": "in-process (bihap_sim.hand_sim.HandSim, no ROS)",
            "time_base": "per control step (0.04 s): ω in rad/step, t = k · 0.04 s",
            "metrics_source": "in-process series (object yaw vs the goal schedule)", "seed": base,
            "quick": bool(opts.quick), "tests_per_row": size["tests"], "steps_per_test": size["steps"],
            "checkpoint": opts.checkpoint}


def track_main(argv: list[str] | None = None) -> int:
    """``./bihap policy track``: Tables I/II in-process for a checkpoint; rows as JSON with ``--json``."""
    ap = argparse.ArgumentParser(prog="bihap policy track", description=track_main.__doc__)
    ap.add_argument("--checkpoint", help="policy.pt, a training checkpoint or a train_sb3.py model .zip "
                                         "(default: the shipped policy)")
    ap.add_argument("--tests", type=int, default=FULL["tests"], help="tests per row")
    ap.add_argument("--steps", type=int, default=FULL["steps"], help="control steps per test (0.04 s each)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="base seed (test j of row i: seed + 1000 i + j)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.tests < 1 or args.steps < 1:
        ap.error("--tests and --steps must be >= 1")
    policy = _load_policy(args.checkpoint)
    rows = run_paper_tracking(policy.act, tests=args.tests, steps=args.steps, seed=args.seed,
                              progress=not args.json)
    if args.json:
        print(json.dumps(rows))
    else:
        for r in rows:
            print(f"{r['waveform']:6s} A={r['amplitude']:.2f} w={r['omega']:.2f}  ours={r['ours']}  paper={r['paper']}")
    return 0


def select_main(argv: list[str] | None = None) -> int:
    """``./bihap policy select``: score candidates on the selection block and choose one
    (:func:`bihap_policy.ship.select`); ``--tracking-tests N`` adds the tracking term, N in-process
    tests per Table I/II condition on selection-block seeds (never the tables' own)."""
    from bihap_policy.cli import add_select_arguments, cmd_select  # noqa: PLC0415 - lazy: torch
    from bihap_policy.seeds import SELECTION_TRACKING_BASE  # noqa: PLC0415

    ap = argparse.ArgumentParser(prog="bihap policy select", description=select_main.__doc__)
    add_select_arguments(ap)
    ap.add_argument("--tracking-tests", type=int, default=0,
                    help="tests per Table I/II condition for the tracking term (0: upstream task only)")
    ap.add_argument("--tracking-steps", type=int, default=FULL["steps"], help="control steps per tracking test")
    ap.add_argument("--tracking-seed", type=int, default=SELECTION_TRACKING_BASE,
                    help=f"first tracking seed (test j of condition i: seed + 1000 i + j; default "
                         f"{SELECTION_TRACKING_BASE}, in the selection block)")
    args = ap.parse_args(argv)
    if args.tracking_tests < 0 or args.tracking_steps < 1:
        ap.error("--tracking-tests must be >= 0 and --tracking-steps >= 1")
    if args.tracking_tests == 0:
        return cmd_select(args)
    last = test_seed(args.tracking_seed, len(paper_rows()) - 1, args.tracking_tests - 1)
    fn = functools.partial(run_paper_tracking, tests=args.tracking_tests, steps=args.tracking_steps,
                           seed=args.tracking_seed)
    return cmd_select(args, tracking=fn, tracking_seeds=(args.tracking_seed, last),
                      tracking_command=f"./bihap policy track --checkpoint CANDIDATE --tests {args.tracking_tests} "
                                       f"--steps {args.tracking_steps} --seed {args.tracking_seed} --json")


def ship_main(argv: list[str] | None = None) -> int:
    """``./bihap policy ship``: :func:`bihap_policy.ship.ship` with the Table I/II tracking measured here."""
    from bihap_policy.ship import ship  # noqa: PLC0415 - lazy: bihap_policy imports torch

    ap = argparse.ArgumentParser(prog="bihap policy ship", description=ship_main.__doc__)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--selection", help="the `policy select` JSON that chose this checkpoint")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--tests", type=int, default=FULL["tests"])
    ap.add_argument("--seed", type=int, default=REPORT_BASE, help="first report-block seed")
    ap.add_argument("--note", default="")
    args = ap.parse_args(argv)
    _load_policy(args.checkpoint)  # one torch thread; a checkpoint that does not load fails here

    def tracking(act: ActFn) -> list[dict]:
        return run_paper_tracking(act, tests=args.tests)

    meta = ship(Path(args.checkpoint), episodes=args.episodes, seed=args.seed, note=args.note,
                selection=Path(args.selection) if args.selection else None, tracking=tracking,
                tracking_command=f"./bihap policy track --checkpoint {args.checkpoint} --tests {args.tests} --json")
    print(json.dumps({"standard_rotate_z": meta["evaluation"]["standard_rotate_z"],
                      "tracking": [{k: r[k] for k in ("waveform", "amplitude", "omega", "ours", "paper")}
                                   for r in meta["tracking"]["rows"]]}))
    return 0


# ------------------------------------------------------------------ analysis (bag only)
def extract_tests(bag: Path, plans: list[TrackingTestPlan], steps: int) -> list[dict]:
    """Per test: t (s), goal and object yaw (rad), dropped and tipped flags, missing goals; from the bag."""

    sig = extract_signals(bag, names=["target_yaw"])
    tgt = sig.series.get("target_yaw")
    goal_by_ns: dict[int, float] = {}
    if tgt is not None:
        for th, v in zip(tgt.t_header, tgt.value):
            if math.isfinite(th):
                goal_by_ns[int(round(th * 1e9))] = float(v)
    by_episode: dict[int, dict[int, tuple[int, float, bool]]] = {}
    wanted = {p.episode for p in plans}
    for m in read_bag_decoded(bag, ["/bihap/hand/observation"]):
        o = m.msg
        if int(o.episode) not in wanted or int(o.step) > steps:
            continue
        ns = stamp_to_ns(o.header.stamp)
        tip = metrics.is_tipped(*o.object_orientation)  # ROS order (x, y, z, w)
        by_episode.setdefault(int(o.episode), {})[int(o.step)] = (ns, float(o.object_yaw), bool(o.object_dropped), tip)
    out = []
    for p in plans:
        obs = by_episode.get(p.episode, {})
        t, goal, yaw, missing, dropped, tipped = [], [], [], 0, False, False
        for k in range(steps + 1):
            if k not in obs:
                missing += 1
                continue
            ns, y, d, tip = obs[k]
            g = goal_by_ns.get(ns)
            if g is None:
                # a stamp off by the float rounding of the stamps (< 1 µs)
                g = next((goal_by_ns[n] for n in (ns - 1, ns + 1) if n in goal_by_ns), None)
            if g is None:
                missing += 1
                continue
            t.append(k * CONTROL_DT)
            goal.append(g)
            yaw.append(y)
            dropped |= d
            tipped |= tip
        yaw_a = np.asarray(yaw, dtype=float)
        goal_a = align_branch(np.asarray(goal, dtype=float), yaw_a)
        out.append({"t": np.asarray(t), "goal": goal_a, "yaw": yaw_a, "dropped": dropped, "tipped": tipped,
                    "missing": missing})
    return out


def tracking_rows_from_bag(bag: Path, rows: list[dict], plans: list[TrackingTestPlan], steps: int) -> list[dict]:
    """Table rows (ours beside the paper's) computed from the bag."""

    series = extract_tests(bag, plans, steps)
    results = []
    for i, row in enumerate(rows):
        idx = [n for n, p in enumerate(plans) if p.row == i]
        runs = [TrackRun(series[n]["t"], series[n]["goal"], series[n]["yaw"], series[n]["dropped"], series[n]["tipped"])
                for n in idx if series[n]["t"].size > 10]
        per = per_test_metrics(runs, row["waveform"], row["amplitude"]) if runs else {}
        ours = row_metrics(runs, row["waveform"], row["amplitude"], per) if runs else {}
        spread = row_uncertainty(per)
        first = series[idx[0]] if idx else None
        results.append({
            "table": "I" if row["waveform"] == "sine" else "II",
            "waveform": row["waveform"], "amplitude": row["amplitude"], "omega": row["omega"],
            "time_base": "per control step (0.04 s)", "tests": len(runs), "steps": steps,
            "ours": ours, "paper": row["paper"], "ci95": spread,
            "ratio": {k: (ours[k] / v if k in ours and v else None) for k, v in row["paper"].items()},
            "per_test_rmse": [float(np.sqrt(np.mean(np.square(
                np.asarray(series[n]["yaw"]) - series[n]["goal"])))) if series[n]["t"].size else None
                for n in idx],
            "missing_samples": int(sum(series[n]["missing"] for n in idx)),
            "seeds": [plans[n].seed for n in idx],
            "episodes": [plans[n].episode for n in idx],
            "plot": None if first is None else {
                "t": [round(float(x), 4) for x in first["t"]],
                "goal": [round(float(x), 6) for x in first["goal"]],
                "yaw": [round(float(x), 6) for x in first["yaw"]]},
        })
    return results


# ------------------------------------------------------------------ run
def graph_specs(bag: Path, checkpoint: str, seed: int) -> list:
    """The experiment graph's nodes (recorder first, so it stops last)."""

    return [
        NodeSpec("bihap_eval", "recorder", params={"output": str(bag), "poll_period": 0.1}),
        NodeSpec("bihap_sim", "sim_node", params={
            "mode": "lockstep", "seed": int(seed), "lockstep_timeout": 30.0, "max_steps": 0,
            "wait_for_commander": True, "reset_on_drop": False}),
        NodeSpec("bihap_policy", "policy_node", params={
            "checkpoint": checkpoint, "wait_for_target": True, "target_wait": TARGET_WAIT_S,
            "target_timeout": 0.5, "torch_threads": 1}),
        NodeSpec("bihap_eval", "reference_generator", use_sim_time=True,
                 params={"rate": 1.0 / CONTROL_DT, "time_base": "step", "control_period": CONTROL_DT,
                         "lead_periods": LEAD_STEPS},
                 remaps={TARGET_TOPIC: RAW_TOPIC}),
    ]


def run(opts: Options) -> dict:
    """Run the experiment (``opts``: bihap_eval.experiments.cli.Options); the JSON result.

    ``opts.in_process``: :func:`run_in_process` (the simulation core, no ROS graph).
    """
    if getattr(opts, "in_process", False):
        return run_in_process(opts)

    size = dict(QUICK if opts.quick else FULL)
    if opts.tests:
        size["tests"] = int(opts.tests)
    if opts.steps:
        size["steps"] = int(opts.steps)
    tests, steps = size["tests"], size["steps"]
    base = DEFAULT_SEED if opts.seed is None else int(opts.seed)
    rows = paper_rows()
    plans = [TrackingTestPlan(i, j, test_seed(base, i, j), test_centre(test_seed(base, i, j)))
             for i in range(len(rows)) for j in range(tests)]
    work = opts.out / "policy_tracking"
    bag = opts.out / "bags" / "policy_tracking"
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    with Graph(work, verbose=not opts.quiet) as graph:
        graph.start_all(graph_specs(bag, opts.checkpoint, base))
        client = GraphClient("bihap_experiment")
        try:
            cond = Conductor(client)
            rec = graph.get("recorder")
            # ready: the sim published its first observation (policy matched), every
            # recorded topic subscribed by the recorder, the generator's service up
            cond.wait_obs(lambda o: o.count > 0, 120.0, "the sim published no observation", graph)
            for topic in ("/bihap/hand/observation", TARGET_TOPIC, "/bihap/object/pose", "/clock"):
                rec.wait_for_output(rf"recording {topic} ", timeout=60.0)
            warm = cond.warm_up(graph)
            startup = time.monotonic() - t_start
            prog = Progress(NAME, len(plans) * steps, enabled=not opts.quiet)
            for n, plan in enumerate(plans):
                row = rows[plan.row]

                def on_step(k: int, n: int = n, row: dict = row, plan: TrackingTestPlan = plan) -> None:
                    prog.update(n * steps + k, f"{row['waveform']} A={row['amplitude']} "
                                f"ω={row['omega']} test {plan.index + 1}/{tests}")

                cond.run_test(plan, row, steps, graph, timeout=max(120.0, steps * 1.0), on_step=on_step)
            prog.update(len(plans) * steps, "done", force=True)
            run_s = time.monotonic() - t_start - startup
        finally:
            client.close()
        codes = graph.stop()
    results = tracking_rows_from_bag(bag, rows, plans, steps)
    return {
        "experiment": NAME,
        "tables": ["I", "II"],
        "rows": results,
        "over_ros_graph": True,
        "mode": "lockstep",
        "time_base": "per control step (0.04 s): ω in rad/step, t = k · 0.04 s",
        "metrics_source": f"bag {bag} (/bihap/hand/observation object_yaw vs /bihap/end_effect_target "
                          "with the same header stamp)",
        "bag": str(bag),
        "seed": base,
        "quick": bool(opts.quick),
        "tests_per_row": tests,
        "steps_per_test": steps,
        "checkpoint": opts.checkpoint,
        "startup_s": round(startup, 2),
        "run_s": round(run_s, 2),
        "steps_per_s": round(len(plans) * steps / run_s, 1) if run_s > 0 else None,
        "exit_codes": codes,
        "relayed_targets": cond.relayed,
        "repeated_tests": cond.repeated_tests,
        "warm_up_steps": warm,
    }


def table_lines(result: dict) -> list[str]:
    """Human-readable Markdown tables (ours / paper / ratio)."""
    lines = []
    for table, keys in (("I", ("rmse", "latency")), ("II", ("rmse", "overshoot", "rise_time"))):
        rows = [r for r in result["rows"] if r["table"] == table]
        if not rows:
            continue
        head = " | ".join(f"{k} ours [95 % CI] | paper | ratio" for k in keys)
        extra = " rise, censored [95 % CI] | steps reached | pure delay 10 / 50 % (s) |" if table == "II" else ""
        lines += [f"Table {table} ({rows[0]['waveform']}, ω per control step; the interval: bootstrap over "
                  "tests of the mean" + ("; censored rise: a step never reached counts to the next edge"
                                         if table == "II" else "") + ")", "",
                  f"| A (rad) | ω | {head} |{extra} tests | drops | tipped |",
                  "|---|---|" + "---|" * (3 * len(keys) + (3 if extra else 0)) + "---|---|---|"]
        for r in rows:
            cells = []
            for k in keys:
                o, p, q = r["ours"].get(k), r["paper"].get(k), r["ratio"].get(k)
                cells += [with_interval(o, (r.get("ci95") or {}).get(k)), fmt_cell(p), fmt_cell(q, 2)]
            if extra:
                cells += [with_interval(r["ours"].get("rise_time_censored"),
                                        (r.get("ci95") or {}).get("rise_time_censored")),
                          f"{r['ours'].get('steps_reached', '–')} / {r['ours'].get('steps_total', '–')}",
                          f"{fmt_cell(r['ours'].get('delay_10'), 3)} / {fmt_cell(r['ours'].get('delay_50'), 3)}"]
            lines.append(f"| {r['amplitude']:g} | {r['omega']:g} | " + " | ".join(cells)
                         + f" | {r['tests']} | {r['ours'].get('drops', '')} | {r['ours'].get('tipped', '–')} |")
        lines.append("")
    lines += [f"tipped: tests in which the cube tilted past {math.degrees(metrics.TIP_TILT_RAD):g}° without "
              "falling (its yaw then says little; the drop test, the cube's height, does not count them).", ""]
    return lines




__all__ = ["NAME", "Conductor", "TrackingTestPlan", "extract_tests", "tracking_rows_from_bag", "graph_specs", "run",
           "table_lines", "test_centre", "test_seed"]
