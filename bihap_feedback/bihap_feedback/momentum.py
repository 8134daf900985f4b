"""Momentum budget of the flywheel device (no ROS imports).

The device renders torque as the reaction to flywheel acceleration,
tau = -J * domega/dt (DESIGN.md; omega is the flywheel speed about the same z
axis, rad/s). A torque tau > 0 therefore drives omega down, tau < 0 drives it up,
and a sustained torque saturates the wheel: at the paper's J = 4.8e-5 kg·m² a
0.03 N·m torque spends 300 rad/s in 0.48 s. Two stages keep the command inside
the budget; both only ever shrink |tau| and never flip its sign:

1. **Washout** (:class:`TorqueWashout`): a first-order high-pass on the saturated
   command with time constant T. A constant command decays as exp(-t/T), so a
   step of size tau_0 costs at most J^-1 * tau_0 * T of wheel speed; changes of
   the command are rendered in full. The high-pass output is clipped to lie
   between 0 and the input, so a command that drops to zero (REACHED, NEAR, ...)
   gives zero torque at once, not the opposite-sign kick of a plain high-pass.

2. **Speed taper** (:func:`momentum_scale`): with the measured flywheel speed
   omega, the speed the wheel would reach in the direction the torque pushes it,
   after ``momentum_lookahead`` seconds of the torque,
       u = (-sign(tau) * omega + |tau| * T_la / J) / omega_max,
   scales the torque by 1 for u <= s0, linearly down to 0 at u = 1, and 0 beyond
   (s0 = ``momentum_soft_fraction``). Torque that slows the wheel (desaturates it)
   is never reduced. Without telemetry (omega unknown) the scale is 1 and only the
   washout protects the wheel.
"""

from __future__ import annotations

import math

from .params import FeedbackParams

__all__ = ["TorqueWashout", "momentum_scale"]


class TorqueWashout:
    """Clipped first-order high-pass of a torque command (N·m) on time stamps (s)."""

    def __init__(self) -> None:
        self._sustained = 0.0  # low-pass of the command: its sustained part (N·m)
        self._t: float | None = None

    @property
    def sustained(self) -> float:
        """The low-passed (sustained) part of the command (N·m)."""
        return self._sustained

    def reset(self) -> None:
        """Forget the sustained part."""
        self._sustained = 0.0
        self._t = None

    def step(self, torque: float, t: float, time_constant: float) -> float:
        """Return the washed-out torque for the command ``torque`` at time ``t``.

        ``time_constant`` <= 0 disables the washout (the input is returned).
        Time going backwards restarts the filter.
        """
        if time_constant <= 0.0:
            self._sustained = 0.0
            self._t = t
            return torque
        if self._t is None or t < self._t:
            self._sustained = 0.0
            dt = 0.0
        else:
            dt = t - self._t
        self._t = t
        out = torque - self._sustained
        # Clip into [min(0, torque), max(0, torque)]: same sign, never larger.
        if torque >= 0.0:
            out = min(max(out, 0.0), torque)
        else:
            out = max(min(out, 0.0), torque)
        if dt > 0.0:
            a = -math.expm1(-dt / time_constant)  # 1 - exp(-dt/T), exact for a ZOH input
            self._sustained += a * (torque - self._sustained)
        return out


def momentum_scale(torque: float, flywheel_speed: float | None, params: FeedbackParams) -> float:
    """Scale in [0, 1] for ``torque`` (N·m) given the flywheel speed (rad/s) or None."""
    if flywheel_speed is None or torque == 0.0:
        return 1.0
    push_dir = -1.0 if torque > 0.0 else 1.0  # tau = -J domega/dt
    omega_max = params.flywheel_speed_limit
    predicted = push_dir * flywheel_speed + abs(torque) * params.momentum_lookahead / params.flywheel_inertia
    u = predicted / omega_max
    s0 = params.momentum_soft_fraction
    if u <= s0:
        return 1.0
    if u >= 1.0:
        return 0.0
    return (1.0 - u) / (1.0 - s0)
