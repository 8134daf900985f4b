"""SimpleFOC's velocity-loop building blocks, ported line for line (rclpy-free).

Arduino-FOC ``src/common/pid.cpp`` and ``src/common/lowpass_filter.cpp``: the firmware
of the Bi-Hap device runs these with the paper's gains (P = 0.2, I = 20, D = 0,
``output_ramp`` = 1000 V/s, ``LPF_velocity.Tf`` = 0.01 s, ``voltage_limit`` = 6 V).
Differences from the C++: the sample time is passed in (the library measures it with
``micros()``), and arithmetic is float64 instead of float32.
"""

from __future__ import annotations

from dataclasses import dataclass, field


def constrain(value: float, low: float, high: float) -> float:
    """SimpleFOC's ``_constrain``: clamp ``value`` to [low, high]."""
    return low if value < low else high if value > high else value


@dataclass
class PIDController:
    """SimpleFOC ``PIDController``.

    u(k) = P e(k) + I_k + D (e(k) - e(k-1)) / Ts, with the Tustin integral
    I_k = clamp(I_{k-1} + I Ts/2 (e(k) + e(k-1)), +-limit), output clamped to +-limit, then
    rate-limited to ``output_ramp`` (units/s; 0 disables the ramp).

    Attributes (units for the velocity loop in voltage mode):
        P: V/(rad/s). I: V/rad. D: V*s/rad. output_ramp: V/s. limit: V.
    """

    P: float
    I: float  # noqa: E741 - SimpleFOC names the gains P, I, D
    D: float
    output_ramp: float
    limit: float
    integral_prev: float = field(default=0.0, init=False)
    error_prev: float = field(default=0.0, init=False)
    output_prev: float = field(default=0.0, init=False)

    def __call__(self, error: float, Ts: float) -> float:
        """One controller update for tracking ``error`` after ``Ts`` seconds; returns the output."""
        if Ts <= 0.0 or Ts > 0.5:  # the library's guard against micros() overflow
            Ts = 1e-3
        proportional = self.P * error
        integral = self.integral_prev + self.I * Ts * 0.5 * (error + self.error_prev)
        integral = constrain(integral, -self.limit, self.limit)
        derivative = self.D * (error - self.error_prev) / Ts
        output = constrain(proportional + integral + derivative, -self.limit, self.limit)
        if self.output_ramp > 0.0:
            output_rate = (output - self.output_prev) / Ts
            if output_rate > self.output_ramp:
                output = self.output_prev + self.output_ramp * Ts
            elif output_rate < -self.output_ramp:
                output = self.output_prev - self.output_ramp * Ts
        self.integral_prev = integral
        self.output_prev = output
        self.error_prev = error
        return output

    def reset(self) -> None:
        """SimpleFOC ``PIDController::reset``: zero the integral, error and output memory."""
        self.integral_prev = 0.0
        self.error_prev = 0.0
        self.output_prev = 0.0


@dataclass
class LowPassFilter:
    """SimpleFOC ``LowPassFilter``: y = alpha y_prev + (1 - alpha) x, alpha = Tf / (Tf + dt).

    Tf: time constant, s. As in the library, a gap longer than 0.3 s resets the filter to
    the input, and a non-positive dt is taken as 1 ms.
    """

    Tf: float
    y_prev: float = field(default=0.0, init=False)

    def __call__(self, x: float, dt: float) -> float:
        """Filter one sample ``x`` taken ``dt`` seconds after the previous one."""
        if dt < 0.0:
            dt = 1e-3
        elif dt > 0.3:
            self.y_prev = x
            return x
        alpha = self.Tf / (self.Tf + dt)
        y = alpha * self.y_prev + (1.0 - alpha) * x
        self.y_prev = y
        return y

    def reset(self, value: float = 0.0) -> None:
        """Set the filter state to ``value``."""
        self.y_prev = value
