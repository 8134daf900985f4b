"""Flywheel + BLDC physics of the Bi-Hap device (rclpy-free).

The motor is driven by SimpleFOC in *voltage torque mode*: the firmware sets the
q-axis voltage Uq and there is no current loop. The equivalent DC-motor model is

    L di/dt = Uq - R i - Ke w
    J dw/dt = Kt i - tau_f(w) - tau_g(theta) - J dW/dt   (w: wheel speed relative to the body)
    tau_f(w) = tau_c tanh(w / w_eps) + b w        (Coulomb, smoothed, + viscous)
    tau_g(theta) = c sin(n theta)                 (cogging: n detents a revolution; c = 0 by default)

and the torque the wheel puts on the body (what the hand and the rig's torque sensor
feel) is the reaction  tau_body = -(Kt i - tau_f - tau_g) = -J d(w + W)/dt, W the body's own
angular velocity about z (zero on the test rig).

Motor parameters are **assumptions** (the paper gives none beyond J): a 2804-class
gimbal motor, R = 5.0 ohm, Kt = Ke = 0.04 N*m/A (KV ~ 239 rpm/V), L = 2 mH, Coulomb
friction 1 mN*m, viscous 2e-6 N*m*s/rad, driven from the 12 V battery with SimpleFOC's
6 V voltage limit. With those the no-load speed at 6 V is 149 rad/s and the stall
torque 0.048 N*m.

The linear part (R, L, Ke, Kt, b) is discretised exactly (zero-order hold on Uq and on
the Coulomb/body terms over one step), so the step is stable at the firmware rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

FLYWHEEL_INERTIA = 4.8e-5
"""Flywheel inertia J, kg*m^2 (the paper: 55 mm, 128 g disc)."""


@dataclass(frozen=True)
class MotorParams:
    """Electrical and mechanical parameters of the flywheel drive (SI).

    inertia: J, kg*m^2. resistance: phase resistance R, ohm. inductance: L, H.
    kt: torque constant, N*m/A. ke: back-EMF constant, V*s/rad (= kt in SI).
    coulomb: Coulomb friction torque tau_c, N*m. viscous: viscous friction b, N*m*s/rad.
    coulomb_speed: smoothing speed w_eps of the Coulomb term, rad/s.
    cogging: amplitude c of the cogging (detent) torque c*sin(n*theta) on the rotor, N*m (0: none).
    cogging_periods: its periods n per revolution of the rotor.
    supply_voltage: battery voltage, V. battery_resistance: internal resistance, ohm.
    """

    inertia: float = FLYWHEEL_INERTIA
    resistance: float = 5.0
    inductance: float = 2.0e-3
    kt: float = 0.04
    ke: float = 0.04
    coulomb: float = 1.0e-3
    viscous: float = 2.0e-6
    coulomb_speed: float = 0.5
    cogging: float = 0.0
    cogging_periods: int = 14
    supply_voltage: float = 12.2
    battery_resistance: float = 0.15

    def validate(self) -> None:
        """Raise ValueError when a parameter is non-physical."""
        for name in ("inertia", "resistance", "kt", "ke", "coulomb_speed", "supply_voltage"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"MotorParams.{name} must be finite and > 0, got {value}")
        if not (isinstance(self.cogging_periods, int) and self.cogging_periods >= 1):
            raise ValueError(f"MotorParams.cogging_periods must be an integer >= 1, got {self.cogging_periods}")
        for name in ("inductance", "coulomb", "viscous", "battery_resistance", "cogging"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"MotorParams.{name} must be finite and >= 0, got {value}")

    def friction(self, speed: float) -> float:
        """Friction torque opposing ``speed`` (rad/s), N*m."""
        return self.coulomb * math.tanh(speed / self.coulomb_speed) + self.viscous * speed

    def no_load_speed(self, voltage: float) -> float:
        """Steady speed at ``voltage`` with viscous friction only, rad/s."""
        return voltage * self.kt / (self.resistance * self.viscous + self.kt * self.ke)


@dataclass
class FlywheelMotor:
    """State and exact-discretisation integrator of the flywheel drive.

    State: ``speed`` (rad/s, relative to the body), ``current`` (A), ``angle`` (rad, unwrapped).
    After each :meth:`step`, ``body_torque`` is the mean reaction torque on the body over
    that step (N*m) and ``motor_torque`` the electromagnetic torque Kt*i at its end.
    """

    params: MotorParams = field(default_factory=MotorParams)
    speed: float = 0.0
    current: float = 0.0
    angle: float = 0.0
    body_torque: float = 0.0
    motor_torque: float = 0.0
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.params.validate()

    def _matrices(self, dt: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        key = round(dt * 1e9)
        if key not in self._cache:
            p = self.params
            if p.inductance > 0.0:
                # x = [i, w, theta]; u = [Uq, tau_ext]  (tau_ext: friction Coulomb part + body term)
                a = np.array([
                    [-p.resistance / p.inductance, -p.ke / p.inductance, 0.0],
                    [p.kt / p.inertia, -p.viscous / p.inertia, 0.0],
                    [0.0, 1.0, 0.0],
                ])
                b = np.array([[1.0 / p.inductance, 0.0], [0.0, -1.0 / p.inertia], [0.0, 0.0]])
            else:
                # current is algebraic: i = (Uq - Ke w) / R
                a = np.array([
                    [0.0, 0.0, 0.0],
                    [0.0, -(p.viscous + p.kt * p.ke / p.resistance) / p.inertia, 0.0],
                    [0.0, 1.0, 0.0],
                ])
                b = np.array([[0.0, 0.0], [p.kt / (p.resistance * p.inertia), -1.0 / p.inertia],
                              [0.0, 0.0]])
            n = a.shape[0]
            big = np.zeros((n + 2, n + 2))
            big[:n, :n] = a * dt
            big[:n, n:] = b * dt
            e = expm(big)
            self._cache[key] = (tuple(map(float, e[:n, :n].ravel())), tuple(map(float, e[:n, n:].ravel())))
        return self._cache[key]

    def step(self, voltage: float, dt: float, body_accel: float = 0.0) -> None:
        """Advance ``dt`` seconds with phase voltage ``voltage`` (V) held constant.

        body_accel: angular acceleration of the body about z imposed by the hand, rad/s^2
        (its inertial load on the wheel is -J*body_accel).
        """
        p = self.params
        phi, gamma = self._matrices(dt)
        tau_ext = p.coulomb * math.tanh(self.speed / p.coulomb_speed) + p.inertia * body_accel
        if p.cogging:
            tau_ext += p.cogging * math.sin(p.cogging_periods * self.angle)
        speed0 = self.speed
        i0, w0, th0 = self.current, self.speed, self.angle
        i1 = phi[0] * i0 + phi[1] * w0 + phi[2] * th0 + gamma[0] * voltage + gamma[1] * tau_ext
        w1 = phi[3] * i0 + phi[4] * w0 + phi[5] * th0 + gamma[2] * voltage + gamma[3] * tau_ext
        th1 = phi[6] * i0 + phi[7] * w0 + phi[8] * th0 + gamma[4] * voltage + gamma[5] * tau_ext
        if p.inductance > 0.0:
            self.current = i1
        else:
            self.current = (voltage - p.ke * w1) / p.resistance
        self.speed = w1
        self.angle = th1
        self.motor_torque = p.kt * self.current
        # reaction on the body: -J d(w + W)/dt, mean over the step
        self.body_torque = -p.inertia * ((self.speed - speed0) / dt + body_accel)

    def battery_voltage(self, voltage: float) -> float:
        """Battery terminal voltage while the driver applies ``voltage`` (V) at the present current."""
        p = self.params
        supply_current = abs(voltage * self.current) / p.supply_voltage
        return p.supply_voltage - p.battery_resistance * supply_current
