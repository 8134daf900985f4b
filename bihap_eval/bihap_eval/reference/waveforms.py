"""Reference goal trajectories for the end-effect target EF_t (rclpy-free core).

The paper's policy tests (section IV-A, ``shared/PAPER.md``) drive the object yaw
about z with

* sine:   θ(t) = A · sin(ω τ + φ) + θ₀
* square: θ(t) = A · sgn(sin(ω τ + φ)) + θ₀

plus two shapes that are handy for tests and experiments:

* constant: θ(t) = A + θ₀
* step:     θ(t) = θ₀ for t < t_step, A + θ₀ from t_step on

τ is the time in the chosen *time base*: ``"second"`` → τ = t (ω in rad/s);
``"step"`` → τ = t / Δt with the control period Δt (default 0.04 s), i.e. ω in rad
per control step. The paper does not name the unit of ω; per control step is the
reading that fits its latencies, so it is the default, and every report must say
which one it used. τ is continuous (not floored), so at the control instants
t = kΔt it equals the step index k exactly.

Angles are in rad (REP-103: yaw counter-clockwise positive seen from above), times
in s. ``sgn(0) = 0`` as in the formula (the square wave is 0 exactly at its edges).
Quaternions of these yaws (and back) are :mod:`bihap_common.angles`'.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bihap_eval import paper
from bihap_sim.goals import waveform
from bihap_sim.hand_sim import CONTROL_DT

#: Waveform names accepted by :class:`ReferenceConfig`.
WAVEFORMS: tuple[str, ...] = ("sine", "square", "constant", "step")
#: Time bases: ω per control step, or per second.
TIME_BASES: tuple[str, ...] = ("step", "second")
#: The simulator's control period (s): 20 MuJoCo substeps of 2 ms (:data:`bihap_sim.hand_sim.CONTROL_DT`).
CONTROL_PERIOD = CONTROL_DT

#: The paper's policy tests (Tables I, II): (A rad, ω) of each condition (:mod:`bihap_eval.paper`).
PAPER_POLICY_SINE = paper.POLICY_SINE
PAPER_POLICY_SQUARE = paper.POLICY_SQUARE


class ReferenceConfigError(ValueError):
    """An invalid reference configuration (the message names the field)."""


def _finite(name: str, value: Any) -> float:
    """``value`` as a finite float, else ReferenceConfigError."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ReferenceConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ReferenceConfigError(f"{name} must be finite, got {value!r}")
    return number


@dataclass(frozen=True)
class ReferenceConfig:
    """One reference trajectory θ(t) (see the module docstring for the formulas)."""

    waveform: str = "sine"  #: one of WAVEFORMS
    amplitude: float = 0.25  #: A (rad)
    omega: float = 0.1  #: ω (rad per control step or rad/s, see time_base)
    time_base: str = "step"  #: "step" (ω per control step) or "second" (ω in rad/s)
    control_period: float = CONTROL_PERIOD  #: Δt (s), used when time_base == "step"
    phase: float = 0.0  #: φ (rad), added to ω τ
    offset: float = 0.0  #: θ₀ (rad), added to the output
    step_time: float = 0.0  #: t_step (s) of the "step" waveform

    def __post_init__(self) -> None:
        if self.waveform not in WAVEFORMS:
            raise ReferenceConfigError(f"waveform must be one of {WAVEFORMS}, got {self.waveform!r}")
        if self.time_base not in TIME_BASES:
            raise ReferenceConfigError(f"time_base must be one of {TIME_BASES}, got {self.time_base!r}")
        for name in ("amplitude", "omega", "phase", "offset", "step_time", "control_period"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.control_period <= 0.0:
            raise ReferenceConfigError(f"control_period must be > 0 s, got {self.control_period!r}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "ReferenceConfig":
        """Build from a mapping (e.g. ROS parameters); unknown keys are ignored."""
        known = {k: values[k] for k in cls.__dataclass_fields__ if k in values}
        return cls(**known)

    def with_(self, **changes: Any) -> "ReferenceConfig":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (for reports and bag metadata)."""
        return asdict(self)

    @property
    def omega_rad_per_s(self) -> float:
        """ω converted to rad/s."""
        return self.omega / self.control_period if self.time_base == "step" else self.omega

    @property
    def period(self) -> float:
        """Period of the sine/square wave (s); ``inf`` when ω = 0 or not periodic."""
        w = abs(self.omega_rad_per_s)
        if self.waveform not in ("sine", "square") or w == 0.0:
            return math.inf
        return 2.0 * math.pi / w

    def describe(self) -> str:
        """One line such as ``sine A=0.25 rad, ω=0.1 rad/step (Δt=0.04 s)``."""
        unit = f"rad/step (Δt={self.control_period:g} s)" if self.time_base == "step" else "rad/s"
        text = f"{self.waveform} A={self.amplitude:g} rad"
        if self.waveform in ("sine", "square"):
            text += f", ω={self.omega:g} {unit}"
            if self.phase:
                text += f", φ={self.phase:g} rad"
        if self.waveform == "step":
            text += f", t_step={self.step_time:g} s"
        if self.offset:
            text += f", offset={self.offset:g} rad"
        return text


#: :func:`bihap_sim.goals.waveform` over arrays (NaN phases stay NaN).
_unit_waveform = np.vectorize(waveform, otypes=[np.float64])


def reference_yaw(t: ArrayLike, config: ReferenceConfig) -> NDArray[np.float64] | float:
    """θ(t) in rad for time(s) ``t`` in s since the reference's origin.

    Scalar in → float out; array in → array out. Non-finite times give NaN.
    """
    t_arr = np.asarray(t, dtype=np.float64)
    tau = t_arr / config.control_period if config.time_base == "step" else t_arr
    if config.waveform in ("sine", "square"):
        arg = config.omega * tau + config.phase
        y = config.amplitude * _unit_waveform(config.waveform, np.where(np.isfinite(arg), arg, 0.0))
    elif config.waveform == "constant":
        y = np.full_like(t_arr, config.amplitude)
    else:  # step
        y = np.where(t_arr >= config.step_time, config.amplitude, 0.0)
    y = y + config.offset
    y = np.where(np.isfinite(t_arr), y, np.nan)
    return float(y) if y.ndim == 0 else y
