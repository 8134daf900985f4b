"""Side-by-side baseline: stable-baselines3 (DDPG or TD3 + HerReplayBuffer) vs our trainer.

Trains both on ``BiHap/RotateZ-v0`` for the same env-step budget, one after the other in
one invocation, evaluates both every ``--eval-every`` steps on the same unseen seeds
(standard uniform-yaw goals, success at the last step, 0.1 and 0.05 rad) and writes
``OUT/comparison.csv`` and ``OUT/comparison.png`` (success vs env steps and vs wall time).

    ./bihap python bihap_policy/scripts/bench_sb3_baseline.py --steps 100000 --out out/sb3_vs_ours

SB3 uses its own defaults for the algorithm except what is set here to match the
baselines-HER recipe (3x256 MLP, lr 1e-3, batch 256, gamma 0.99, buffer 1e6, future k=4).
"""
from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from bihap_policy.config import TrainConfig
from bihap_policy.policy import Policy
from bihap_policy.rollout import evaluate_policy, make_env
from bihap_policy.train import Trainer


def _eval_fn(policy_act, episodes: int, seed: int) -> dict:
    envs = [make_env(TrainConfig(), goal_mode="uniform") for _ in range(2)]
    return evaluate_policy(envs, policy_act, episodes, 100, seed)


def run_sb3(algo: str, steps: int, eval_every: int, episodes: int, seed: int, goal_mode: str) -> list[dict]:
    import gymnasium as gym  # noqa: PLC0415 - lazy: gymnasium registers every environment
    import torch  # noqa: PLC0415 - lazy: torch is slow to import
    from stable_baselines3 import DDPG, TD3, HerReplayBuffer  # noqa: PLC0415 - lazy: imports torch
    from stable_baselines3.common.callbacks import BaseCallback  # noqa: PLC0415 - lazy: imports torch
    from stable_baselines3.common.noise import NormalActionNoise  # noqa: PLC0415 - lazy: imports torch

    import bihap_sim  # noqa: F401, PLC0415 - registers BiHap/RotateZ-v0; lazy: imports gymnasium and MuJoCo

    torch.set_num_threads(1)
    env = gym.make("BiHap/RotateZ-v0", goal_mode=goal_mode, max_episode_steps=100)
    cls = {"ddpg": DDPG, "td3": TD3}[algo]
    model = cls("MultiInputPolicy", env, learning_rate=1e-3, buffer_size=1_000_000, batch_size=256,
                gamma=0.99, tau=0.05, learning_starts=1000, train_freq=(1, "episode"), gradient_steps=20,
                action_noise=NormalActionNoise(np.zeros(20), 0.2 * np.ones(20)),
                replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                policy_kwargs={"net_arch": [256, 256, 256]}, seed=seed, verbose=0)
    rows: list[dict] = []
    t0 = time.time()

    def act(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        o = {"observation": obs, "achieved_goal": obs[..., 54:61], "desired_goal": goal}
        a, _ = model.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float64)

    class Evaluator(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every == 0:
                stats = _eval_fn(act, episodes, 1_000_000)
                rows.append({"trainer": f"sb3-{algo}", "env_steps": self.num_timesteps,
                             "wall_time_s": time.time() - t0, **stats})
                print(json.dumps(rows[-1]), flush=True)
            return True

    model.learn(total_timesteps=steps, callback=Evaluator())
    return rows


def run_ours(steps: int, eval_every: int, episodes: int, seed: int, goal_mode: str, out: Path) -> list[dict]:
    run_dir = out / "ours_run"
    cfg = TrainConfig(seed=seed, goal_mode=goal_mode, eval_every_episodes=max(1, eval_every // 200),
                      eval_episodes=episodes)
    run_dir.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(run_dir, cfg, quiet=True)
    rows: list[dict] = []
    t0 = time.time()
    done = 0
    while done < steps:
        done = min(steps, done + eval_every)
        trainer.run(done)
        pol = Policy.from_payload(trainer.agent.actor_payload(), cfg.hidden)
        stats = _eval_fn(pol.act, episodes, 1_000_000)
        rows.append({"trainer": "bihap-ddpg-her", "env_steps": trainer.counters["env_steps"],
                     "wall_time_s": time.time() - t0, **stats})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib  # noqa: PLC0415 - lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 - lazy: matplotlib is slow to import

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for name in sorted({r["trainer"] for r in rows}):
        rr = [r for r in rows if r["trainer"] == name]
        for ax, key in [(axes[0], "env_steps"), (axes[1], "wall_time_s")]:
            ax.plot([r[key] for r in rr], [r["success_rate_0.1"] for r in rr], "-o", label=f"{name} (0.1 rad)")
            ax.plot([r[key] for r in rr], [r["success_rate_0.05"] for r in rr], "--", label=f"{name} (0.05 rad)")
    axes[0].set_xlabel("env steps")
    axes[1].set_xlabel("wall time (s, 2-core CPU)")
    axes[0].set_ylabel("success at last step")
    axes[0].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--eval-every", type=int, default=20_000)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--algo", choices=("ddpg", "td3"), default="td3")
    p.add_argument("--goal-mode", default="uniform")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("out/sb3_vs_ours"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_ours(args.steps, args.eval_every, args.episodes, args.seed, args.goal_mode, args.out)
    rows += run_sb3(args.algo, args.steps, args.eval_every, args.episodes, args.seed, args.goal_mode)
    with (args.out / "comparison.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, args.out / "comparison.png")
    print(f"wrote {args.out / 'comparison.csv'} and {args.out / 'comparison.png'}")


if __name__ == "__main__":
    main()
