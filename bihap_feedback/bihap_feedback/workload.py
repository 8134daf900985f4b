"""Operator-workload estimate and its mapping to thresholds and gains (no ROS imports).

Paper Eq. (1):  l_t = sigmoid(w . (lam * phi_{t-1} + (1 - lam) * phi_t))  with
phi = [|e|, |de/dt|, |tau|, |alpha|, |sigma|], w >= 0, lam in [0, 1).

Our reading, every choice a parameter of :class:`~bihap_feedback.params.FeedbackParams`:

* tau, alpha and sigma in phi_t are what the operator feels now, i.e. the torque
  (N·m), vibration amplitude and success indicator (1 when the state was REACHED)
  delivered at the previous step; e and de/dt are the current ones.
* a bias b is subtracted inside the logistic. With w, phi >= 0 the paper's l_t is
  always >= 0.5; the bias lets a quiet task read as low workload.
* monotone linear mapping around the paper's values at a reference workload l_ref:
  theta(l) = theta * (1 - kappa_theta * (l - l_ref))   (higher workload: tighter)
  K(l)     = K     * (1 + kappa_K     * (l - l_ref))   (higher workload: stiffer)
  B(l)     = B     * (1 + kappa_K     * (l - l_ref))
  ``validate()`` keeps both factors positive for every l in (0, 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import FeedbackParams

__all__ = ["AdaptedParams", "WorkloadEstimator", "adapt", "logistic"]


def logistic(x: float) -> float:
    """Numerically safe logistic function 1 / (1 + exp(-x)), in [0, 1]."""
    if x >= 0.0:
        return 1.0 / (1.0 + math.exp(-x))
    z = math.exp(x)
    return z / (1.0 + z)


@dataclass(frozen=True)
class AdaptedParams:
    """Thresholds (rad) and gains (N·m/rad, N·m·s/rad) in force at one workload."""

    theta_s: float
    theta_n: float
    stiffness: float
    damping: float


def adapt(params: FeedbackParams, workload: float) -> AdaptedParams:
    """Thresholds and gains for ``workload`` in [0, 1] (clamped), monotone in it."""
    ell = min(max(workload, 0.0), 1.0)
    d = ell - params.workload_reference
    theta_factor = 1.0 - params.threshold_adaptation * d
    gain_factor = 1.0 + params.gain_adaptation * d
    return AdaptedParams(
        theta_s=params.theta_s * theta_factor,
        theta_n=params.theta_n * theta_factor,
        stiffness=params.stiffness * gain_factor,
        damping=params.damping * gain_factor,
    )


class WorkloadEstimator:
    """Eq. (1) with a bias; keeps phi_{t-1}."""

    def __init__(self) -> None:
        self._phi_prev: tuple[float, float, float, float, float] | None = None
        self.workload = float("nan")

    def reset(self) -> None:
        """Forget phi_{t-1}."""
        self._phi_prev = None
        self.workload = float("nan")

    def update(
        self,
        params: FeedbackParams,
        error: float,
        error_rate: float,
        torque: float,
        vibration: float,
        success: bool,
    ) -> float:
        """Return l_t in [0, 1] from the current sample (SI units) and phi_{t-1}."""
        phi = (abs(error), abs(error_rate), abs(torque), abs(vibration), 1.0 if success else 0.0)
        prev = phi if self._phi_prev is None else self._phi_prev
        lam = params.workload_smoothing
        w = (
            params.workload_weight_error,
            params.workload_weight_error_rate,
            params.workload_weight_torque,
            params.workload_weight_vibration,
            params.workload_weight_success,
        )
        x = sum(wi * (lam * p0 + (1.0 - lam) * p1) for wi, p0, p1 in zip(w, prev, phi))
        self._phi_prev = phi
        self.workload = logistic(x - params.workload_bias)
        return self.workload
