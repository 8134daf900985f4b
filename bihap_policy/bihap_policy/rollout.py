"""Rollout worker process: steps environments with the latest actor, sends episodes back.

Runs in its own process (one core). It receives actor payloads on ``weights_q`` and sends
``("episode", Episode, info)``, ``("eval", dict)`` and ``("error", str)`` on ``out_q``. It
throttles itself so the learner keeps the configured update-to-data ratio.
"""
from __future__ import annotations

import queue
import traceback
from typing import Any

import numpy as np

from bihap_policy.config import TrainConfig
from bihap_policy.her import Episode
from bihap_policy.seeds import PERIODIC_EVAL_BASE as EVAL_SEED_BASE
from bihap_sim.hand_sim import DROP_HEIGHT  # the sim's own drop test (m); no MuJoCo import at module load
from bihap_sim.reward import goal_distance

#: Gymnasium-Robotics' own id of the standard task.
UPSTREAM_ENV_ID = "HandManipulateBlockRotateZ-v1"


def cube_dropped(achieved_goal: np.ndarray) -> np.ndarray:
    """Achieved goals (..., 7; position in m) whose cube centre is below
    :data:`bihap_sim.hand_sim.DROP_HEIGHT` (0.04 m): the cube is off the palm. Boolean, (...)."""
    return np.asarray(achieved_goal)[..., 2] < DROP_HEIGHT


def make_env(cfg: TrainConfig, goal_mode: str | None = None):
    """The training/evaluation environment for ``cfg``.

    ``cfg.env_id`` ``BiHap/RotateZ-v0`` gets the run's goal mode, reward and distance;
    Gymnasium-Robotics ids (``HandManipulate...``) are made as registered upstream (their own
    goals, reward and success test), only the episode length from ``cfg``.
    """
    import gymnasium as gym  # noqa: PLC0415 - lazy: gymnasium registers every environment

    if cfg.env_id.startswith("HandManipulate"):
        import gymnasium_robotics  # noqa: PLC0415 - lazy: gymnasium-robotics loads MuJoCo models

        gym.register_envs(gymnasium_robotics)
        return gym.make(cfg.env_id, max_episode_steps=cfg.episode_steps)
    import bihap_sim  # noqa: F401, PLC0415 - registers BiHap/RotateZ-v0; lazy: imports gymnasium and MuJoCo

    return gym.make(cfg.env_id, goal_mode=goal_mode or cfg.goal_mode, reward_type=cfg.reward_type,
                    success_threshold=cfg.success_threshold, distance=cfg.goal_distance,
                    max_episode_steps=cfg.episode_steps)


def run_episodes(envs: list, policy_fn, rng: np.random.Generator, T: int, *, explore: bool,
                 random_eps: float = 0.0, noise_eps: float = 0.0,
                 seeds: list[int] | None = None) -> tuple[list[Episode], list[dict[str, Any]]]:
    """Run one episode on each env in lockstep; returns episodes and last-step infos.

    ``policy_fn(obs (N, 61), goal (N, 7)) -> actions (N, 20)``.
    """
    n = len(envs)
    obs = np.zeros((n, T + 1, 61))
    ag = np.zeros((n, T + 1, 7))
    g = np.zeros((n, T, 7))
    u = np.zeros((n, T, 20))
    for i, env in enumerate(envs):
        o, _ = env.reset(seed=None if seeds is None else seeds[i])
        obs[i, 0], ag[i, 0], g[i, 0] = o["observation"], o["achieved_goal"], o["desired_goal"]
    infos: list[dict[str, Any]] = [{} for _ in range(n)]
    for t in range(T):
        a = policy_fn(obs[:, t], g[:, t])
        if explore:
            a = np.clip(a + noise_eps * rng.standard_normal(a.shape), -1.0, 1.0)
            rand = rng.uniform(size=n) < random_eps
            a[rand] = rng.uniform(-1.0, 1.0, size=(int(rand.sum()), 20))
        u[:, t] = a
        for i, env in enumerate(envs):
            o, _r, _term, _trunc, info = env.step(a[i])
            obs[i, t + 1], ag[i, t + 1] = o["observation"], o["achieved_goal"]
            if t + 1 < T:
                g[i, t + 1] = o["desired_goal"]
            infos[i] = info
    return [Episode(obs[i], ag[i], g[i], u[i]) for i in range(n)], infos


def evaluate_policy(envs: list, policy_fn, n_episodes: int, T: int, seed_base: int,
                    distance: str = "upstream", episodes_out: list | None = None) -> dict[str, float]:
    """Deterministic success at the last step (0.1 and 0.05 rad) over ``n_episodes`` (uniform goals).

    ``distance``: the goal distance of :func:`bihap_sim.reward.goal_distance` (``upstream`` is
    the standard task's sign-sensitive test). Also the fraction of episodes that ended with the
    cube dropped (centre below 0.04 m). ``episodes_out``, if given, receives the episodes.
    """

    dists: list[float] = []
    drops: list[bool] = []
    rng = np.random.default_rng(0)
    k = 0
    while len(dists) < n_episodes:
        batch = envs[: min(len(envs), n_episodes - len(dists))]
        seeds = [seed_base + k + i for i in range(len(batch))]
        k += len(batch)
        eps, _ = run_episodes(batch, policy_fn, rng, T, explore=False, seeds=seeds)
        dists += [float(goal_distance(e.ag[-1], e.g[-1], distance)) for e in eps]
        drops += [bool(cube_dropped(e.ag[-1])) for e in eps]
        if episodes_out is not None:
            episodes_out.extend(eps)
    d = np.asarray(dists)
    return {"success_rate_0.1": float(np.mean(d < 0.1)), "success_rate_0.05": float(np.mean(d < 0.05)),
            "final_distance_mean": float(d.mean()), "drop_rate": float(np.mean(drops)), "episodes": int(d.size)}


def worker_main(worker_id: int, cfg_dict: dict, seed: int, weights_q, out_q, stop_event) -> None:
    """Process entry point (see module docstring)."""
    try:
        import torch  # noqa: PLC0415 - lazy: torch is slow to import; the worker process imports it itself

        torch.set_num_threads(1)
        from bihap_policy.policy import Policy  # noqa: PLC0415 - lazy: imports torch

        cfg = TrainConfig.from_dict(cfg_dict)
        rng = np.random.default_rng(seed)
        envs = [make_env(cfg) for _ in range(cfg.n_envs)]
        for i, env in enumerate(envs):
            env.reset(seed=seed * 100 + i)
        eval_envs = [make_env(cfg, goal_mode="uniform") for _ in range(cfg.n_envs)]
        policy = None
        allowed_steps = float("inf")
        episodes_done = 0
        eval_round = 0
        while not stop_event.is_set():
            # take the newest weights; block when too far ahead of the learner
            while True:
                try:
                    idle = policy is None or allowed_steps <= 0
                    msg = weights_q.get(timeout=0.5) if idle else weights_q.get_nowait()
                except queue.Empty:
                    if stop_event.is_set():
                        return
                    if policy is None or allowed_steps <= 0:
                        continue
                    break
                policy = Policy.from_payload(msg["payload"], cfg.hidden)
                allowed_steps = msg["allowed_steps"]
            eps, infos = run_episodes(envs, policy.act, rng, cfg.episode_steps, explore=True,
                                      random_eps=cfg.random_eps, noise_eps=cfg.noise_eps)
            allowed_steps -= len(eps) * cfg.episode_steps
            for ep, info in zip(eps, infos):
                out_q.put(("episode", ep, {"is_success": float(info.get("is_success", 0.0)), "worker": worker_id}))
            episodes_done += len(eps)
            if episodes_done >= (eval_round + 1) * cfg.eval_every_episodes:
                eval_round += 1
                stats = evaluate_policy(eval_envs, policy.act, cfg.eval_episodes, cfg.episode_steps,
                                        EVAL_SEED_BASE + 10_000 * worker_id, cfg.goal_distance)
                stats["policy_updates"] = int(msg["payload"].get("updates", 0))
                out_q.put(("eval", stats))
    except Exception:  # noqa: BLE001 - report to the learner, which stops the run
        out_q.put(("error", traceback.format_exc()))
