"""Episode replay buffer with hindsight 'future' relabelling (Andrychowicz et al. 2017).

Episodes of fixed length T are stored whole: observations (T+1, 61), achieved goals
(T+1, 7), desired goals (T, 7) and actions (T, 20), as float32. A sampled transition at step t
keeps its goal with probability 1/(1+k) and otherwise takes the achieved goal of a uniformly
chosen future step t' in (t, T] — or, for a share ``next_share`` of the relabelled ones, the
achieved goal of the next step t + 1 ("Next-Future", Özgür et al. 2025: one of the k relabellings
rewards the single step, a success by construction, which sharpens the critic near the goal;
``next_share = 1/k`` is the paper's one in k). Rewards are recomputed from the (relabelled) goals with the
environment's own ``compute_reward`` so training, relabelling and evaluation never disagree.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass
class Episode:
    """One rollout: obs (T+1, 61), ag (T+1, 7), g (T, 7), u (T, 20); float arrays."""

    obs: np.ndarray
    ag: np.ndarray
    g: np.ndarray
    u: np.ndarray

    @property
    def length(self) -> int:
        return int(self.u.shape[0])


@dataclass
class Batch:
    """Transitions: obs, goal, action, reward, next obs (numpy, float32/float64)."""

    obs: np.ndarray
    g: np.ndarray
    u: np.ndarray
    r: np.ndarray
    obs2: np.ndarray


class HerReplayBuffer:
    """Fixed-capacity ring buffer of episodes with 'future' relabelling.

    Args:
        capacity: number of episodes kept.
        T: steps per episode.
        obs_size, goal_size, act_size: array widths.
        replay_k: relabel probability is 1 - 1/(1 + replay_k).
        reward_fn: batch reward function ``(achieved_goal, desired_goal) -> reward``.
        next_share: share of the relabelled goals taken from the next step (t + 1) instead of a
            uniformly chosen future step, in [0, 1] (0: plain 'future').
    """

    def __init__(self, capacity: int, T: int, obs_size: int, goal_size: int, act_size: int,
                 replay_k: int, reward_fn: RewardFn, next_share: float = 0.0) -> None:
        if not 0.0 <= next_share <= 1.0:
            raise ValueError(f"next_share must be in [0, 1], got {next_share}")
        self.capacity, self.T = capacity, T
        self.obs = np.zeros((capacity, T + 1, obs_size), np.float32)
        self.ag = np.zeros((capacity, T + 1, goal_size), np.float32)
        self.g = np.zeros((capacity, T, goal_size), np.float32)
        self.u = np.zeros((capacity, T, act_size), np.float32)
        self.future_p = 1.0 - 1.0 / (1.0 + replay_k)
        self.next_share = float(next_share)
        self.reward_fn = reward_fn
        self.size = 0
        self._next = 0

    def add(self, ep: Episode) -> None:
        """Store one episode (overwrites the oldest when full)."""
        if ep.length != self.T:
            raise ValueError(f"episode length {ep.length} != buffer T {self.T}")
        i = self._next
        self.obs[i], self.ag[i], self.g[i], self.u[i] = ep.obs, ep.ag, ep.g, ep.u
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Draw ``batch_size`` relabelled transitions uniformly over stored episodes and steps."""
        if self.size == 0:
            raise RuntimeError("sample() on an empty buffer")
        ep = rng.integers(0, self.size, batch_size)
        t = rng.integers(0, self.T, batch_size)
        return self._transitions(ep, t, rng)

    def relabelled(self, ep_data: Episode, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """All T (obs, goal) pairs of one episode with HER relabelling (for the normaliser)."""
        T = ep_data.length
        t = np.arange(T)
        g = ep_data.g.copy()
        her = rng.uniform(size=T) < self.future_p
        g[her] = ep_data.ag[self._relabel_steps(t, rng)[her]]
        return ep_data.obs[:T], g

    def _relabel_steps(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The step whose achieved goal relabels a transition at step ``t``: uniform in (t, T], or
        t + 1 for a share ``next_share`` (with ``next_share = 0`` no extra random draw: plain
        'future' samples exactly as before the option existed)."""
        future = t + 1 + (rng.uniform(size=t.shape[0]) * (self.T - t)).astype(int)
        if self.next_share <= 0.0:
            return future
        return np.where(rng.uniform(size=t.shape[0]) < self.next_share, t + 1, future)

    def _transitions(self, ep: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> Batch:
        n = ep.shape[0]
        g = self.g[ep, t].copy()
        her = rng.uniform(size=n) < self.future_p
        g[her] = self.ag[ep[her], self._relabel_steps(t, rng)[her]]
        r = self.reward_fn(self.ag[ep, t + 1], g).astype(np.float32)
        return Batch(self.obs[ep, t], g, self.u[ep, t], r, self.obs[ep, t + 1])
