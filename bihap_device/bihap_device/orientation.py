"""Device orientation from its IMU samples (rclpy-free).

* When a sample carries a fused quaternion (``ImuSample.quat_valid``) it is used as is.
* Otherwise the orientation is integrated from the gyro, after a bias calibration at
  rest (the first ``calibration_time`` s during which the device is still), with a
  small accelerometer correction of roll/pitch (Mahony-style proportional term).
  Yaw from a 6-DoF IMU has no absolute reference and drifts (residual bias x time):
  :attr:`Estimate.drifting` says so, the bridge reports it on /diagnostics.
* :meth:`OrientationEstimator.recentre` makes the present heading yaw zero; the
  reported orientation keeps its tilt, and ``yaw`` is unwrapped (continuous, rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import quaternion as qt
from .protocol import ImuSample, is_finite
from .sensors import GRAVITY


@dataclass(frozen=True)
class Estimate:
    """One orientation estimate.

    orientation: device orientation relative to the recentred heading (x, y, z, w).
    yaw: unwrapped yaw relative to the recentred zero, rad. angular_velocity: gyro minus
    the bias estimate, rad/s (body frame). source: 'fused' | 'gyro'. calibrated: gyro bias
    calibrated (always True for 'fused'). drifting: yaw has no absolute reference.
    """

    orientation: qt.Quat
    yaw: float
    angular_velocity: tuple[float, float, float]
    linear_acceleration: tuple[float, float, float]
    source: str
    calibrated: bool
    drifting: bool


class OrientationEstimator:
    """Turns IMU samples into a recentred orientation and an unwrapped yaw.

    Args:
        calibration_time: rest time averaged for the gyro bias, s.
        rest_gyro: |gyro - bias| below which the device may be at rest, rad/s.
        rest_accel: ||accel| - g| below which the device may be at rest, m/s^2.
        tilt_gain: accelerometer correction gain of roll/pitch, 1/s.
        bias_adapt: time constant of the slow bias update while at rest after calibration, s.
    """

    def __init__(self, *, calibration_time: float = 1.0, rest_gyro: float = 0.05,
                 rest_accel: float = 0.3, tilt_gain: float = 1.0, bias_adapt: float = 30.0) -> None:
        self.calibration_time = calibration_time
        self.rest_gyro = rest_gyro
        self.rest_accel = rest_accel
        self.tilt_gain = tilt_gain
        self.bias_adapt = bias_adapt
        self.reset()

    def reset(self) -> None:
        """Forget everything (bias, orientation, zero); e.g. after a reconnect."""
        self.bias = [0.0, 0.0, 0.0]
        self.calibrated = False
        self._cal_sum = [0.0, 0.0, 0.0]
        self._cal_time = 0.0
        self._q = qt.IDENTITY
        self._zero = qt.IDENTITY
        self._yaw = 0.0
        self._last_stamp: float | None = None
        self._recentre_pending = True
        self.rejected = 0

    def recentre(self) -> None:
        """Make the next sample's heading the zero of yaw."""
        self._recentre_pending = True

    def update(self, sample: ImuSample, stamp: float | None = None) -> Estimate | None:
        """Fold in one sample taken at device time ``stamp`` (s; default its header stamp).

        Returns None (and counts ``rejected``) for a sample with NaN/Inf values.
        """
        values = sample.payload_values()[:-1]
        if not is_finite(*values):
            self.rejected += 1
            return None
        t = sample.stamp if stamp is None else stamp
        dt = 0.0 if self._last_stamp is None else t - self._last_stamp
        if dt < 0.0 or dt > 0.1:  # clock jump or gap: do not integrate across it
            dt = 0.0
        self._last_stamp = t
        gyro = (sample.gyro_x, sample.gyro_y, sample.gyro_z)
        accel = (sample.accel_x, sample.accel_y, sample.accel_z)
        if sample.quat_valid:
            self._q = qt.normalize((sample.quat_x, sample.quat_y, sample.quat_z, sample.quat_w))
            source, calibrated, drifting = "fused", True, False
            rate = gyro
        else:
            self._update_bias(gyro, accel, dt)
            rate = (gyro[0] - self.bias[0], gyro[1] - self.bias[1], gyro[2] - self.bias[2])
            if self.calibrated and dt > 0.0:
                self._integrate(rate, accel, dt)
            source, calibrated, drifting = "gyro", self.calibrated, True
        if self._recentre_pending:
            self._zero = qt.from_euler(qt.yaw(self._q))
            self._yaw = 0.0
            self._recentre_pending = False
        rel = qt.multiply(qt.conjugate(self._zero), self._q)
        self._yaw = qt.unwrap(self._yaw, qt.yaw(rel))
        return Estimate(rel, self._yaw, rate, accel, source, calibrated, drifting)

    def _update_bias(self, gyro, accel, dt: float) -> None:
        anorm = math.sqrt(sum(a * a for a in accel))
        still = abs(anorm - GRAVITY) < self.rest_accel and \
            max(abs(gyro[i] - (self.bias[i] if self.calibrated else self._cal_mean(i))) for i in range(3)) \
            < self.rest_gyro
        if not self.calibrated:
            if not still and self._cal_time > 0.0:
                self._cal_sum = [0.0, 0.0, 0.0]  # moved: start the calibration again
                self._cal_time = 0.0
            self._cal_sum = [self._cal_sum[i] + gyro[i] * max(dt, 1e-3) for i in range(3)]
            self._cal_time += max(dt, 1e-3)
            if self._cal_time >= self.calibration_time:
                self.bias = [s / self._cal_time for s in self._cal_sum]
                self.calibrated = True
                self._recentre_pending = True
        elif still and dt > 0.0:
            k = dt / self.bias_adapt
            self.bias = [self.bias[i] + k * (gyro[i] - self.bias[i]) for i in range(3)]

    def _cal_mean(self, i: int) -> float:
        return self._cal_sum[i] / self._cal_time if self._cal_time > 0.0 else 0.0

    def _integrate(self, rate, accel, dt: float) -> None:
        wx, wy, wz = rate
        anorm = math.sqrt(sum(a * a for a in accel))
        if anorm > 1e-6 and abs(anorm - GRAVITY) < 2.0:
            ax, ay, az = accel[0] / anorm, accel[1] / anorm, accel[2] / anorm
            vx, vy, vz = qt.rotate(qt.conjugate(self._q), (0.0, 0.0, 1.0))  # predicted "up", body frame
            ex, ey, ez = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
            wx, wy, wz = wx + self.tilt_gain * ex, wy + self.tilt_gain * ey, wz + self.tilt_gain * ez
        self._q = qt.normalize(qt.multiply(self._q, qt.from_rotvec(wx * dt, wy * dt, wz * dt)))
