"""sim_node over real topics: lockstep stepping, /clock, determinism, rejection, seeded reset."""
from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from harness import MessageLog

N_STEPS = 25
SEED = 4


def _actions(n: int = N_STEPS) -> np.ndarray:
    return np.random.default_rng(11).uniform(-1, 1, size=(n, 20))


def _core_run(seed: int, actions: np.ndarray) -> np.ndarray:
    """The same episode on the in-process core (the reference for bit-identity)."""
    from bihap_sim.hand_sim import HandSim

    sim = HandSim()
    obs = [sim.reset(seed=seed).observation]
    obs += [sim.step(a).observation for a in actions]
    sim.close()
    return np.stack(obs)


def _obs_vector(m) -> np.ndarray:
    q = m.object_orientation  # ROS (x, y, z, w) -> MuJoCo (w, x, y, z)
    return np.concatenate([m.joint_position, m.joint_velocity, m.object_linear_velocity,
                           m.object_angular_velocity, m.object_position, [q[3], q[0], q[1], q[2]]])


class Commander:
    """Answers each observation k with actions[k] (scripted) from the probe's executor.

    One observation subscription both records and answers (the sim starts once *a*
    subscriber is matched: with two, the answering one could still miss observation 0).
    Nothing is published before :meth:`connect`: the sim publishes observation 0 once it
    sees the command publisher, and a command sent before that publisher has matched the
    sim's subscription would be lost (an observation received meanwhile is answered then).
    """

    def __init__(self, probe, actions: np.ndarray, answer: bool = True) -> None:
        from bihap_msgs.msg import HandCommand, HandObservation

        self.probe, self.actions, self.answer, self.HandCommand = probe, actions, answer, HandCommand
        self.pub = None
        self._lock = threading.Lock()
        self._unanswered = None
        self.log = MessageLog()
        self.log.subscription = probe.node.create_subscription(
            HandObservation, "/bihap/hand/observation", self._on_obs, 10)

    def connect(self, *also_matched, timeout: float = 60.0) -> None:
        """Once the sim's observation (and ``also_matched`` logs') publishers are matched,
        create the command publisher (the sim's start signal) and wait until it has
        matched the sim's command subscription; then answer what arrived meanwhile."""
        for log in (self.log, *also_matched):
            self.probe.wait_for_subscription_match(log, timeout=timeout)
        pub = self.probe.publisher("/bihap/hand/command", self.HandCommand,
                                   wait_for_subscribers=1, timeout=timeout)
        with self._lock:
            self.pub, pending, self._unanswered = pub, self._unanswered, None
        if pending is not None:
            self._answer(pending)

    def send(self, step: int, action) -> None:
        cmd = self.HandCommand()
        cmd.step = step
        cmd.action = [float(a) for a in action]
        self.pub.publish(cmd)

    def _answer(self, msg) -> None:
        if self.answer and msg.step < len(self.actions):
            self.send(msg.step, self.actions[msg.step])

    def _on_obs(self, msg) -> None:
        self.log.append(msg)
        with self._lock:
            if self.pub is None:
                self._unanswered = msg  # answered by connect()
                return
        self._answer(msg)


TICK_NS = 40_000_000  # one control step, 0.04 s


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _run_lockstep(launch_node, probe, seed: int, actions: np.ndarray):
    from rosgraph_msgs.msg import Clock

    clock = probe.subscribe("/clock", Clock)
    commander = Commander(probe, actions)
    # lockstep_timeout only bounds a hang: a late answer on a loaded machine must not be
    # replaced by the last command (that would break the bit-for-bit comparison)
    sim = launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": seed,
                                                        "max_steps": len(actions),
                                                        "lockstep_timeout": 30.0})
    commander.connect(clock)
    n = len(actions)
    last_tick_ns = (n + 1) * TICK_NS  # observation k is published with tick k + 1
    commander.log.wait_for(1, timeout=120.0, predicate=lambda m: m.step == n)
    clock.wait_for(1, timeout=30.0, predicate=lambda c: _stamp_ns(c.clock) == last_tick_ns)
    sim.stop()
    return _without_resends(commander.log.snapshot()), clock.snapshot()


def _without_resends(msgs: list) -> list:
    """The log less the sim's re-sends of an unanswered observation 0 (``START_RESEND``: the same
    message again, checked identical here), which a slow answer on a loaded machine can cause."""
    out: list = []
    for m in msgs:
        if out and (m.episode, m.step, _stamp_ns(m.header.stamp)) == \
                (out[-1].episode, out[-1].step, _stamp_ns(out[-1].header.stamp)):
            assert np.array_equal(_obs_vector(m), _obs_vector(out[-1]))
            continue
        out.append(m)
    return out


def test_lockstep_answers_step_by_step_and_matches_core_bit_for_bit(launch_node, probe) -> None:
    actions = _actions()
    msgs, clocks = _run_lockstep(launch_node, probe, SEED, actions)
    # the observation subscriber was matched before the sim started: every step, once, in order
    assert [m.step for m in msgs] == list(range(N_STEPS + 1))
    obs_stamps = [_stamp_ns(m.header.stamp) for m in msgs]
    assert obs_stamps == [(k + 1) * TICK_NS for k in range(N_STEPS + 1)]
    # /clock: consecutive ticks exactly 0.04 s apart, ending at the tick of the last step, each
    # equal to the stamp of the observation published with it. The sim does not wait for a /clock
    # subscriber, so ticks before its writer matched the probe may be missing: a prefix only.
    ticks = [_stamp_ns(c.clock) for c in clocks]
    assert len(ticks) >= N_STEPS // 2, ticks
    assert ticks == obs_stamps[len(obs_stamps) - len(ticks):], ticks
    assert all(b - a == TICK_NS for a, b in zip(ticks, ticks[1:]))
    over_topics = np.stack([_obs_vector(m) for m in msgs])
    assert np.array_equal(over_topics, _core_run(SEED, actions))


def test_malformed_commands_are_rejected_never_applied(launch_node, probe) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from bihap_msgs.msg import HandObservation

    actions = _actions(1)
    commander = Commander(probe, actions, answer=False)
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    sim = launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": SEED,
                                                        "lockstep_timeout": 30.0})
    commander.connect()
    first = commander.log.wait_for(1, timeout=30.0)[0]
    assert first.step == 0
    commander.send(0, [0.0] * 19)            # wrong length
    commander.send(0, [math.nan] + [0.0] * 19)  # NaN
    commander.send(0, [2.0] + [0.0] * 19)    # out of range
    commander.send(0, actions[0])            # the valid one
    second = commander.log.wait_for(1, timeout=30.0, predicate=lambda m: m.step == 1)[0]
    assert np.array_equal(_obs_vector(second), _core_run(SEED, actions)[1])  # only the valid one applied

    def rejected(arr: DiagnosticArray) -> bool:
        return any(kv.key == "rejected" and kv.value == "3" for st in arr.status for kv in st.values)

    diags.wait_for(1, timeout=30.0, predicate=rejected)
    assert sim.is_running()
    assert isinstance(second, HandObservation)


def test_reset_service_returns_to_the_seeded_state(launch_node, probe) -> None:
    from bihap_msgs.srv import ResetSim

    actions = _actions(5)
    commander = Commander(probe, actions)
    launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": 1, "max_steps": 5})
    commander.connect()
    commander.log.wait_for(1, timeout=60.0, predicate=lambda m: m.step == 5)
    req = ResetSim.Request()
    req.seed = 9
    req.initial_yaw = math.nan
    resp = probe.call(ResetSim, "/bihap/sim/reset", req)
    assert resp.success and resp.seed_used == 9 and resp.episode == 1
    after = commander.log.wait_for(1, timeout=30.0, predicate=lambda m: m.episode == 1)[0]
    assert after.step == 0
    assert np.array_equal(_obs_vector(after), _core_run(9, actions[:0])[0])


def test_realtime_mode_steps_on_its_own_and_rejects_bad_mode(launch_node, probe) -> None:
    from bihap_msgs.msg import HandObservation

    log = probe.subscribe("/bihap/hand/observation", HandObservation)
    launch_node("bihap_sim", "sim_node", params={"mode": "realtime", "seed": 0})
    msgs = log.wait_for(5, timeout=20.0)
    assert [m.step for m in msgs[-3:]] == sorted(m.step for m in msgs[-3:])
    bad = launch_node("bihap_sim", "sim_node", params={"mode": "bogus"}, name="bad_sim", expected_exit={1, 2})
    assert bad.wait(timeout=30.0) in (1, 2)
    assert "mode must be one of" in bad.output()


@pytest.fixture(autouse=True)
def _quiet_gym_warning(monkeypatch) -> None:
    monkeypatch.setenv("PYTHONWARNINGS", "ignore")


def test_the_lockstep_watchdog_counts_from_the_first_observation(launch_node, probe) -> None:
    """Observation 0 unanswered: the sim steps ``lockstep_timeout`` after it, not up to twice
    that (the watchdog timer, started with the node, used to find observation 0 not yet late on
    its first firing and look again only a whole period later: ~60 s for the game graph's first
    step with the 30 s timeout)."""
    timeout = 5.0
    commander = Commander(probe, _actions(1), answer=False)
    launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": SEED, "lockstep_timeout": timeout})
    commander.connect()
    first = commander.log.wait_for(1, timeout=30.0)[0]
    t0 = time.monotonic()
    second = commander.log.wait_for(1, timeout=4 * timeout, predicate=lambda m: m.step == 1)[0]
    gap = time.monotonic() - t0
    assert (first.step, second.step) == (0, 1)
    # (the old timer: 2 x timeout less the sim's wait for its commander, typically > 8 s here)
    assert 0.8 * timeout <= gap < 1.3 * timeout, gap


def test_an_unanswered_observation_0_is_sent_again_unchanged(launch_node, probe) -> None:
    """A commander that never got observation 0 (its reader had not matched the sim's writer
    yet, or its answer was lost the other way) gets the same message again START_RESEND later
    and its answer steps the sim, instead of the graph waiting ``lockstep_timeout`` (30 s)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from bihap_sim.sim_node import START_RESEND

    actions = _actions(2)
    commander = Commander(probe, actions, answer=False)  # the first copy is "lost"
    diags = probe.subscribe("/diagnostics", DiagnosticArray)
    launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": SEED, "lockstep_timeout": 30.0})
    commander.connect()
    first = commander.log.wait_for(1, timeout=30.0)[0]
    t0 = time.monotonic()
    copy = commander.log.wait_for(2, timeout=10 * START_RESEND)[1]
    waited = time.monotonic() - t0
    assert (copy.episode, copy.step, _stamp_ns(copy.header.stamp)) == (0, 0, _stamp_ns(first.header.stamp))
    assert np.array_equal(_obs_vector(copy), _obs_vector(first))
    assert 0.5 * START_RESEND <= waited, waited  # not at once: only an unanswered one is re-sent
    commander.answer = True
    commander.send(0, actions[0])  # the answer to the copy
    second = commander.log.wait_for(1, timeout=10.0, predicate=lambda m: m.step == 1)[0]
    assert np.array_equal(_obs_vector(second), _core_run(SEED, actions)[1])
    assert time.monotonic() - t0 < 10.0  # the old sim stepped only after its 30 s timeout

    def counted(arr) -> bool:
        kv = {v.key: v.value for st in arr.status for v in st.values}
        return int(kv.get("start_resends", "0")) >= 1 and kv.get("timeouts") == "0"

    diags.wait_for(1, timeout=30.0, predicate=counted)
    # answered: no more copies of observation 0 (a copy already in flight may still arrive)
    n0 = len([m for m in commander.log.snapshot() if m.step == 0])
    commander.log.wait_for(1, timeout=10.0, predicate=lambda m: m.step == 2)
    time.sleep(2.5 * START_RESEND)  # (an absence cannot be waited for as an event)
    assert len([m for m in commander.log.snapshot() if m.step == 0]) <= n0 + 1
