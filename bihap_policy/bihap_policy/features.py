"""Policy inputs: the 68 values the trainer and the policy node both build, and their normaliser.

Input = [observation 61, goal 7] (Gymnasium-Robotics order, see :mod:`bihap_sim.hand_sim`),
raw values clipped to +-clip_obs, then normalised by running mean/std and clipped to
+-norm_clip. Quaternions are passed as they are (``canonical_quats=False``, runs from session 3
on): the upstream task's success test is sign-sensitive (a cube whose quaternion's w turned
negative is 2*pi from a w >= 0 goal), so the policy must see the sign. Policies trained before
made both quaternions canonical (w >= 0); their normaliser state has no ``canonical_quats`` key
and loads as ``True``.
"""
from __future__ import annotations

import numpy as np

OBS_SIZE = 61
GOAL_SIZE = 7
INPUT_SIZE = OBS_SIZE + GOAL_SIZE
_OBS_QUAT = slice(57, 61)
_GOAL_QUAT = slice(3, 7)


def canonical_obs(obs: np.ndarray) -> np.ndarray:
    """Copy of (..., 61) observations with the object quaternion flipped to w >= 0."""
    o = np.array(obs, dtype=np.float64, copy=True)
    q = o[..., _OBS_QUAT]
    q[q[..., 0] < 0] *= -1.0
    return o


def canonical_goal(goal: np.ndarray) -> np.ndarray:
    """Copy of (..., 7) goals with the quaternion flipped to w >= 0."""
    g = np.array(goal, dtype=np.float64, copy=True)
    q = g[..., _GOAL_QUAT]
    q[q[..., 0] < 0] *= -1.0
    return g


class RunningNormalizer:
    """Running mean/std over feature vectors (float64 sums; baselines' Normalizer without MPI).

    Args:
        size: feature length.
        eps: lower bound of the standard deviation.
        clip_range: normalised values are clipped to +-clip_range.
    """

    def __init__(self, size: int, eps: float = 0.01, clip_range: float = 5.0) -> None:
        self.size, self.eps, self.clip_range = size, eps, clip_range
        self.sum = np.zeros(size)
        self.sumsq = np.zeros(size)
        self.count = 0.0
        self.mean = np.zeros(size)
        self.std = np.ones(size)

    def update(self, x: np.ndarray) -> None:
        """Add samples ``x`` of shape (N, size) and refresh mean/std."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.size)
        self.sum += x.sum(axis=0)
        self.sumsq += np.square(x).sum(axis=0)
        self.count += x.shape[0]
        self.mean = self.sum / self.count
        var = np.maximum(self.eps ** 2, self.sumsq / self.count - np.square(self.mean))
        self.std = np.sqrt(var)

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """(x - mean) / std, clipped to +-clip_range."""
        return np.clip((x - self.mean) / self.std, -self.clip_range, self.clip_range)

    def state_dict(self) -> dict:
        return {"size": self.size, "eps": self.eps, "clip_range": self.clip_range, "sum": self.sum.copy(),
                "sumsq": self.sumsq.copy(), "count": self.count, "mean": self.mean.copy(), "std": self.std.copy()}

    def load_state_dict(self, d: dict) -> None:
        self.size, self.eps, self.clip_range = int(d["size"]), float(d["eps"]), float(d["clip_range"])
        self.sum, self.sumsq = np.asarray(d["sum"], float), np.asarray(d["sumsq"], float)
        self.count = float(d["count"])
        self.mean, self.std = np.asarray(d["mean"], float), np.asarray(d["std"], float)


class InputPipeline:
    """Raw (obs 61, goal 7) -> normalised 68-value policy input; holds both normalisers."""

    def __init__(self, clip_obs: float = 200.0, eps: float = 0.01, clip_range: float = 5.0,
                 canonical_quats: bool = False) -> None:
        self.clip_obs = clip_obs
        self.canonical_quats = canonical_quats
        self.obs_norm = RunningNormalizer(OBS_SIZE, eps, clip_range)
        self.goal_norm = RunningNormalizer(GOAL_SIZE, eps, clip_range)

    def _raw(self, obs: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clipped raw inputs (quaternions made canonical for old policies)."""
        if self.canonical_quats:
            obs, goal = canonical_obs(obs), canonical_goal(goal)
        return np.clip(obs, -self.clip_obs, self.clip_obs), np.clip(goal, -self.clip_obs, self.clip_obs)

    def update(self, obs: np.ndarray, goal: np.ndarray) -> None:
        """Update the statistics with raw (N, 61) observations and (N, 7) goals."""
        o, g = self._raw(obs, goal)
        self.obs_norm.update(o)
        self.goal_norm.update(g)

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Normalised inputs (..., 68) as float32."""
        o, g = self._raw(obs, goal)
        return np.concatenate([self.obs_norm.normalize(o), self.goal_norm.normalize(g)], axis=-1).astype(np.float32)

    def state_dict(self) -> dict:
        return {"clip_obs": self.clip_obs, "canonical_quats": self.canonical_quats,
                "obs": self.obs_norm.state_dict(), "goal": self.goal_norm.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        self.clip_obs = float(d["clip_obs"])
        self.canonical_quats = bool(d.get("canonical_quats", True))
        self.obs_norm.load_state_dict(d["obs"])
        self.goal_norm.load_state_dict(d["goal"])
