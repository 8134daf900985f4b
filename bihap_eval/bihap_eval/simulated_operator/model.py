"""A simulated operator holding the Bi-Hap device (rclpy-free core).

Without people, the telemanipulation game is played by this documented model.
Every number produced with it comes from a **simulated operator**, not from a
human; reports must say so.

The model (all angles rad, CCW positive; torques N·m; times s)::

    screen ──(visual delay τ_v, noise)──► visual servo ──► intent θ_i ──► hand impedance ──► hand/device yaw θ_h
                                             ▲    ▲                          ▲
    device torque ──(haptic delay τ_h)───────┘    │ vibration alert          │ physical torque on the hand
    device vibration ──(τ_h)──────────────────────┘                          │
    device torque ───────────────────────────────────────────────────────────┘

1. **Vision.** The operator sees the goal g and the cube yaw y (the red dot) as the
   latest screen frame at t − τ_v (``visual_delay``, perception + decision, ~0.2 s).
   The seen error ê = wrap(g − y) carries estimation noise: an Ornstein-Uhlenbeck
   process (``visual_noise`` rms, ``visual_noise_time``), drawn per screen frame. A
   dead zone (``visual_deadband``) models the resolution of "on target": the
   effective error is sign(ê)·max(|ê| − d, 0). No frame for ``visual_timeout`` s: no
   visual drive (the operator holds).
2. **Visual servo** (McRuer's crossover model for a position-control plant: the
   operator acts like an integrator, Y_p ≈ ω_c e^{−τ s}(1 + T_L s)/s), plus a
   pursuit feed-forward of the seen target motion (the display shows goal and cube
   separately)::

       u = sat( K·(ê_d + T_L·dê/dt) + K_ff·dĝ/dt + K_h·τ̂ , v_max ) · s_alert
       dθ_i/dt = u·(1 + n_s) + n_m

   K = ``gain`` (1/s, the crossover frequency), T_L = ``lead``, K_ff =
   ``pursuit_gain``, v_max = ``max_speed``; n_s is signal-dependent motor noise
   (Harris & Wolpert 1998: the error of a movement grows with its speed; OU,
   ``speed_noise`` rms relative, ``speed_noise_time``), so a fast movement ends off
   target and needs corrections; n_m is a small constant motor noise (OU,
   ``motor_noise`` rms).
   Seen rates come from consecutive frames through a first-order low-pass
   (``rate_filter_time``); a goal change larger than ``jump_threshold`` in one frame is
   a jump, not a motion (no feed-forward, no lead kick). θ_i is clipped to
   ±``hand_range``.
3. **Haptic cue.** τ̂ is the device torque felt ``haptic_delay`` s ago (~0.05–0.1 s:
   cutaneous/proprioceptive reaction is faster than vision), low-passed
   (``haptic_filter_time``: the 200 Hz vibration carrier is not followed) and passed
   through a detection dead zone (``haptic_threshold``). K_h = ``haptic_gain``
   (rad/s per N·m) is how strongly the subject actively follows the torque — the
   reflexive/voluntary admittance of haptic shared control. With Bi-Hap's
   strategy the torque is K_e e + B_e ė (scaled, saturated) in FAR and a
   counter-torque in OVERSHOOT, so τ̂ is a fresher, lead-compensated error signal:
   it starts the correction before the eyes do and, through the damping term,
   brakes an approach that is too fast. Nothing in the model rewards feedback
   directly: whether it helps depends on the loop.
4. **Vibration alert.** A felt vibration amplitude ≥ ``vibration_threshold`` (after
   τ_h) makes the operator pause: the intent speed is scaled by
   s_alert = 1 − ``vibration_slowdown`` while it lasts and ``alert_hold`` s after.
5. **Neuromuscular hand impedance** holding the device (hand + device about the
   yaw axis)::

       I·θ̈_h + B·θ̇_h + K_n·(θ_h − θ_i) = τ_device

   I = ``hand_inertia``, B = ``hand_damping``, K_n = ``hand_stiffness``; τ_device is
   the device's reaction torque on the hand (the torque-sensor signal) with no
   delay: it physically deflects the hand (0.03 N·m / 3 N·m/rad = 0.01 rad).
   Integrated with semi-implicit Euler at ``integration_step`` (≤ 2 ms).

``feedback_enabled = False`` is the paper's ablation device (same size and weight,
no torque): the operator feels neither torque nor vibration (no physical torque, no
cue, no alert).

Five simulated subjects (:data:`SUBJECTS`, "A"–"E") differ in documented
parameters; they are archetypes, not fits to the paper's participants.

Where the values come from: a visual delay of ~0.2 s and a crossover frequency of
2–4 rad/s are the usual ranges of McRuer's crossover model in tracking tasks; 50–100
ms is the range of long-latency (reflexive/haptic) reactions; the hand impedance
(I = 2.5e-3 kg·m², K_n = 3–6 N·m/rad, ζ ≈ 0.2–0.3) is an assumption for a wrist
rotating a 320 g cube; noise levels, dead bands and haptic gains are chosen, not
fitted to data. In the in-process loop (:mod:`bihap_eval.experiments.game.in_process`, stand-in
plant) these simulated operators score more than the paper's people, and feedback
on raised the fit count in 27 of 30 paired trials (see the closed_loop docstring).
"""
from __future__ import annotations

import collections
import math
import random
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

__all__ = [
    "OperatorError",
    "OperatorState",
    "SUBJECTS",
    "SimulatedOperator",
    "SubjectParams",
    "params_from_mapping",
    "subject",
]


class OperatorError(ValueError):
    """Invalid operator parameters (the message names the field)."""


@dataclass(frozen=True)
class SubjectParams:
    """Parameters of one simulated operator (SI units; see the module docstring)."""

    name: str = "A"
    # vision
    visual_delay: float = 0.20           #: s, perception + decision delay of the visual channel
    visual_noise: float = 0.004          #: rad rms, error-estimation noise (OU)
    visual_noise_time: float = 0.3       #: s, correlation time of the visual noise
    #: rad, errors below this are seen as "on target" (satisficing inside the white region)
    visual_deadband: float = 0.012
    visual_timeout: float = 0.5          #: s, no frame this long: no visual drive
    # visual servo
    gain: float = 2.5                    #: 1/s, K: hand speed per rad of seen error (crossover)
    lead: float = 0.1                    #: s, T_L: lead on the seen error
    pursuit_gain: float = 0.8            #: 1, K_ff: share of the seen target speed fed forward
    rate_filter_time: float = 0.1        #: s, low-pass of the seen rates
    jump_threshold: float = 0.05         #: rad per frame: a larger goal change is a jump
    max_speed: float = 2.5               #: rad/s, largest intended hand speed
    motor_noise: float = 0.01            #: rad/s rms, intent-speed noise (OU)
    motor_noise_time: float = 0.1        #: s, correlation time of the motor noise
    speed_noise: float = 0.15            #: 1 rms, signal-dependent noise: relative error of the intended speed (OU)
    speed_noise_time: float = 0.4        #: s, correlation time of the speed error (about one movement)
    hand_range: float = 1.5              #: rad, |intent| limit (wrist range)
    # neuromuscular impedance (hand + device about the yaw axis)
    hand_inertia: float = 2.5e-3         #: kg·m²
    hand_damping: float = 0.04           #: N·m·s/rad (ζ ≈ 0.23 with the defaults)
    hand_stiffness: float = 3.0          #: N·m/rad
    # haptics
    haptic_delay: float = 0.07           #: s, delay of the torque/vibration cue
    haptic_gain: float = 10.0            #: rad/s per N·m, active following of the felt torque
    haptic_threshold: float = 0.002      #: N·m, torque detection threshold
    haptic_filter_time: float = 0.02     #: s, low-pass of the felt torque
    vibration_threshold: float = 0.05    #: 1, felt vibration amplitude that alerts
    vibration_slowdown: float = 0.6      #: 1, fraction by which the intent speed drops when alerted
    alert_hold: float = 0.3              #: s, the alert outlasts the vibration by this
    # numerics
    integration_step: float = 1e-3       #: s, model step (<= 2 ms)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise OperatorError("name must be a non-empty string")
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise OperatorError(f"{f.name} must be a finite number, got {v!r}")
            if v < 0.0:
                raise OperatorError(f"{f.name} must be >= 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        for name in ("hand_inertia", "hand_stiffness", "max_speed", "hand_range", "integration_step",
                     "visual_noise_time", "motor_noise_time", "speed_noise_time", "visual_timeout"):
            if getattr(self, name) <= 0.0:
                raise OperatorError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.integration_step > 2e-3:
            raise OperatorError(f"integration_step must be <= 0.002 s, got {self.integration_step}")
        wn = math.sqrt(self.hand_stiffness / self.hand_inertia)
        if wn * self.integration_step > 0.2:
            raise OperatorError(f"integration_step {self.integration_step} s is too coarse for the hand's "
                                f"natural frequency {wn:.0f} rad/s")
        for name in ("vibration_slowdown", "pursuit_gain"):
            if getattr(self, name) > 1.0:
                raise OperatorError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if self.visual_delay > 2.0 or self.haptic_delay > 2.0:
            raise OperatorError("delays must be <= 2 s")

    @classmethod
    def numeric_fields(cls) -> tuple[str, ...]:
        """Names of the numeric parameters (every field but ``name``)."""
        return tuple(f.name for f in fields(cls) if f.name != "name")

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict."""
        return asdict(self)

    def replace(self, **changes: Any) -> "SubjectParams":
        """A validated copy with ``changes``."""
        return replace(self, **changes)

    @property
    def hand_natural_frequency(self) -> float:
        """sqrt(K_n / I), rad/s."""
        return math.sqrt(self.hand_stiffness / self.hand_inertia)

    @property
    def hand_damping_ratio(self) -> float:
        """B / (2 sqrt(K_n I))."""
        return self.hand_damping / (2.0 * math.sqrt(self.hand_stiffness * self.hand_inertia))


#: The five simulated subjects. Each differs from the base (A's values) as documented:
#: A: the reference operator; B: fast and precise; C: cautious (low gain, strong lead,
#: tight dead band); D: aggressive (high gain, no lead: overshoots), relies on touch;
#: E: stiff grip (co-contraction) and a weak response to the torque.
SUBJECTS: dict[str, SubjectParams] = {
    "A": SubjectParams(name="A"),
    "B": SubjectParams(name="B", visual_delay=0.18, visual_noise=0.003, visual_deadband=0.010, gain=3.0, lead=0.12,
                       pursuit_gain=0.9, haptic_delay=0.06, haptic_gain=10.0),
    "C": SubjectParams(name="C", visual_delay=0.22, visual_noise=0.003, visual_deadband=0.008,
                       gain=1.8, lead=0.2, pursuit_gain=0.7, max_speed=1.5, haptic_gain=12.0),
    "D": SubjectParams(name="D", visual_delay=0.24, visual_noise=0.006, visual_deadband=0.016, gain=3.6, lead=0.0,
                       pursuit_gain=0.9, max_speed=3.0, motor_noise=0.02, speed_noise=0.2, haptic_delay=0.08,
                       haptic_gain=14.0),
    "E": SubjectParams(name="E", visual_delay=0.20, visual_noise=0.005, gain=2.6, lead=0.08,
                       pursuit_gain=0.75, hand_stiffness=6.0, hand_damping=0.06, haptic_gain=5.0,
                       haptic_threshold=0.004),
}


def subject(name: str, **overrides: Any) -> SubjectParams:
    """Subject ``name`` ("A"–"E", case-insensitive) with optional field overrides."""
    key = str(name).strip().upper()
    if key not in SUBJECTS:
        raise OperatorError(f"subject must be one of {sorted(SUBJECTS)}, got {name!r}")
    return SUBJECTS[key].replace(**overrides) if overrides else SUBJECTS[key]


@dataclass(frozen=True)
class OperatorState:
    """Snapshot of the model (rad, rad/s, N·m, s)."""

    t: float                  #: model time (s)
    hand_yaw: float           #: hand = device yaw (rad)
    hand_rate: float          #: dθ_h/dt (rad/s)
    intent: float             #: θ_i, the equilibrium the muscles aim at (rad)
    intent_rate: float        #: dθ_i/dt commanded now (rad/s)
    seen_error: float         #: visual error estimate ê (rad, noise included; 0 without vision)
    felt_torque: float        #: τ̂ after delay, filter and dead zone (N·m; 0 when feedback is off)
    physical_torque: float    #: device torque acting on the hand now (N·m; 0 when feedback is off)
    alerted: bool             #: the vibration alert slows the operator down
    vision: bool              #: a recent enough frame is seen


#: Samples kept per input while the model is not advanced (20 s of 500 Hz torque); older ones are dropped.
_BUFFER_LIMIT = 10_000


class _DelayLine:
    """Zero-order-held samples read back with a fixed delay; time only moves forward."""

    def __init__(self, delay: float, default: Any) -> None:
        self.delay = delay
        self._buf: collections.deque[tuple[float, Any]] = collections.deque(maxlen=_BUFFER_LIMIT)
        self._current: tuple[float, Any] | None = None
        self._default = default

    def push(self, t: float, value: Any) -> None:
        if self._buf and t < self._buf[-1][0]:
            t = self._buf[-1][0]  # out-of-order stamps are held at the last one
        self._buf.append((t, value))

    def read(self, t: float) -> tuple[float | None, Any]:
        """(stamp, value) of the latest sample with stamp <= t - delay; (None, default) if none."""
        due = t - self.delay + 1e-12
        buf = self._buf
        while buf and buf[0][0] <= due:
            self._current = buf.popleft()
        if self._current is None:
            return None, self._default
        return self._current


class _OU:
    """Ornstein-Uhlenbeck noise with stationary rms ``sigma`` and time constant ``tc``."""

    def __init__(self, rng: random.Random, sigma: float, tc: float) -> None:
        self.rng, self.sigma, self.tc = rng, sigma, tc
        self.x = rng.gauss(0.0, sigma) if sigma > 0.0 else 0.0

    def step(self, dt: float) -> float:
        if self.sigma <= 0.0:
            return 0.0
        a = math.exp(-dt / self.tc)
        self.x = a * self.x + self.sigma * math.sqrt(max(1.0 - a * a, 0.0)) * self.rng.gauss(0.0, 1.0)
        return self.x


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _deadzone(x: float, d: float) -> float:
    return math.copysign(max(abs(x) - d, 0.0), x)


class SimulatedOperator:
    """The simulated operator; see the module docstring.

    Feed it what the operator perceives, then advance it in time::

        op = SimulatedOperator(subject("B"), seed=3, feedback_enabled=True)
        op.observe_visual(t, goal_yaw, object_yaw)   # each screen frame (25 Hz)
        op.observe_torque(t, torque)                 # device reaction torque on the hand (N·m)
        op.observe_vibration(t, amplitude)           # device vibration amplitude (0..1)
        state = op.advance_to(t_next)                # integrates at integration_step
        op.hand_yaw                                  # device yaw to hand to the emulator (rad)

    Observations are stamped on the same clock as :meth:`advance_to` (s); a
    non-finite observation is dropped and counted (``rejected``).

    Args:
        params: the subject.
        seed: seeds the visual and motor noise.
        feedback_enabled: False = the device without torque feedback (nothing felt).
        t0: initial model time (s). initial_yaw: initial hand yaw and intent (rad).
    """

    def __init__(self, params: SubjectParams | None = None, *, seed: int = 0,
                 feedback_enabled: bool = True, t0: float = 0.0, initial_yaw: float = 0.0) -> None:
        self.params = params if params is not None else SubjectParams()
        self.seed = int(seed)
        self.feedback_enabled = bool(feedback_enabled)
        self.reset(t0, initial_yaw)

    # ------------------------------------------------------------------ setup
    def reset(self, t0: float = 0.0, initial_yaw: float = 0.0) -> None:
        """Back to rest at ``t0`` holding ``initial_yaw``; noise restarts from the seed."""
        p = self.params
        if not (math.isfinite(t0) and math.isfinite(initial_yaw)):
            raise OperatorError("t0 and initial_yaw must be finite")
        rng = random.Random(self.seed)
        self._visual_noise = _OU(random.Random(rng.getrandbits(64)), p.visual_noise, p.visual_noise_time)
        self._motor_noise = _OU(random.Random(rng.getrandbits(64)), p.motor_noise, p.motor_noise_time)
        self._speed_noise = _OU(random.Random(rng.getrandbits(64)), p.speed_noise, p.speed_noise_time)
        self.t = float(t0)
        self.hand_yaw = float(initial_yaw)
        self.hand_rate = 0.0
        self.intent = float(initial_yaw)
        self._visual = _DelayLine(p.visual_delay, None)
        self._haptic = _DelayLine(p.haptic_delay, 0.0)
        self._vibration = _DelayLine(p.haptic_delay, 0.0)
        self._torque_now = 0.0            # physical torque (no delay), ZOH
        self._torque_pending: collections.deque[tuple[float, float]] = collections.deque(maxlen=_BUFFER_LIMIT)
        self._seen_frame: tuple[float, float, float] | None = None  # (stamp, goal, object) in use
        self._seen_error = 0.0
        self._seen_error_rate = 0.0
        self._seen_goal_rate = 0.0
        self._felt = 0.0
        self._felt_raw = 0.0
        self._alert_until = -math.inf
        self._intent_rate = 0.0
        self._last_vision = False
        self._last_alert = False
        self.rejected = 0                 #: observations dropped (non-finite)
        self.frames_seen = 0              #: screen frames taken into the visual servo

    # ------------------------------------------------------------------ inputs
    def observe_visual(self, t: float, goal_yaw: float, object_yaw: float) -> bool:
        """A screen frame at ``t``: the goal and the cube yaw (rad). False if dropped."""
        if not (math.isfinite(t) and math.isfinite(goal_yaw) and math.isfinite(object_yaw)):
            self.rejected += 1
            return False
        self._visual.push(float(t), (float(goal_yaw), float(object_yaw)))
        return True

    def observe_torque(self, t: float, torque: float) -> bool:
        """The device's reaction torque on the hand at ``t`` (N·m, CCW +). False if dropped."""
        if not (math.isfinite(t) and math.isfinite(torque)):
            self.rejected += 1
            return False
        if not self.feedback_enabled:
            return True
        t, torque = float(t), float(torque)
        self._torque_pending.append((t, torque))
        self._haptic.push(t, torque)
        return True

    def observe_vibration(self, t: float, amplitude: float) -> bool:
        """The device's vibration amplitude (0..1) from ``t`` on. False if dropped."""
        if not (math.isfinite(t) and math.isfinite(amplitude)):
            self.rejected += 1
            return False
        if self.feedback_enabled:
            self._vibration.push(float(t), min(max(float(amplitude), 0.0), 1.0))
        return True

    # ------------------------------------------------------------------ time
    def advance_to(self, t: float) -> OperatorState:
        """Integrate the model up to time ``t`` (s); never goes backwards. Returns the state."""
        if not math.isfinite(t):
            raise OperatorError(f"time must be finite, got {t!r}")
        h_max = self.params.integration_step
        while self.t < t - 1e-12:
            h = min(h_max, t - self.t)
            self._substep(h)
        return self.state()

    def step(self, duration: float) -> OperatorState:
        """Advance by ``duration`` s."""
        return self.advance_to(self.t + duration)

    def state(self) -> OperatorState:
        """Snapshot of the model now."""
        return OperatorState(self.t, self.hand_yaw, self.hand_rate, self.intent, self._intent_rate,
                             self._seen_error, self._felt, self._torque_now, self._last_alert,
                             self._last_vision)

    # ------------------------------------------------------------------ model
    def _perceive(self, t: float, h: float) -> None:
        """Update the seen error/rates (on new frames) and the felt torque and vibration."""
        p = self.params
        stamp, frame = self._visual.read(t)
        if frame is not None and (self._seen_frame is None or stamp != self._seen_frame[0]):
            goal, obj = frame
            noise = self._visual_noise.step(stamp - self._seen_frame[0]) if self._seen_frame \
                else self._visual_noise.x
            error = _wrap(goal - obj) + noise
            if self._seen_frame is not None:
                dt = stamp - self._seen_frame[0]
                if dt > 0.0:
                    dgoal = _wrap(goal - self._seen_frame[1])
                    dobj = _wrap(obj - self._seen_frame[2])
                    goal_rate = 0.0 if abs(dgoal) > p.jump_threshold else dgoal / dt
                    a = 1.0 - math.exp(-dt / p.rate_filter_time) if p.rate_filter_time > 0.0 else 1.0
                    self._seen_goal_rate += a * (goal_rate - self._seen_goal_rate)
                    self._seen_error_rate += a * ((goal_rate - dobj / dt) - self._seen_error_rate)
            self._seen_frame = (stamp, goal, obj)
            self._seen_error = error
            self.frames_seen += 1
        self._last_vision = self._seen_frame is not None and t - p.visual_delay - self._seen_frame[0] \
            <= p.visual_timeout
        if not self.feedback_enabled:
            self._felt = 0.0
            self._last_alert = False
            return
        _, tau = self._haptic.read(t)
        a = 1.0 - math.exp(-h / p.haptic_filter_time) if p.haptic_filter_time > 0.0 else 1.0
        self._felt_raw += a * (tau - self._felt_raw)
        self._felt = _deadzone(self._felt_raw, p.haptic_threshold)
        _, amp = self._vibration.read(t)
        if amp >= p.vibration_threshold and amp > 0.0:
            self._alert_until = t + p.alert_hold
        self._last_alert = t < self._alert_until

    def _substep(self, h: float) -> None:
        p = self.params
        t = self.t
        self._perceive(t, h)
        # physical torque: the latest sample at or before now (no delay)
        pend = self._torque_pending
        while pend and pend[0][0] <= t + 1e-12:
            self._torque_now = pend.popleft()[1]
        tau_phys = self._torque_now if self.feedback_enabled else 0.0
        # visual servo + pursuit + haptic following
        if self._last_vision:
            e = _deadzone(self._seen_error, p.visual_deadband)
            drive = p.gain * (e + p.lead * self._seen_error_rate) + p.pursuit_gain * self._seen_goal_rate
        else:
            drive = 0.0
        drive += p.haptic_gain * self._felt
        drive = min(max(drive, -p.max_speed), p.max_speed)
        if self._last_alert:
            drive *= 1.0 - p.vibration_slowdown
        rate = drive * (1.0 + self._speed_noise.step(h)) + self._motor_noise.step(h)
        intent = self.intent + rate * h
        intent = min(max(intent, -p.hand_range), p.hand_range)
        self._intent_rate = (intent - self.intent) / h
        self.intent = intent
        # hand impedance (semi-implicit Euler)
        acc = (tau_phys - p.hand_damping * self.hand_rate
               - p.hand_stiffness * (self.hand_yaw - self.intent)) / p.hand_inertia
        self.hand_rate += h * acc
        self.hand_yaw += h * self.hand_rate
        self.t = t + h

    # ------------------------------------------------------------------ info
    def describe(self) -> str:
        """One line naming the subject and the condition."""
        p = self.params
        return (f"simulated operator {p.name} (visual delay {p.visual_delay:g} s, haptic delay "
                f"{p.haptic_delay:g} s, gain {p.gain:g} 1/s, feedback {'on' if self.feedback_enabled else 'off'})")


def params_from_mapping(base: SubjectParams, values: Mapping[str, Any]) -> SubjectParams:
    """``base`` with the finite numeric overrides in ``values`` (NaN = keep the base value)."""
    changes = {}
    for name in SubjectParams.numeric_fields():
        if name in values:
            v = values[name]
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isnan(float(v)):
                continue
            changes[name] = v
    return base.replace(**changes) if changes else base
