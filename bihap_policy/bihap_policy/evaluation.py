"""Held-out evaluation on the standard RotateZ task, with 95 % intervals (rclpy-free).

``./bihap policy eval`` runs it on Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1``
(``--env upstream``) or on ``BiHap/RotateZ-v0`` configured as that task (``--env bihap``; the
two give the same episodes for the same seeds, ``bihap_sim/test/test_sim_parity.py``).

Per episode (uniform constant goal, 100 control steps of 0.04 s, deterministic actor), with the
upstream sign-sensitive rotation distance d_t (rad) after each step t = 1..100:
- success at 0.1 and 0.05 rad: d_100 below the threshold (upstream's ``is_success`` at 0.1);
- dropped: the cube centre below 0.04 m at the end;
- final distance: d_100;
- hold: for an episode whose d_t first falls below :data:`HOLD_ENTRY` (0.05 rad) at step t0,
  the fraction of steps t0 < t <= 100 with d_t below :data:`HOLD_TOLERANCE` (0.028 rad, the
  game's 1.6 deg fit tolerance). Reported as the mean over the episodes that entered, with the
  number that entered; episodes entering at the last step have no remaining steps and are left out.
- by required rotation: the same rates per bin of the *initial* distance d_0 (rad), the rotation
  the upstream sign-sensitive test asks for: it reaches 2π because a cube turned the short way to
  the goal's orientation has the opposite quaternion (upstream ``d_rot = 2 arccos(w)`` of the
  difference, no absolute value), so with uniform start and goal yaws a quarter of the episodes ask
  for more than π (:data:`ROTATION_BINS`).

Intervals: Wilson score intervals for rates (statsmodels), percentile bootstrap (scipy, 2,000
resamples, fixed seed) for means.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bihap_policy.config import TrainConfig
from bihap_policy.rollout import UPSTREAM_ENV_ID, cube_dropped, evaluate_policy, make_env
from bihap_sim.reward import goal_distance

#: rad: a hold episode starts once the cube is this close to the goal.
HOLD_ENTRY = 0.05
#: rad: the game's fit tolerance (1.6 deg), the hold test's band.
HOLD_TOLERANCE = 0.028
#: rad: edges of the required-rotation bins (initial upstream distance): quarter turns up to 2π.
ROTATION_BINS = (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi, 2.0 * np.pi)
#: ``--env`` choices -> the Gymnasium config that makes the standard task.
ENVS: dict[str, TrainConfig] = {
    "upstream": TrainConfig(env_id=UPSTREAM_ENV_ID, goal_mode="uniform", episode_steps=100),
    "bihap": TrainConfig(env_id="BiHap/RotateZ-v0", goal_mode="uniform", reward_type="sparse",
                         success_threshold=0.1, goal_distance="upstream", episode_steps=100),
}


def rate_interval(successes: int, n: int) -> list[float]:
    """95 % Wilson score interval of a rate ``successes / n``."""
    from statsmodels.stats.proportion import proportion_confint  # heavy import: only when evaluating  # noqa: PLC0415 - lazy: statsmodels is slow to import

    lo, hi = proportion_confint(successes, n, alpha=0.05, method="wilson")
    return [float(lo), float(hi)]


def mean_interval(values: Sequence[float], seed: int = 0) -> list[float]:
    """95 % percentile-bootstrap interval of the mean of ``values`` (NaN for fewer than 2)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2 or np.all(x == x[0]):
        return [float(x.mean()), float(x.mean())] if x.size else [float("nan"), float("nan")]
    from scipy.stats import bootstrap  # heavy import: only when evaluating  # noqa: PLC0415 - lazy: scipy is slow to import

    res = bootstrap((x,), np.mean, n_resamples=2000, confidence_level=0.95, method="percentile",
                    random_state=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def hold_fraction(distances: np.ndarray) -> float | None:
    """Hold fraction of one episode's per-step distances (see module docstring); None if the
    cube never came within :data:`HOLD_ENTRY` before the last step."""
    inside = np.flatnonzero(distances < HOLD_ENTRY)
    if inside.size == 0 or inside[0] >= distances.size - 1:
        return None
    return float(np.mean(distances[inside[0] + 1:] < HOLD_TOLERANCE))


def by_required_rotation(initial: np.ndarray, final: np.ndarray, dropped: np.ndarray,
                         edges: Sequence[float] = ROTATION_BINS) -> list[dict[str, Any]]:
    """Success at 0.1 / 0.05 rad and drops, with Wilson intervals and counts, per bin
    [lo, hi) of the initial distance ``initial`` (rad; the last bin includes its upper edge)."""
    out = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        last = i == len(edges) - 2
        m = (initial >= lo) & ((initial <= hi) if last else (initial < hi))
        n = int(m.sum())
        row: dict[str, Any] = {"initial_distance_lo": float(lo), "initial_distance_hi": float(hi), "episodes": n}
        row.update(_rates(final[m], dropped[m]))
        out.append(row)
    return out


def _rates(final: np.ndarray, dropped: np.ndarray) -> dict[str, Any]:
    """Success at 0.1 / 0.05 rad and drop rate of episodes with final distances ``final`` (rad):
    each rate, its Wilson interval and its count (NaN rates for no episodes)."""
    n = int(final.size)
    out: dict[str, Any] = {}
    for name, hits in (("success_rate_0.1", final < 0.1), ("success_rate_0.05", final < 0.05),
                       ("drop_rate", dropped)):
        k = int(np.sum(hits))
        out[name] = k / n if n else float("nan")
        out[name + "_ci95"] = rate_interval(k, n) if n else [float("nan"), float("nan")]
        out[name + "_count"] = k
    return out


def summarize(final: np.ndarray, dropped: np.ndarray, holds: list[float | None]) -> dict[str, Any]:
    """Rates, means, their 95 % intervals and counts from per-episode results."""
    n = int(final.size)
    out: dict[str, Any] = {"episodes": n, **_rates(final, dropped)}
    out["final_distance_mean"] = float(final.mean())
    out["final_distance_mean_ci95"] = mean_interval(final)
    entered = [h for h in holds if h is not None]
    out["hold_fraction"] = float(np.mean(entered)) if entered else float("nan")
    out["hold_fraction_ci95"] = mean_interval(entered)
    out["hold_episodes"] = len(entered)
    return out


def evaluate_standard_task(policy_fn: Callable[[np.ndarray, np.ndarray], np.ndarray], env: str,
                           episodes: int, seed: int, n_envs: int = 4) -> dict[str, Any]:
    """Evaluate ``policy_fn`` on ``episodes`` standard-task episodes with seeds ``seed, seed+1, ...``."""

    if env not in ENVS:
        raise ValueError(f"env must be one of {sorted(ENVS)}, got {env!r}")
    cfg = ENVS[env]
    envs = [make_env(cfg) for _ in range(n_envs)]
    eps: list = []
    try:
        evaluate_policy(envs, policy_fn, episodes, cfg.episode_steps, seed, "upstream", episodes_out=eps)
    finally:
        for e in envs:
            e.close()
    per_step = [goal_distance(e.ag[1:], e.g, "upstream") for e in eps]  # d_t after steps 1..T
    final = np.array([d[-1] for d in per_step])
    dropped = np.array([bool(cube_dropped(e.ag[-1])) for e in eps])
    out = summarize(final, dropped, [hold_fraction(d) for d in per_step])
    initial = np.array([float(goal_distance(e.ag[0], e.g[0], "upstream")) for e in eps])
    out["by_required_rotation"] = by_required_rotation(initial, final, dropped)
    out.update({"env": cfg.env_id, "seed_first": seed, "seed_last": seed + episodes - 1,
                "distance": "upstream (Gymnasium-Robotics d_rot, sign-sensitive)"})
    return out
