"""Error-adaptive feedback strategy of Bi-Hap (paper section III-B), no ROS imports.

One call of :meth:`FeedbackStrategy.update` per control step:

1. e = wrap(goal_yaw - object_yaw) in [-pi, pi); de/dt and the object yaw rate w
   from finite differences through a first-order low-pass. A goal jump (a new
   target) restarts de/dt from -w, so it gives no derivative kick.
2. workload l_t (Eq. 1, :mod:`.workload`) -> theta_s, theta_n, K_e, B_e in force.
3. task state (:mod:`.states`): REACHED / NEAR / FAR with hysteresis, OVERSHOOT,
   FAILURE (drop or stall).
4. torque_unlimited = torque_sign * (K_e e + B_e de/dt) in FAR,
   torque_sign * overshoot_gain * (K_e e + B_e de/dt) in OVERSHOOT, 0 otherwise;
   then scaled (torque_scale), saturated (|tau| <= torque_limit), washed out and
   tapered by the momentum budget (:mod:`.momentum`).
5. vibration: FAILURE -> (failure_vibration_amplitude, vibration_frequency);
   OVERSHOOT -> optional overshoot_vibration_amplitude; else off (0, 0 Hz).

Sign convention: e = goal - object (rad, CCW positive) and, with torque_sign = +1,
torque (N·m, CCW positive about the device z axis) has the sign of the impedance
law K_e e + B_e de/dt. When the error is not shrinking (e * de/dt >= 0) that is
the sign of e: the torque turns the operator's device toward the goal, the way
that reduces the error. When the error shrinks fast the damping term may brake
(opposite sign), exactly as Eq. (2) says.

Any non-finite input gives a zero output with ``inputs_valid = False`` and state
UNKNOWN; every output field is always finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .geometry import is_finite, wrap_angle, yaw_from_quaternion
from .momentum import TorqueWashout, momentum_scale
from .params import FeedbackParams
from .states import BandClassifier, OvershootDetector, StallDetector, TaskState
from .workload import WorkloadEstimator, adapt

__all__ = [
    "FeedbackOutput",
    "FeedbackParams",
    "FeedbackStrategy",
    "TaskState",
    "yaw_from_quaternion",
    "wrap_angle",
]


@dataclass(frozen=True)
class FeedbackOutput:
    """Result of one update. All fields finite; SI units."""

    t: float                      # time of the update (s)
    state: TaskState              # task state
    torque: float                 # torque to render (N·m): scaled, saturated, washed out, tapered
    vibration_amplitude: float    # 0 (off) .. 1
    vibration_frequency: float    # Hz; 0 when the amplitude is 0
    error: float                  # wrapped goal - object yaw (rad, [-pi, pi))
    error_rate: float             # filtered de/dt (rad/s)
    object_rate: float            # filtered object yaw rate (rad/s)
    workload: float               # l_t in [0, 1]
    theta_s: float                # success threshold in force (rad)
    theta_n: float                # near-target threshold in force (rad)
    stiffness: float              # K_e in force (N·m/rad)
    damping: float                # B_e in force (N·m·s/rad)
    torque_unlimited: float       # torque_sign * law before scaling and saturation (N·m)
    torque_saturated: float       # after scaling and saturation, before washout (N·m)
    momentum_scale: float         # taper applied after the washout, [0, 1]
    goal_yaw: float               # goal yaw as given (rad); 0 when invalid
    object_yaw: float             # object yaw as given (rad); 0 when invalid
    dropped: bool                 # the drop flag as given
    inputs_valid: bool            # False: an input was non-finite, the output is zero

    @property
    def active(self) -> bool:
        """True when any cue (torque or vibration) is rendered."""
        return self.torque != 0.0 or self.vibration_amplitude > 0.0


_MIN_DT = 1e-6  # s: closer time stamps are treated as a repeated sample

#: What one update changes, saved before each step so that a repeated stamp replaces that step
_STEP_FIELDS = ("_t_last", "_goal_last", "_object_last", "_error_last", "_error_rate", "_object_rate",
                "_torque_last", "_vibration_last", "_state", "_adapted", "_last_workload")
_STEP_ESTIMATORS = ("_workload", "_band", "_overshoot", "_stall", "_washout")  # scalar state only


def _lowpass(prev: float, x: float, dt: float, time_constant: float) -> float:
    """One step of a first-order low-pass (exact for a zero-order-held input)."""
    if time_constant <= 0.0 or dt <= 0.0:
        return x if dt > 0.0 else prev
    a = -math.expm1(-dt / time_constant)
    return prev + a * (x - prev)


def _finite_or_zero(x: float) -> float:
    return x if is_finite(x) else 0.0


class FeedbackStrategy:
    """The error-adaptive feedback controller; see the module docstring.

    Args:
        params: parameters (validated here); defaults are the paper's controller.
    """

    def __init__(self, params: FeedbackParams | None = None) -> None:
        self._params = (params if params is not None else FeedbackParams()).validate()
        self._workload = WorkloadEstimator()
        self._band = BandClassifier()
        self._overshoot = OvershootDetector()
        self._stall = StallDetector()
        self._washout = TorqueWashout()
        self.reset()

    # ------------------------------------------------------------------ control
    @property
    def params(self) -> FeedbackParams:
        """Parameters in force."""
        return self._params

    def set_params(self, params: FeedbackParams) -> None:
        """Replace the parameters (validated first; raises ValueError). State is kept."""
        self._params = params.validate()

    def reset(self) -> None:
        """Forget all history (filters, windows, timers, workload, washout)."""
        self._t_last: float | None = None
        self._goal_last = 0.0
        self._object_last = 0.0
        self._error_last = 0.0
        self._error_rate = 0.0
        self._object_rate = 0.0
        self._torque_last = 0.0
        self._vibration_last = 0.0
        self._state = TaskState.UNKNOWN
        self._workload.reset()
        self._band.reset()
        self._overshoot.reset()
        self._stall.reset()
        self._washout.reset()
        self._adapted = adapt(self._params, self._params.workload_reference)
        self._last_workload = self._params.workload_reference
        self._before: tuple[dict, dict] | None = None  # the state before the last step

    @property
    def state(self) -> TaskState:
        """State of the last update."""
        return self._state

    # ------------------------------------------------------------------ update
    def update(
        self,
        t: float,
        goal_yaw: float,
        object_yaw: float,
        *,
        dropped: bool = False,
        flywheel_speed: float | None = None,
    ) -> FeedbackOutput:
        """One control step.

        Args:
            t: time of the sample (s), monotone; going backwards resets the strategy; the
                last step's stamp again (within 1 µs) replaces that step.
            goal_yaw: goal yaw (rad), wrapped or unwrapped.
            object_yaw: object yaw (rad), wrapped or unwrapped.
            dropped: the simulator reports the object dropped.
            flywheel_speed: measured flywheel speed (rad/s), or None when unknown.

        Returns:
            The step's :class:`FeedbackOutput`.
        """
        p = self._params
        if not is_finite(t, goal_yaw, object_yaw) or (
            flywheel_speed is not None and not is_finite(flywheel_speed)
        ):
            return self.invalid(t, goal_yaw=goal_yaw, object_yaw=object_yaw, dropped=dropped)
        dropped = bool(dropped)
        if self._before is not None and self._t_last is not None and abs(t - self._t_last) < _MIN_DT:
            # a repeated stamp (an event-driven caller: a pose, then the goal at the same time)
            # replaces the step at that stamp, so the output is the one a single call with the
            # newest inputs gives, however many calls came (the workload used the torque of the
            # call before, and the band and overshoot memories moved on)
            self._restore_step()
        before = self._step_state()

        error = wrap_angle(goal_yaw - object_yaw)
        dt = 0.0
        if self._t_last is not None:
            dt = t - self._t_last
            if dt < -_MIN_DT:     # time went backwards (sim reset): start again
                self.reset()
            elif dt > p.max_update_gap:
                self._restart_history()
        self._before = before
        first = self._t_last is None

        if first:
            dt = 0.0  # nothing to difference against; timers do not advance
            self._error_rate = 0.0
            self._object_rate = 0.0
            self._overshoot.new_target(error)
        elif dt >= _MIN_DT:
            goal_step = wrap_angle(goal_yaw - self._goal_last)
            object_step = wrap_angle(object_yaw - self._object_last)
            tc = p.rate_filter_time_constant
            self._object_rate = _lowpass(self._object_rate, object_step / dt, dt, tc)
            if abs(goal_step) > p.goal_jump_threshold:
                # New target: de/dt restarts from the object's motion alone.
                self._error_rate = -self._object_rate
                self._overshoot.new_target(error)
                self._stall.reset()
            else:
                raw_rate = wrap_angle(error - self._error_last) / dt
                self._error_rate = _lowpass(self._error_rate, raw_rate, dt, tc)
        else:
            # (a guard: a repeated or sub-microsecond stamp replaced its step above, so no
            # difference is ever taken over a dt this small)
            dt = 0.0

        if first or dt > 0.0:
            self._t_last = t
            self._goal_last = goal_yaw
            self._object_last = object_yaw
            self._error_last = error
        e, edot, w = error, self._error_rate, self._object_rate

        # Workload from the current error and what was delivered at the last step.
        ell = self._workload.update(
            p, e, edot, self._torque_last, self._vibration_last,
            success=self._state is TaskState.REACHED,
        )
        ad = adapt(p, ell)
        self._adapted, self._last_workload = ad, ell

        band = self._band.update(abs(e), ad.theta_s, ad.theta_n, p.hysteresis)
        reached = band is TaskState.REACHED
        overshoot = self._overshoot.update(
            t, e, edot, w, reached, p.overshoot_window, p.overshoot_rate_threshold, p.hysteresis)
        stalled = self._stall.update(
            dt, w, reached, p.stall_rate_threshold, p.stall_hold_time, p.hysteresis)

        if dropped or stalled:
            state = TaskState.FAILURE
        elif overshoot:
            state = TaskState.OVERSHOOT
        else:
            state = band

        law = ad.stiffness * e + ad.damping * edot
        if state is TaskState.FAR:
            unlimited = p.torque_sign * law
        elif state is TaskState.OVERSHOOT:
            unlimited = p.torque_sign * p.overshoot_gain * law
        else:
            unlimited = 0.0
        limit = p.torque_limit
        saturated = min(max(p.torque_scale * unlimited, -limit), limit)
        washed = self._washout.step(saturated, t, p.washout_time_constant)
        scale = momentum_scale(washed, flywheel_speed, p)
        torque = min(max(washed * scale, -limit), limit)

        if state is TaskState.FAILURE:
            amplitude = p.failure_vibration_amplitude
        elif state is TaskState.OVERSHOOT:
            amplitude = p.overshoot_vibration_amplitude
        else:
            amplitude = 0.0
        amplitude = min(max(amplitude, 0.0), 1.0)
        frequency = p.vibration_frequency if amplitude > 0.0 else 0.0

        self._state = state
        self._torque_last = torque
        self._vibration_last = amplitude
        return FeedbackOutput(
            t=t,
            state=state,
            torque=torque,
            vibration_amplitude=amplitude,
            vibration_frequency=frequency,
            error=e,
            error_rate=edot,
            object_rate=w,
            workload=ell,
            theta_s=ad.theta_s,
            theta_n=ad.theta_n,
            stiffness=ad.stiffness,
            damping=ad.damping,
            torque_unlimited=unlimited,
            torque_saturated=saturated,
            momentum_scale=scale,
            goal_yaw=goal_yaw,
            object_yaw=object_yaw,
            dropped=dropped,
            inputs_valid=True,
        )

    def invalid(
        self,
        t: float,
        *,
        goal_yaw: float = 0.0,
        object_yaw: float = 0.0,
        dropped: bool = False,
    ) -> FeedbackOutput:
        """Zero output for a step whose inputs are missing, stale or non-finite.

        The state reads UNKNOWN; the thresholds and gains last in force are
        reported. History is kept: a gap longer than ``max_update_gap`` restarts
        it at the next valid update. The washout sees a zero command.
        """
        p = self._params
        if is_finite(t):
            self._washout.step(0.0, t, p.washout_time_constant)
        self._state = TaskState.UNKNOWN
        self._torque_last = 0.0
        self._vibration_last = 0.0
        ad = self._adapted
        return FeedbackOutput(
            t=_finite_or_zero(t),
            state=TaskState.UNKNOWN,
            torque=0.0,
            vibration_amplitude=0.0,
            vibration_frequency=0.0,
            error=0.0,
            error_rate=0.0,
            object_rate=0.0,
            workload=_finite_or_zero(self._last_workload),
            theta_s=ad.theta_s,
            theta_n=ad.theta_n,
            stiffness=ad.stiffness,
            damping=ad.damping,
            torque_unlimited=0.0,
            torque_saturated=0.0,
            momentum_scale=1.0,
            goal_yaw=_finite_or_zero(goal_yaw),
            object_yaw=_finite_or_zero(object_yaw),
            dropped=bool(dropped),
            inputs_valid=False,
        )

    # ------------------------------------------------------------------ helpers
    def _step_state(self) -> tuple[dict, dict]:
        return ({n: getattr(self, n) for n in _STEP_FIELDS},
                {n: vars(getattr(self, n)).copy() for n in _STEP_ESTIMATORS})

    def _restore_step(self) -> None:
        fields, estimators = self._before
        for name, value in fields.items():
            setattr(self, name, value)
        for name, saved in estimators.items():
            state = vars(getattr(self, name))
            state.clear()
            state.update(saved)

    def _restart_history(self) -> None:
        """After a long gap: rates, windows and timers restart; workload/washout kept."""
        self._t_last = None
        self._error_rate = 0.0
        self._object_rate = 0.0
        self._band.reset()
        self._overshoot.reset()
        self._stall.reset()
