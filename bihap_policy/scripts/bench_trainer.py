"""Where the DDPG + HER trainer's time goes, per env step, on this machine (issue 12).

    ./bihap python bihap_policy/scripts/bench_trainer.py [--env HandManipulateBlockRotateZ-v1]
        [--steps 2000] [--updates 30] [--batch 1024] [--updates-per-step 0.1] [--json]

Measures, one after the other on one core (run it on an idle machine; pause training with
SIGSTOP), every piece of one env step of ``./bihap train``:

- ``env_step_ms``: one ``env.step`` of the environment as the rollout worker makes it
  (``gym.make``), of which ``mujoco_ms`` is MuJoCo's own ``mj_step`` × ``n_substeps`` on the same
  model and data, and ``python_ms`` the rest (observation, reward, success test, wrappers);
- ``act_ms``: the actor's inference for the worker's ``n_envs`` envs, per env step;
- ``sample_ms``: one HER batch (``HerReplayBuffer.sample``, relabelling + reward), per update;
- ``update_ms``: one float32 update (critic + actor, ``DDPGAgent.update``) at ``--batch``.

From those it prints the ceilings of the asynchronous actor-learner on two cores: the rollout
worker alone (``1 / (env + act)``), the learner alone at ``--updates-per-step``
(``1 / (u · (sample + update))``), the trainer (the smaller: they run in parallel), and what
≥ 1,000 env steps/s would take. Units: ms per call, env steps per second. The machine's speed
(``bihap_sim.hand_sim.core_rate``, as every experiment records it) is printed beside them.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from bihap_policy.agent import DDPGAgent
from bihap_policy.config import TrainConfig
from bihap_policy.her import Episode, HerReplayBuffer
from bihap_policy.rollout import make_env, run_episodes
from bihap_sim.hand_sim import core_rate
from bihap_sim.reward import RewardSpec, compute_reward

TARGET_STEPS_PER_S = 1000.0


def _per_call_ms(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e3


def measure(cfg: TrainConfig, steps: int, updates: int) -> dict:
    """Per-piece costs (ms) of the trainer with ``cfg`` (see the module docstring)."""
    import mujoco  # noqa: PLC0415 - lazy: heavy import

    torch.set_num_threads(1)
    env = make_env(cfg)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (steps, 20))

    def env_steps() -> None:
        for a in actions:
            _o, _r, term, trunc, _i = env.step(a)
            if term or trunc:
                env.reset()
    env_steps()  # warm
    t0 = time.perf_counter()
    env_steps()
    env_ms = (time.perf_counter() - t0) / steps * 1e3
    base = env.unwrapped
    if hasattr(base, "sim"):  # BiHap/RotateZ-v0: HandSim over the upstream env's model and data
        base = base.sim._env
    n_sub = int(getattr(base, "n_substeps", 1))
    model, data = base.model, base.data
    mj_ms = _per_call_ms(lambda: mujoco.mj_step(model, data, nstep=n_sub), steps)
    env.reset(seed=0)

    spec = RewardSpec(cfg.reward_type, cfg.success_threshold, cfg.goal_distance)
    lo, hi = spec.reward_range
    agent = DDPGAgent(cfg, (lo / (1.0 - cfg.gamma), hi / (1.0 - cfg.gamma)))
    envs = [make_env(cfg) for _ in range(cfg.n_envs)]
    eps, _ = run_episodes(envs, agent.act, rng, cfg.episode_steps, explore=True, random_eps=cfg.random_eps,
                          noise_eps=cfg.noise_eps, seeds=list(range(cfg.n_envs)))
    obs = np.stack([e.obs[:-1] for e in eps]).reshape(-1, cfg.episode_steps, 61)
    goal = np.stack([e.g for e in eps]).reshape(-1, cfg.episode_steps, 7)
    k = [0]

    def act() -> None:
        t = k[0] % cfg.episode_steps
        agent.act(obs[:, t], goal[:, t])
        k[0] += 1
    act_ms = _per_call_ms(act, 500)

    buffer = HerReplayBuffer(200, cfg.episode_steps, 61, 7, 20, cfg.replay_k, lambda ag, g: compute_reward(ag, g, spec))
    for i in range(200):
        e = eps[i % len(eps)]
        buffer.add(Episode(e.obs, e.ag, e.g, e.u))
    batch = buffer.sample(cfg.batch_size, rng)
    agent.inputs.update(batch.obs, batch.g)
    sample_ms = _per_call_ms(lambda: buffer.sample(cfg.batch_size, rng), updates)
    for _ in range(3):
        agent.update(batch)
    update_ms = _per_call_ms(lambda: agent.update(buffer.sample(cfg.batch_size, rng)), updates) - sample_ms
    for e in [env, *envs]:
        e.close()
    return {"env_step_ms": env_ms, "mujoco_ms": mj_ms, "python_ms": env_ms - mj_ms, "n_substeps": n_sub,
            "act_ms": act_ms / cfg.n_envs, "sample_ms": sample_ms, "update_ms": update_ms}


def ceilings(c: dict, updates_per_step: float) -> dict:
    """Env steps/s each side allows, and the learner cost per update that 1,000 steps/s needs."""
    worker = 1e3 / (c["env_step_ms"] + c["act_ms"])
    learner = 1e3 / (updates_per_step * (c["sample_ms"] + c["update_ms"]))
    return {"worker_steps_per_s": worker, "learner_steps_per_s": learner,
            "trainer_steps_per_s": min(worker, learner),
            "bound_by": "rollout worker" if worker < learner else "learner",
            "learner_ms_per_update_for_target": 1e3 / (TARGET_STEPS_PER_S * updates_per_step),
            "workers_for_target": TARGET_STEPS_PER_S / worker}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="HandManipulateBlockRotateZ-v1", help="env id the worker steps")
    ap.add_argument("--steps", type=int, default=2000, help="timed env steps")
    ap.add_argument("--updates", type=int, default=30, help="timed updates")
    ap.add_argument("--batch", type=int, default=1024, help="update batch size")
    ap.add_argument("--updates-per-step", type=float, default=0.1, help="the run's update-to-data ratio")
    ap.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    a = ap.parse_args(argv)
    if a.steps < 100 or a.updates < 5 or a.batch < 1 or a.updates_per_step <= 0:
        ap.error("--steps >= 100, --updates >= 5, --batch >= 1, --updates-per-step > 0")
    cfg = TrainConfig(env_id=a.env, goal_mode="uniform", reward_type="sparse", success_threshold=0.1,
                      goal_distance="upstream", canonical_quats=False, batch_size=a.batch,
                      updates_per_step=a.updates_per_step, amp_bf16=False)
    machine = core_rate(200)  # the machine's speed now, as every experiment records it
    c = measure(cfg, a.steps, a.updates)
    out = {"machine_core_steps_per_s": machine, "env": a.env, "batch": a.batch, "updates_per_step": a.updates_per_step, "n_envs": cfg.n_envs,
           "hidden": list(cfg.hidden), "torch": torch.__version__, **c, **ceilings(c, a.updates_per_step)}
    if a.json:
        print(json.dumps(out))
        return 0
    print(f"{a.env}, batch {a.batch}, {a.updates_per_step} updates per env step, one core each "
          f"(machine: simulation core {machine:.0f} steps/s):")
    print(f"  env.step          {c['env_step_ms']:.3f} ms  (MuJoCo {c['n_substeps']} substeps {c['mujoco_ms']:.3f}, "
          f"Python {c['python_ms']:.3f})")
    print(f"  actor inference   {c['act_ms']:.3f} ms per env step ({cfg.n_envs} envs a call)")
    print(f"  HER batch         {c['sample_ms']:.2f} ms per update")
    print(f"  update (float32)  {c['update_ms']:.2f} ms")
    print(f"  rollout worker ceiling {out['worker_steps_per_s']:.0f} env steps/s; learner ceiling "
          f"{out['learner_steps_per_s']:.0f}; trainer (in parallel, 2 cores) {out['trainer_steps_per_s']:.0f}, "
          f"bound by the {out['bound_by']}")
    print(f"  {TARGET_STEPS_PER_S:.0f} env steps/s needs the learner at <= {out['learner_ms_per_update_for_target']:.1f} "
          f"ms per update and {out['workers_for_target']:.2f} cores of rollout")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
