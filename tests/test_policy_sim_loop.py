"""sim_node + policy_node in lockstep rotate the cube to a fixed EF_t target (over topics).

One fixed target (seed 11, initial yaw 0, goal 0.6 rad): the shipped policy reaches it
in-process (HandSim + Policy, 0.019 rad after 100 steps); the ROS graph must reach it too, and
end where the in-process run ends (lockstep: the same observations, the same actions).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

STEPS = 100
TARGET = (11, 0.0, 0.6)  # (sim seed, initial yaw rad, goal yaw rad)


def _in_process_final(seed: int, yaw0: float, goal: float) -> tuple[float, float]:
    """(final distance to the goal rad, final object yaw rad) of the in-process run."""
    from bihap_policy.policy import Policy
    from bihap_sim.hand_sim import HandSim
    from bihap_sim.reward import goal_distance

    pol, sim = Policy.load(), HandSim()
    st = sim.reset(seed=seed, initial_yaw=yaw0, goal_yaw=goal)
    for _ in range(STEPS):
        st = sim.step(pol.act(st.observation, st.goal))
    sim.close()
    return float(goal_distance(st.achieved_goal, st.goal)), float(st.object_yaw)


def test_sim_and_policy_reach_a_fixed_target(launch_node, probe) -> None:
    from bihap_msgs.msg import HandObservation

    seed, yaw0, goal = TARGET
    distance, yaw_in_process = _in_process_final(seed, yaw0, goal)
    assert distance < 0.05, f"the shipped policy no longer reaches {TARGET} in-process ({distance:.3f} rad)"
    log = probe.subscribe("/bihap/hand/observation", HandObservation)
    launch_node("bihap_eval", "reference_generator",
                params={"waveform": "constant", "offset": goal, "amplitude": 0.0, "use_sim_time": True})
    launch_node("bihap_sim", "sim_node", params={"mode": "lockstep", "seed": seed, "initial_yaw": yaw0,
                                                  "max_steps": STEPS, "lockstep_timeout": 5.0})
    # the sim steps once a commander is matched: let the probe and EF_t see it first (the sim
    # starts on *a* matched observation subscriber: that may be the policy's, not the probe's)
    probe.wait_for_subscription_match(log, timeout=60.0)
    probe.wait_for_publishers("/bihap/end_effect_target", 1, timeout=60.0)
    # target_wait 10 s (the tracking experiment's): at start-up EF_t can take longer than the default
    # 0.5 s to reach the node, which then answers observation 0 with the sim's goal (the object's
    # yaw) and the graph runs another episode than the in-process one (final yaw 0.5587, not 0.5954)
    launch_node("bihap_policy", "policy_node",
                params={"wait_for_target": True, "use_sim_time": True, "target_wait": 10.0})
    last = log.wait_for(1, timeout=180.0, predicate=lambda m: m.step == STEPS)[0]
    # the sim re-sends an unanswered observation 0 (sim_node.START_RESEND: the same episode, step
    # and stamp) while the policy is still matching it or slow to answer on a loaded machine
    keys = [(m.episode, m.step, m.header.stamp.sec, m.header.stamp.nanosec) for m in log.snapshot()]
    resent = [k for i, k in enumerate(keys) if i and k == keys[i - 1]]
    assert all(k[1] == 0 for k in resent), resent  # only observation 0 is ever re-sent
    steps = [k[1] for i, k in enumerate(keys) if not i or k != keys[i - 1]]
    assert steps == list(range(steps[0], STEPS + 1)), steps  # every step once, in order
    err = abs(math.remainder(goal - last.object_yaw, 2 * math.pi))
    assert err < 0.05, f"final yaw error {err:.3f} rad (goal {goal}, seed {seed})"
    assert last.object_yaw == pytest.approx(yaw_in_process, abs=1e-3)  # the graph ran the same episode
    assert not last.object_dropped
    gq = np.asarray(last.goal_orientation)
    assert abs(math.remainder(2 * math.atan2(gq[2], gq[3]) - goal, 2 * math.pi)) < 1e-6  # the sim got EF_t too
