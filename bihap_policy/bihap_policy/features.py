"""Policy inputs: the 68 (or 72) values the trainer and the policy node both build, and their normaliser.

Input = [observation 61, goal 7] (Gymnasium-Robotics order, see :mod:`bihap_sim.hand_sim`),
raw values clipped to +-clip_obs, then normalised by running mean/std and clipped to
+-norm_clip. With ``relative_quat`` (runs from session 18 on that ask for it) four more values
follow: the goal-relative quaternion ``q_g * conj(q_c)`` (w, x, y, z; unit-free, in [-1, 1], not
normalised): twice its half angle ``atan2(|v|, w)`` is how far the cube still has to turn
(up to 2*pi) and its axis says which way (see :func:`relative_quat`).

Quaternions are passed as they are (``canonical_quats=False``, runs from session 3 on): the upstream
task's success test is sign-sensitive (a cube whose quaternion's w turned negative is 2*pi from a w
>= 0 goal), so the policy must see the sign. Policies trained before made both quaternions canonical
(w >= 0); their normaliser state has no ``canonical_quats`` key and loads as ``True``.
"""
from __future__ import annotations

import numpy as np

OBS_SIZE = 61
GOAL_SIZE = 7
INPUT_SIZE = OBS_SIZE + GOAL_SIZE
#: Length of the optional goal-relative quaternion feature.
RELATIVE_SIZE = 4
OBS_QUAT = slice(57, 61)
_GOAL_QUAT = slice(3, 7)


def canonical_obs(obs: np.ndarray) -> np.ndarray:
    """Copy of (..., 61) observations with the object quaternion flipped to w >= 0."""
    o = np.array(obs, dtype=np.float64, copy=True)
    q = o[..., OBS_QUAT]
    q[q[..., 0] < 0] *= -1.0
    return o


def canonical_goal(goal: np.ndarray) -> np.ndarray:
    """Copy of (..., 7) goals with the quaternion flipped to w >= 0."""
    g = np.array(goal, dtype=np.float64, copy=True)
    q = g[..., _GOAL_QUAT]
    q[q[..., 0] < 0] *= -1.0
    return g


def relative_quat(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal-relative quaternion ``q_g * conj(q_c)`` (..., 4), wxyz, of raw observations and goals.

    ``q_c`` is the cube's quaternion (observation 57:61), ``q_g`` the goal's (goal 3:7), both as
    they are (signs kept). Its w is Gymnasium-Robotics' success quantity: the upstream rotation
    distance is ``2 * arccos(w)``, in [0, 2*pi]. For the RotateZ task it is
    ``(cos(d/2), 0, 0, sin(d/2))`` with ``d`` the signed rotation (rad) still to make about z, so
    one value pair tells an MLP which way and how far, which it would otherwise have to learn as a
    product of the two raw quaternions.
    """
    qc = np.asarray(obs, dtype=np.float64)[..., OBS_QUAT]
    qg = np.asarray(goal, dtype=np.float64)[..., _GOAL_QUAT]
    return np.stack(quat_mul_conj_parts(qg, qc), axis=-1)


def quat_mul_conj_parts(qg, qc) -> tuple:
    """The (w, x, y, z) parts of ``qg * conj(qc)`` for (..., 4) wxyz quaternions, each (...).

    Indexing and arithmetic only, so numpy arrays and torch tensors both work (the SB3 extractor,
    :mod:`bihap_policy.sb3_inputs`, stacks them with torch); callers stack the four parts.
    """
    w1, x1, y1, z1 = qg[..., 0], qg[..., 1], qg[..., 2], qg[..., 3]
    w2, x2, y2, z2 = qc[..., 0], -qc[..., 1], -qc[..., 2], -qc[..., 3]
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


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
    """Raw (obs 61, goal 7) -> normalised policy input (68 values, 72 with ``relative_quat``).

    Args:
        clip_obs: raw values are clipped to +-clip_obs before normalisation.
        eps: lower bound of the normalisers' standard deviation.
        clip_range: normalised values are clipped to +-clip_range.
        canonical_quats: flip both quaternions to w >= 0 first (policies before session 3).
        relative_quat: append :func:`relative_quat` of the raw inputs (4 values).
    """

    def __init__(self, clip_obs: float = 200.0, eps: float = 0.01, clip_range: float = 5.0,
                 canonical_quats: bool = False, relative_quat: bool = False) -> None:
        self.clip_obs = clip_obs
        self.canonical_quats = canonical_quats
        self.relative_quat = relative_quat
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

    @property
    def size(self) -> int:
        """Length of one policy input: 68, or 72 with ``relative_quat``."""
        return INPUT_SIZE + (RELATIVE_SIZE if self.relative_quat else 0)

    def __call__(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Normalised inputs (..., :attr:`size`) as float32."""
        o, g = self._raw(obs, goal)
        parts = [self.obs_norm.normalize(o), self.goal_norm.normalize(g)]
        if self.relative_quat:
            parts.append(relative_quat(o, g))
        return np.concatenate(parts, axis=-1).astype(np.float32)

    def state_dict(self) -> dict:
        return {"clip_obs": self.clip_obs, "canonical_quats": self.canonical_quats,
                "relative_quat": self.relative_quat,
                "obs": self.obs_norm.state_dict(), "goal": self.goal_norm.state_dict()}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output (states saved before ``relative_quat`` load without it)."""
        self.clip_obs = float(d["clip_obs"])
        self.canonical_quats = bool(d.get("canonical_quats", True))
        self.relative_quat = bool(d.get("relative_quat", False))
        self.obs_norm.load_state_dict(d["obs"])
        self.goal_norm.load_state_dict(d["goal"])
