"""Episode replay buffer with hindsight 'future' relabelling (Andrychowicz et al. 2017).

Episodes of fixed length T are stored whole: observations (T+1, 61), achieved goals
(T+1, 7), desired goals (T, 7) and actions (T, 20), as float32. A sampled transition at step t
keeps its goal with probability 1/(1+k) and otherwise takes the achieved goal of a uniformly
chosen future step t' in (t, T]. Rewards are recomputed from the (relabelled) goals with the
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
    """

    def __init__(self, capacity: int, T: int, obs_size: int, goal_size: int, act_size: int,
                 replay_k: int, reward_fn: RewardFn) -> None:
        self.capacity, self.T = capacity, T
        self.obs = np.zeros((capacity, T + 1, obs_size), np.float32)
        self.ag = np.zeros((capacity, T + 1, goal_size), np.float32)
        self.g = np.zeros((capacity, T, goal_size), np.float32)
        self.u = np.zeros((capacity, T, act_size), np.float32)
        self.future_p = 1.0 - 1.0 / (1.0 + replay_k)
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
        future = t + 1 + (rng.uniform(size=T) * (T - t)).astype(int)
        g[her] = ep_data.ag[future[her]]
        return ep_data.obs[:T], g

    def _transitions(self, ep: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> Batch:
        n = ep.shape[0]
        g = self.g[ep, t].copy()
        her = rng.uniform(size=n) < self.future_p
        future = t + 1 + (rng.uniform(size=n) * (self.T - t)).astype(int)
        g[her] = self.ag[ep[her], future[her]]
        r = self.reward_fn(self.ag[ep, t + 1], g).astype(np.float32)
        return Batch(self.obs[ep, t], g, self.u[ep, t], r, self.obs[ep, t + 1])
