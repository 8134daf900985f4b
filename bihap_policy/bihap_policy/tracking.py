"""The paper's policy tracking tests (Tables I and II), in-process on the simulation core.

Each test resets the sim (seeded), places the cube at a centre yaw c drawn from the seed,
and asks the policy to follow theta(k) = c + A sin(w k) (sine, Table I) or
c + A sgn(sin(w k)) (square, Table II) for ``steps`` control steps. Time base: w is per
control step (dt = 0.04 s), the reading of the paper's unstated unit that fits its
latencies; times are reported in seconds (k * 0.04 s). Metrics (bihap_eval.metrics):
RMSE of object yaw vs goal yaw (rad), latency at the dominant frequency (s), overshoot
(% of A, relative to the centre) and rise time 0 -> 90 % (s), each averaged over tests.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bihap_sim.goals import GoalSchedule
from bihap_sim.hand_sim import CONTROL_DT, HandSim

#: Table I and II conditions: (waveform, A rad, w rad/step) and the paper's numbers.
PAPER_ROWS: list[dict] = [
    {"waveform": "sine", "amplitude": 0.25, "omega": 0.1, "paper": {"rmse": 0.0650, "latency": 0.0629}},
    {"waveform": "sine", "amplitude": 0.25, "omega": 0.05, "paper": {"rmse": 0.0370, "latency": 0.0373}},
    {"waveform": "sine", "amplitude": 0.50, "omega": 0.1, "paper": {"rmse": 0.1218, "latency": 0.0905}},
    {"waveform": "sine", "amplitude": 0.50, "omega": 0.05, "paper": {"rmse": 0.0733, "latency": 0.0698}},
    {"waveform": "square", "amplitude": 0.25, "omega": 0.1,
     "paper": {"rmse": 0.1357, "overshoot": 2.1047, "rise_time": 0.2197}},
    {"waveform": "square", "amplitude": 0.50, "omega": 0.1,
     "paper": {"rmse": 0.3651, "overshoot": 9.2565, "rise_time": 0.5421}},
]

ActFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class TrackRun:
    """One test's time series: t (s), goal and object yaw (rad), dropped flag."""

    t: np.ndarray
    goal: np.ndarray
    yaw: np.ndarray
    dropped: bool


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


def run_tracking_test(sim: HandSim, act: ActFn, waveform: str, amplitude: float, omega: float,
                      seed: int, steps: int = 250) -> TrackRun:
    """Run one tracking test (see module docstring) and return its series."""
    rng = np.random.default_rng(seed)
    centre = float(rng.uniform(-np.pi, np.pi))
    sched = GoalSchedule(waveform, centre, amplitude, omega)
    st = sim.reset(seed=seed, initial_yaw=centre, goal_yaw=sched.yaw(0))
    t, goal, yaw = [0.0], [sched.yaw(0)], [st.object_yaw]
    dropped = False
    for k in range(steps):
        a = act(st.observation, st.goal)
        sim.set_goal_yaw(sched.yaw(k + 1))
        st = sim.step(a)
        dropped |= st.dropped
        t.append((k + 1) * CONTROL_DT)
        goal.append(sched.yaw(k + 1))
        yaw.append(st.object_yaw)
    return TrackRun(np.asarray(t), align_branch(goal, yaw), np.asarray(yaw), dropped)


def row_metrics(runs: list[TrackRun], waveform: str, amplitude: float) -> dict[str, float]:
    """Average the paper's metrics over the runs of one condition."""
    from bihap_eval import metrics

    out: dict[str, list[float]] = {"rmse": []}
    for r in runs:
        out["rmse"].append(metrics.rmse(r.yaw, r.goal))
        if waveform == "sine":
            out.setdefault("latency", []).append(metrics.latency(r.t, r.yaw, r.goal))
        else:
            centre = float(r.goal[0])
            out.setdefault("overshoot", []).append(metrics.overshoot(r.yaw, amplitude, reference=centre))
            out.setdefault("rise_time", []).append(metrics.rise_time(r.t, r.yaw, r.goal))
    res: dict[str, float] = {}
    for k, v in out.items():
        a = np.asarray(v, dtype=float)
        ok = np.isfinite(a)
        # a metric a run does not define (no rise, no lag found) is left out of the mean and counted
        res[k] = float(a[ok].mean()) if ok.any() else float("nan")
        if k != "rmse":
            res[f"{k}_undefined"] = int((~ok).sum())
    res["drops"] = int(sum(r.dropped for r in runs))
    return res


def run_paper_tracking(act: ActFn, *, tests: int = 20, steps: int = 250, seed: int = 2_000_000,
                       rows: list[dict] | None = None, progress: bool = False) -> list[dict]:
    """All Table I/II rows: our metrics beside the paper's (``tests`` seeded tests each)."""
    sim = HandSim()
    results = []
    for i, row in enumerate(rows or PAPER_ROWS):
        runs = []
        for j in range(tests):
            runs.append(run_tracking_test(sim, act, row["waveform"], row["amplitude"], row["omega"],
                                          seed + 1000 * i + j, steps))
            if progress:
                print(f"[track] {row['waveform']} A={row['amplitude']} w={row['omega']}: test {j + 1}/{tests}",
                      flush=True)
        ours = row_metrics(runs, row["waveform"], row["amplitude"])
        results.append({"waveform": row["waveform"], "amplitude": row["amplitude"], "omega": row["omega"],
                        "time_base": "per control step (0.04 s)", "tests": tests, "steps": steps,
                        "ours": ours, "paper": row["paper"],
                        "ratio": {k: ours[k] / v for k, v in row["paper"].items() if k in ours and v}})
    sim.close()
    return results
