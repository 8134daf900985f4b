"""DDPG (optionally TD3-style twin critics) learner over normalised HER batches."""
from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from bihap_policy.config import TrainConfig
from bihap_policy.features import InputPipeline
from bihap_policy.her import Batch
from bihap_policy.networks import Actor, Critic

N_ACT = 20


class DDPGAgent:
    """Actor, critic(s), their targets and optimisers, and the input normaliser.

    Args:
        cfg: the training configuration.
        q_range: (low, high) bounds of the TD target (return range), used when
            ``cfg.clip_target_q``.
    """

    def __init__(self, cfg: TrainConfig, q_range: tuple[float, float]) -> None:
        self.cfg = cfg
        self.q_low, self.q_high = q_range
        self.inputs = InputPipeline(cfg.clip_obs, cfg.norm_eps, cfg.norm_clip, cfg.canonical_quats,
                                    cfg.relative_quat)
        n_in = self.inputs.size
        self.actor = Actor(n_in, N_ACT, cfg.hidden)
        self.critics = [Critic(n_in, N_ACT, cfg.hidden) for _ in range(2 if cfg.twin_critics else 1)]
        self.actor_targ = copy.deepcopy(self.actor)
        self.critics_targ = [copy.deepcopy(c) for c in self.critics]
        for net in [self.actor_targ, *self.critics_targ]:
            net.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam([p for c in self.critics for p in c.parameters()], lr=cfg.critic_lr)
        self.updates = 0

    # ----------------------------------------------------------------- acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Deterministic actions (N, 20) for raw observations (N, 61) and goals (N, 7)."""
        x = torch.as_tensor(self.inputs(obs, goal))
        return self.actor(x).numpy().astype(np.float64)

    # --------------------------------------------------------------- learning
    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step on critic(s) and (unless delayed) actor; returns losses."""
        cfg = self.cfg
        x = torch.as_tensor(self.inputs(batch.obs, batch.g))
        x2 = torch.as_tensor(self.inputs(batch.obs2, batch.g))
        u = torch.as_tensor(batch.u, dtype=torch.float32)
        r = torch.as_tensor(batch.r, dtype=torch.float32)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.amp_bf16):
            return self._update(x, x2, u, r)

    def _update(self, x: torch.Tensor, x2: torch.Tensor, u: torch.Tensor, r: torch.Tensor) -> dict[str, float]:
        cfg = self.cfg
        with torch.no_grad():
            a2 = self.actor_targ(x2)
            if cfg.twin_critics:
                a2 = (a2 + torch.randn_like(a2).mul(cfg.target_noise).clamp(-0.5, 0.5)).clamp(-1.0, 1.0)
            q2 = torch.min(torch.stack([c(x2, a2) for c in self.critics_targ]), dim=0).values
            y = r + cfg.gamma * q2.float()
            if cfg.clip_target_q:
                y = y.clamp(self.q_low, self.q_high)
        qs = [c(x, u) for c in self.critics]
        critic_loss = sum(F.mse_loss(q, y) for q in qs)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        out = {"critic_loss": float(critic_loss.detach()) / len(qs), "q_mean": float(qs[0].detach().mean())}
        self.updates += 1
        if not cfg.twin_critics or self.updates % cfg.policy_delay == 0:
            pi = self.actor(x)
            actor_loss = -self.critics[0](x, pi).mean() + cfg.action_l2 * pi.float().pow(2).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_opt.step()
            out["actor_loss"] = float(actor_loss.detach())
        if self.updates % cfg.target_update_every == 0:
            self.soft_update()
        return out

    @torch.no_grad()
    def soft_update(self) -> None:
        """target <- polyak * target + (1 - polyak) * online, for actor and critics."""
        p = self.cfg.polyak
        for net, targ in [(self.actor, self.actor_targ), *zip(self.critics, self.critics_targ)]:
            for a, b in zip(net.parameters(), targ.parameters()):
                b.mul_(p).add_(a, alpha=1.0 - p)

    # ------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(), "actor_targ": self.actor_targ.state_dict(),
            "critics": [c.state_dict() for c in self.critics],
            "critics_targ": [c.state_dict() for c in self.critics_targ],
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "inputs": self.inputs.state_dict(), "updates": self.updates,
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output; a state with other inputs is a ``ValueError``.

        The optimisers take their moments from ``d`` and their learning rates from this agent's
        config (``cfg.actor_lr``, ``cfg.critic_lr``): ``torch.optim.Optimizer.load_state_dict``
        would restore the saved run's rates too, so a warm start or a resume with ``--set
        actor_lr=...`` trained at the old rate (before session 25).
        """
        saved_relative = bool(d["inputs"].get("relative_quat", False))
        if saved_relative != self.inputs.relative_quat:
            raise ValueError(f"checkpoint inputs have relative_quat={saved_relative}, this run "
                             f"relative_quat={self.inputs.relative_quat}: the networks' input sizes differ")
        self.actor.load_state_dict(d["actor"])
        self.actor_targ.load_state_dict(d["actor_targ"])
        for c, s in zip(self.critics, d["critics"]):
            c.load_state_dict(s)
        for c, s in zip(self.critics_targ, d["critics_targ"]):
            c.load_state_dict(s)
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        for opt, lr in ((self.actor_opt, self.cfg.actor_lr), (self.critic_opt, self.cfg.critic_lr)):
            for group in opt.param_groups:
                group["lr"] = lr
        self.inputs.load_state_dict(d["inputs"])
        self.updates = int(d["updates"])

    def actor_payload(self) -> dict:
        """What a rollout worker or the policy node needs: actor weights (numpy) + normaliser."""
        return {"actor": {k: v.numpy().copy() for k, v in self.actor.state_dict().items()},
                "inputs": self.inputs.state_dict(), "updates": self.updates}
