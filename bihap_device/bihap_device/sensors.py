"""Sensor models of the emulated device (rclpy-free): encoder, IMU, rig torque sensor.

All parameters are assumptions, named here and in the package README:

* Encoder: 14-bit magnetic encoder (AS5048A class) on the motor shaft; SimpleFOC's
  velocity is the angle difference over the loop period, then ``LPF_velocity``.
* IMU (GY-95T class, 200 Hz, values in :class:`ImuParams`): gyro white noise, a constant
  per-unit gyro bias plus a slow random walk; accelerometer = gravity
  reaction rotated into the body frame + white noise; optional on-board fused
  quaternion (the GY-95T fuses on-board), quantised to int16/10000 like the module's
  UART output, with a slow yaw random walk.
* Torque sensor (ZNNT +-2 N*m class, 500 Hz): first-order bandwidth 200 Hz, white
  noise of 1 mN*m rms (so +-2 sigma = +-0.1 % of the 2 N*m full scale, the paper's
  accuracy figure), clipped to +-2 N*m.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from . import quaternion as qt

GRAVITY = 9.80665
"""Standard gravity, m/s^2."""


@dataclass
class Encoder:
    """Quantised shaft encoder and SimpleFOC-style velocity (rad/s) from angle differences.

    bits: resolution, counts per turn = 2**bits.
    """

    bits: int = 14
    _prev_angle: float | None = field(default=None, repr=False)

    def angle(self, true_angle: float) -> float:
        """Quantised shaft angle for a true (unwrapped) angle, rad."""
        step = 2.0 * math.pi / (1 << self.bits)
        return math.floor(true_angle / step) * step

    def velocity(self, true_angle: float, dt: float) -> float:
        """Raw velocity estimate (angle difference / dt) at this loop iteration, rad/s."""
        a = self.angle(true_angle)
        prev = self._prev_angle
        self._prev_angle = a
        if prev is None or dt <= 0.0:
            return 0.0
        return (a - prev) / dt


@dataclass(frozen=True)
class ImuParams:
    """IMU model parameters (assumptions, GY-95T / MPU-6050 class).

    rate: sample rate, Hz. gyro_noise: white noise per sample, rad/s rms.
    gyro_bias_std: per-unit constant bias, rad/s rms per axis (drawn from the seed).
    gyro_bias_walk: bias random walk, rad/s/sqrt(s). accel_noise: m/s^2 rms.
    fused: send the on-board fused quaternion. fused_yaw_walk: yaw error random walk of
    the on-board fusion, rad/sqrt(s). fused_tilt_noise: tilt noise, rad rms.
    gyro_full_scale: rad/s, accel_full_scale: m/s^2 — the sensor's range (GY-95T: +-2000 deg/s,
    +-16 g); a reading beyond it saturates there, as the chip's does (a hand that jumps, e.g. an
    experiment putting the simulated operator back to rest between trials, gives a clipped
    rate, not a frame the host must reject: the protocol allows |gyro| <= 40 rad/s).
    """

    rate: float = 200.0
    gyro_noise: float = 1.0e-3
    gyro_bias_std: float = 8.7e-3
    gyro_bias_walk: float = 2.0e-4
    accel_noise: float = 0.02
    fused: bool = True
    fused_yaw_walk: float = 5.0e-4
    fused_tilt_noise: float = 1.0e-3
    gyro_full_scale: float = math.radians(2000.0)
    accel_full_scale: float = 16.0 * GRAVITY


@dataclass
class ImuModel:
    """Turns the true body orientation (driven by the operator's hand) into IMU samples."""

    params: ImuParams = field(default_factory=ImuParams)
    rng: random.Random = field(default_factory=random.Random)
    bias: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    _q_prev: qt.Quat | None = field(default=None, repr=False)
    _yaw_err: float = field(default=0.0, repr=False)
    _yaw_ref: qt.Quat = field(default=qt.IDENTITY, repr=False)

    def __post_init__(self) -> None:
        s = self.params.gyro_bias_std
        self.bias = [self.rng.gauss(0.0, s) for _ in range(3)]

    def recentre(self, q_true: qt.Quat) -> None:
        """Make the fused orientation's yaw zero at the present true orientation."""
        self._yaw_ref = qt.from_euler(qt.yaw(q_true))
        self._yaw_err = 0.0

    def sample(self, q_true: qt.Quat, dt: float) -> dict[str, float | int]:
        """One sample ``dt`` s after the previous one, for true orientation ``q_true``.

        Returns ImuSample payload fields (gyro rad/s, accel m/s^2, quaternion x y z w, flags).
        """
        p = self.params
        g = self.rng.gauss
        if self._q_prev is None or dt <= 0.0:
            rate = (0.0, 0.0, 0.0)
        else:
            rv = qt.to_rotvec(qt.multiply(qt.conjugate(self._q_prev), q_true))  # body frame
            rate = (rv[0] / dt, rv[1] / dt, rv[2] / dt)
        self._q_prev = q_true
        walk = p.gyro_bias_walk * math.sqrt(max(dt, 0.0))
        self.bias = [b + g(0.0, walk) for b in self.bias]
        gs, acs = p.gyro_full_scale, p.accel_full_scale
        gyro = [min(gs, max(-gs, rate[i] + self.bias[i] + g(0.0, p.gyro_noise))) for i in range(3)]
        up_body = qt.rotate(qt.conjugate(q_true), (0.0, 0.0, GRAVITY))
        accel = [min(acs, max(-acs, up_body[i] + g(0.0, p.accel_noise))) for i in range(3)]
        out: dict[str, float | int] = {
            "gyro_x": gyro[0], "gyro_y": gyro[1], "gyro_z": gyro[2],
            "accel_x": accel[0], "accel_y": accel[1], "accel_z": accel[2],
            "quat_x": 0.0, "quat_y": 0.0, "quat_z": 0.0, "quat_w": 1.0, "flags": 0,
        }
        if p.fused:
            self._yaw_err += g(0.0, p.fused_yaw_walk * math.sqrt(max(dt, 0.0)))
            n = p.fused_tilt_noise
            err = qt.multiply(qt.from_euler(self._yaw_err), qt.from_rotvec(g(0.0, n), g(0.0, n), 0.0))
            q = qt.multiply(err, qt.multiply(qt.conjugate(self._yaw_ref), q_true))
            q = qt.normalize(tuple(round(c * 10000.0) / 10000.0 for c in q))  # int16/10000 on the GY-95T
            out.update(quat_x=q[0], quat_y=q[1], quat_z=q[2], quat_w=q[3], flags=1)
        return out


@dataclass(frozen=True)
class TorqueSensorParams:
    """Rig torque sensor (assumptions, ZNNT +-2 N*m class).

    rate: Hz. full_scale: N*m. bandwidth: first-order cut-off, Hz. noise: N*m rms.
    """

    rate: float = 500.0
    full_scale: float = 2.0
    bandwidth: float = 200.0
    noise: float = 1.0e-3


@dataclass
class TorqueSensorModel:
    """First-order sensor dynamics (updated at the physics rate) + noise at each sample."""

    params: TorqueSensorParams = field(default_factory=TorqueSensorParams)
    rng: random.Random = field(default_factory=random.Random)
    state: float = 0.0

    def update(self, torque: float, dt: float) -> None:
        """Feed the true torque (N*m) held over the last ``dt`` seconds."""
        a = math.exp(-2.0 * math.pi * self.params.bandwidth * dt)
        self.state = a * self.state + (1.0 - a) * torque

    def sample(self) -> float:
        """One reading, N*m (clipped to the full scale)."""
        fs = self.params.full_scale
        value = self.state + self.rng.gauss(0.0, self.params.noise)
        return max(-fs, min(fs, value))
