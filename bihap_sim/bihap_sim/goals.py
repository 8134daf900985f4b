"""Goal-yaw schedules for the rotate-about-z task.

A schedule maps a control-step index k (0, 1, ...) to a goal yaw (rad). Time base: one
control step = 0.04 s. Schedules are sampled by :func:`sample_schedule` from a seeded
``numpy.random.Generator`` so an episode's goals are reproducible.

Distributions (``goal_mode``):
- ``uniform``: the standard RotateZ task, a constant goal uniform in [-pi, pi).
- ``offset``: a constant goal at the initial yaw + U[-max_offset, max_offset].
- ``sine``: initial yaw + A sin(w k), A ~ U[0.1, 0.6] rad, w ~ U[0.03, 0.12] rad/step
  (covers the paper's Table I tests).
- ``square``: initial yaw + A sgn(sin(w k)), A ~ U[0.1, 0.6] rad, w ~ U[0.05, 0.15] rad/step
  (covers Table II).
- ``mixed``: one of the above per episode with probabilities ``MIXED_WEIGHTS``.
- ``external``: the goal is set from outside (the ROS node, EF_t); constant until changed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GOAL_MODES = ("uniform", "offset", "sine", "square", "mixed", "external")
MIXED_WEIGHTS = {"uniform": 0.6, "offset": 0.1, "sine": 0.15, "square": 0.15}


WAVEFORM_KINDS = ("sine", "square")


def waveform(kind: str, arg: float) -> float:
    """The unit waveform at phase ``arg`` (rad): ``sin(arg)`` or ``sgn(sin(arg))`` (0 at the zeros).

    The one formula of the paper's references: goal yaws (Tables I, II: θ = c + A·shape(ω k)),
    the reference generator's EF_t and the device's reference torques (Tables IV, V: A·shape(ω t)).
    """
    s = math.sin(arg)
    if kind == "sine":
        return s
    if kind == "square":
        return 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
    raise ValueError(f"unknown waveform {kind!r} (one of {', '.join(WAVEFORM_KINDS)})")


@dataclass(frozen=True)
class GoalSchedule:
    """A goal yaw trajectory theta(k) = centre + amplitude * shape(omega * k + phase) (rad).

    Attributes:
        kind: ``constant``, ``sine`` or ``square``.
        centre: yaw the waveform is centred on (rad).
        amplitude: waveform amplitude (rad); unused for ``constant``.
        omega: angular frequency (rad per control step).
        phase: phase offset (rad).
    """

    kind: str
    centre: float
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def yaw(self, k: int) -> float:
        """Goal yaw (rad, unwrapped) at control step ``k``."""
        if self.kind == "constant":
            return self.centre
        if self.kind in WAVEFORM_KINDS:
            return self.centre + self.amplitude * waveform(self.kind, self.omega * k + self.phase)
        raise ValueError(f"unknown schedule kind {self.kind!r}")


def sample_schedule(
    mode: str, rng: np.random.Generator, initial_yaw: float, *, max_offset: float = 0.6
) -> GoalSchedule:
    """Draw one episode's goal schedule for ``mode`` (see module docstring)."""
    if mode == "mixed":
        names = list(MIXED_WEIGHTS)
        probs = np.array([MIXED_WEIGHTS[n] for n in names])
        mode = names[int(rng.choice(len(names), p=probs / probs.sum()))]
    if mode == "uniform":
        return GoalSchedule("constant", float(rng.uniform(-np.pi, np.pi)))
    if mode == "offset":
        return GoalSchedule("constant", initial_yaw + float(rng.uniform(-max_offset, max_offset)))
    if mode == "sine":
        return GoalSchedule(
            "sine", initial_yaw, float(rng.uniform(0.1, 0.6)), float(rng.uniform(0.03, 0.12)),
            float(rng.choice([0.0, np.pi])),
        )
    if mode == "square":
        return GoalSchedule(
            "square", initial_yaw, float(rng.uniform(0.1, 0.6)), float(rng.uniform(0.05, 0.15)),
            float(rng.choice([0.0, np.pi])),
        )
    if mode == "external":
        return GoalSchedule("constant", initial_yaw)
    raise ValueError(f"goal_mode must be one of {GOAL_MODES}, got {mode!r}")
