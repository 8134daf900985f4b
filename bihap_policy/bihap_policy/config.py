"""Training configuration: one dataclass, a docstring per field, saved with every checkpoint."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any


@dataclass
class TrainConfig:
    """DDPG + HER hyperparameters (defaults: openai/baselines HER for the hand tasks, see README)."""

    env_id: str = "BiHap/RotateZ-v0"
    """Gymnasium id of the training environment: ``BiHap/RotateZ-v0`` (ours, any goal mode) or
    Gymnasium-Robotics' ``HandManipulateBlockRotateZ-v1`` (the upstream task itself; uniform goals,
    its own sparse reward; then use reward_type=sparse success_threshold=0.1)."""
    goal_mode: str = "mixed"
    """Goal distribution for training episodes (bihap_sim.goals): uniform, offset, sine, square, mixed."""
    reward_type: str = "paper"
    """Reward (``bihap_sim.reward.RewardSpec``): 'paper' (Eq. 4: -d + 1[d < threshold]), 'sparse'
    (0 / -1), 'tiered' (a third for each of the 0.1, 0.05, 0.028 rad bands) or 'sparse_bonus'
    (sparse at the threshold and a smaller pay for the bands below it, in [-1.5, 0])."""
    success_threshold: float = 0.05
    """Success threshold of the reward and of the HER bonus (rad)."""
    drop_penalty: float = 0.0
    """Training reward only: subtract this from every transition that ends with the cube dropped
    (centre below bihap_sim.hand_sim.DROP_HEIGHT, 0.04 m), as OpenAI's Dactyl penalised drops.
    Goal-independent, so HER relabelling keeps it; success, evaluation and the env's own reward
    are unchanged. 0: the env's reward as it is (runs before session 18)."""
    goal_distance: str = "upstream"
    """Goal distance of reward, relabelling and evaluation: 'upstream' (Gymnasium-Robotics'
    sign-sensitive d_rot, the standard task) or 'paper' (sign-invariant). Runs before session 3
    used 'paper' (a saved config without this key loads as 'paper')."""
    canonical_quats: bool = False
    """Make quaternions canonical (w >= 0) in the policy inputs. Must be False for the upstream
    task (the sign matters there); runs before session 3 used True (loads as True)."""
    relative_quat: bool = False
    """Append the goal-relative quaternion q_g * conj(q_c) (4 values, the signed rotation still
    to make) to the policy and critic inputs (bihap_policy.features.relative_quat); runs before
    session 18 did not (loads as False)."""
    init_from: str = ""
    """A new run's networks, optimisers and normaliser start from this checkpoint (warm start,
    repository-relative path); its sha256 and env steps go to ``extra['init_from']``."""
    episode_steps: int = 100
    """Control steps per episode (T)."""
    total_env_steps: int = 3_000_000
    """Training budget in environment steps, over all workers and resumptions."""
    seed: int = 1
    """Master seed (networks, exploration, training env seeds)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden layer widths of actor and critic (with in/out: the paper's 5 layers)."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic(s)."""
    gamma: float = 0.99
    """Discount factor (1 - 1/T)."""
    polyak: float = 0.95
    """Target-network averaging: target <- polyak*target + (1-polyak)*online."""
    target_update_every: int = 40
    """Gradient updates between target-network averaging steps (baselines: once a cycle of 40)."""
    batch_size: int = 256
    """Transitions per gradient update."""
    buffer_episodes: int = 10_000
    """Replay capacity in episodes (10^4 x 100 steps = 10^6 transitions)."""
    replay_k: int = 4
    """HER 'future' ratio: relabel with probability 1 - 1/(1 + k)."""
    next_share: float = 0.0
    """Share of the relabelled goals that are the next step's achieved goal instead of a future
    one ("Next-Future", Özgür et al. 2025; 1/replay_k is the paper's one relabelling in k); 0: HER 'future'."""
    action_l2: float = 1.0
    """Weight of the squared-action penalty in the actor loss."""
    clip_obs: float = 200.0
    """Raw observations are clipped to +-clip_obs before normalisation."""
    norm_clip: float = 5.0
    """Normalised inputs are clipped to +-norm_clip."""
    norm_eps: float = 0.01
    """Lower bound of the normaliser's standard deviation."""
    random_eps: float = 0.3
    """Probability of a uniformly random action during training rollouts."""
    noise_eps: float = 0.2
    """Std of the Gaussian action noise during training rollouts (action units)."""
    clip_target_q: bool = True
    """Clip the TD target to the return range implied by the reward range and gamma."""
    twin_critics: bool = False
    """TD3-style clipped double-Q with target policy smoothing and delayed actor updates."""
    policy_delay: int = 2
    """With twin_critics: critic updates per actor update."""
    target_noise: float = 0.2
    """With twin_critics: std of the target policy smoothing noise."""

    n_workers: int = 1
    """Rollout worker processes (each steps n_envs environments)."""
    n_envs: int = 2
    """Environments per worker, stepped together (batched actor inference)."""
    updates_per_step: float = 0.2
    """Gradient updates per collected env step (baselines: 40 updates per 200 steps)."""
    warmup_episodes: int = 20
    """Episodes collected before the first gradient update."""
    sync_every_updates: int = 50
    """Updates between sending fresh actor weights to the workers."""
    torch_threads: int = 1
    """Torch intra-op threads of the learner."""
    amp_bf16: bool = False
    """Learner forward/backward passes under bfloat16 autocast (fast on CPUs with AMX or
    AVX-512-BF16; about 2.7x per sample at batch 1024 here). Weights, optimiser state, the TD
    target and the critic's Q output layer stay float32; acting is always float32."""
    eval_every_episodes: int = 500
    """Training episodes between deterministic evaluations (per worker)."""
    eval_episodes: int = 100
    """Episodes per periodic evaluation (uniform goals, the periodic-evaluation seed block of
    :mod:`bihap_policy.seeds`, never used in training, selection or reports)."""
    checkpoint_minutes: float = 3.0
    """Wall-clock minutes between checkpoints."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form notes saved with the run (e.g. why it was started)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown TrainConfig fields: {sorted(unknown)}")
        d = dict(d)
        # runs saved before these fields existed used the sign-invariant distance and
        # canonical quaternions: keep their meaning
        d.setdefault("goal_distance", "paper")
        d.setdefault("canonical_quats", True)
        if "hidden" in d:
            d["hidden"] = tuple(int(h) for h in d["hidden"])
        return cls(**d)

    def override(self, assignments: list[str]) -> "TrainConfig":
        """Return a copy with ``key=value`` assignments applied (values parsed as JSON when possible)."""
        d = self.to_dict()
        for item in assignments:
            if "=" not in item:
                raise ValueError(f"expected key=value, got {item!r}")
            key, raw = item.split("=", 1)
            try:
                value = json.loads(raw)
            except json.JSONDecodeError:
                value = raw
            d[key] = value
        return TrainConfig.from_dict(d)
