"""The telemanipulation game of the paper (section IV-C), as an rclpy-free core.

The operator turns the device; the policy turns the cube; the game shows a target
orientation for the cube's yaw and scores how well the cube is kept on it.

Per control step (one :meth:`Game.update` per step, e.g. per ``/bihap/object/pose``):

* error e = wrap(goal − object yaw) ∈ [−π, π) (rad, CCW positive, REP-103);
* region (the colours on the paper's screen, Fig. 5b): WHITE |e| < θ_s, BLUE
  |e| < θ_n, GREEN beyond (θ_s = 0.028 rad, θ_n = 0.056 rad: the paper's controller);
* fit count (Eq. 10): one point per scored step with |e| ≤ the fit tolerance
  (±1.6°; same definition as :func:`bihap_eval.metrics.fit_count`);
* a target is *completed* when |e| ≤ tolerance has been held for the hold time
  (1.6 s) — the hold starts at the first step inside and completes at the first step
  at least ``hold_time`` later with every step in between inside (the definition of
  :func:`bihap_eval.metrics.count_completions`; after a completion the error must
  leave the band before the next one can count).

Scenes (target schedules, both seeded and fully determined by ``(config, seed)``):

``discrete``
    jumping targets. Target i+1 = target i ± U(min_jump, max_jump) (sign drawn,
    reflected to stay within center ± target_range). The target jumps to the next one
    as soon as it is completed, or after ``target_timeout`` s without completion
    (not counted). Target i is the same for every run with the same seed, whatever
    the operator does, so conditions (feedback on/off) are paired.
``continuous``
    a smoothly moving target, the quasi-random sum of sines of manual-control
    tracking studies: θ(τ) = center + Σ_k a_k sin(2π f r_k τ + φ_k), frequency ratios
    r = (1, 1.73, 2.89) (no common period), a_k ∝ 1/r_k with Σ a_k =
    ``continuous_amplitude`` (so |θ − center| never exceeds it), phases φ_k drawn
    from the seed. A completion does not move the target.

Trial timing: the first update sets t0. For ``warmup`` s the goal holds at the
trial's start goal (center for discrete, θ(0) for continuous) and nothing is
scored; the ``trial_duration`` s after it are scored; the first step with
elapsed ≥ trial_duration is returned with ``finished = True`` and ends the trial.

Defaults and why: the paper gives neither the trial length nor the schedule. At the
simulator's 25 Hz a 60 s trial has 1500 scored steps, so the paper's fit counts
(378–619 per trial, Table III) are 25–41 % of the steps inside ±1.6°, a plausible
share for a 0.028 rad band with a ~0.2 s visual reaction time; 60 s is also the
shortest round length that can hold the best count (619 steps = 24.8 s inside) with
room for the approaches. Discrete jumps of 0.15–0.6 rad within ±0.6 rad stay inside
the range the policy was tested on (|θ| ≤ 0.5 rad sines, 0.5 rad squares, Table I/II)
and need a clear movement each; a 10 s timeout keeps a trial moving. The continuous
target (amplitude 0.5 rad, base frequency 0.08 Hz: rms speed 0.16 rad/s, peak
0.39 rad/s, 90 % of the time below 0.27 rad/s) moves fast enough that an operator
with a ~0.2 s visual delay leaves ±1.6° often, and slow enough to be followed:
with the simulated operators of :mod:`bihap_eval.simulated_operator.model` and the stand-in plant
of :mod:`bihap_eval.experiments.game.in_process` it scores fewer points than the discrete scene on
average (796 vs 898 with feedback, 771 vs 827 without; simulated operators, 3
trials per cell), as the paper's continuous counts (~470–500 against ~570–590) do.
A slower 0.05 Hz target was easier than the discrete scene for every simulated
subject. Those simulated operators score higher than the paper's people (about
50–65 % of the steps rather than 25–41 %).

Bad input: a non-finite or non-increasing time is dropped and counted
(``Game.rejected``, ``update`` returns None); a non-finite object yaw at a valid
time is a step without a point that also breaks a hold (counted in
``Game.invalid_steps``).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from enum import IntEnum
from typing import Any, Iterable, Mapping

import numpy as np

#: Scenes of the game.
SCENES: tuple[str, ...] = ("discrete", "continuous")
#: Fit tolerance of Eq. 10: ±1.6°, in rad (equal to bihap_eval.metrics.FIT_TOLERANCE_RAD).
FIT_TOLERANCE_RAD: float = math.radians(1.6)
#: Hold time after which a target counts as completed (s).
HOLD_TIME_S: float = 1.6
#: Frequency ratios of the continuous target's sines (irrational-ish: no common period).
CONTINUOUS_RATIOS: tuple[float, ...] = (1.0, 1.73, 2.89)
#: Slack on time comparisons (s): 40 steps of 0.04 s must make 1.6 s.
_EPS = 1e-9


class GameError(ValueError):
    """An invalid game configuration (the message names the field)."""


class Region(IntEnum):
    """Screen regions; values equal the ``bihap_msgs/GameScore`` REGION_* constants."""

    WHITE = 0  #: |e| < theta_s (target reached)
    BLUE = 1   #: theta_s <= |e| < theta_n (near target)
    GREEN = 2  #: |e| >= theta_n (far from target)


def wrap_angle(x: float) -> float:
    """``x`` wrapped to [-pi, pi) (rad)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def region_of(error: float, theta_s: float, theta_n: float) -> Region:
    """Region of an error (rad): WHITE |e| < θ_s, BLUE |e| < θ_n, else GREEN (also for NaN)."""
    a = abs(error)
    if a < theta_s:
        return Region.WHITE
    if a < theta_n:
        return Region.BLUE
    return Region.GREEN


@dataclass(frozen=True)
class GameConfig:
    """Game parameters (SI: s, rad, Hz). Validated on construction (:class:`GameError`)."""

    scene: str = "discrete"              #: "discrete" (jumping) or "continuous" (moving)
    trial_duration: float = 60.0         #: scored length of a trial (s)
    warmup: float = 2.0                  #: unscored lead-in with the goal at the start goal (s)
    theta_s: float = 0.028               #: WHITE region half-width (rad), paper
    theta_n: float = 0.056               #: BLUE region half-width (rad), paper
    fit_tolerance: float = FIT_TOLERANCE_RAD  #: fit band half-width of Eq. 10 (rad), ±1.6°
    hold_time: float = HOLD_TIME_S       #: hold within the fit band that completes a target (s)
    center: float = 0.0                  #: centre of the target schedule (rad)
    target_range: float = 0.6            #: discrete: targets stay within center ± this (rad)
    min_jump: float = 0.15               #: discrete: smallest jump between targets (rad)
    max_jump: float = 0.6                #: discrete: largest jump between targets (rad)
    target_timeout: float = 10.0         #: discrete: jump on after this long without completion (s); 0 = never
    continuous_amplitude: float = 0.5    #: continuous: bound of |target - center| (rad)
    continuous_frequency: float = 0.08   #: continuous: frequency of the slowest sine (Hz)

    def __post_init__(self) -> None:
        if self.scene not in SCENES:
            raise GameError(f"scene must be one of {SCENES}, got {self.scene!r}")
        for f in fields(self):
            if f.name == "scene":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise GameError(f"{f.name} must be a finite number, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        positive = ("trial_duration", "theta_s", "theta_n", "fit_tolerance")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise GameError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("warmup", "hold_time", "target_timeout", "continuous_amplitude",
                     "continuous_frequency", "min_jump"):
            if getattr(self, name) < 0.0:
                raise GameError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.theta_s >= self.theta_n:
            raise GameError(f"theta_s ({self.theta_s}) must be < theta_n ({self.theta_n})")
        if self.theta_n >= math.pi or self.fit_tolerance >= math.pi:
            raise GameError("theta_n and fit_tolerance must be < pi")
        if not 0.0 < self.max_jump <= 2.0 * self.target_range:
            raise GameError(f"max_jump must be in (0, 2*target_range = {2 * self.target_range}], "
                            f"got {self.max_jump!r}")
        if self.min_jump > self.max_jump:
            raise GameError(f"min_jump ({self.min_jump}) must be <= max_jump ({self.max_jump})")
        if self.min_jump > self.target_range:
            raise GameError(f"min_jump ({self.min_jump}) must be <= target_range ({self.target_range}) "
                            "so that a jump from the centre fits")
        if self.target_range > math.pi / 2 or self.continuous_amplitude > math.pi / 2:
            raise GameError("target_range and continuous_amplitude must be <= pi/2 (a wrist turns ±90°)")
        if self.target_timeout and self.target_timeout <= self.hold_time:
            raise GameError(f"target_timeout ({self.target_timeout}) must be 0 or > hold_time ({self.hold_time})")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "GameConfig":
        """A config from the known keys of ``values`` (others ignored); GameError if invalid."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict."""
        return asdict(self)

    def replace(self, **changes: Any) -> "GameConfig":
        """A validated copy with ``changes``."""
        return replace(self, **changes)


@dataclass(frozen=True)
class GameStep:
    """The outcome of one control step. Angles in rad, times in s."""

    t: float                  #: time of the step (s, the caller's clock)
    elapsed: float            #: time since scoring began (s; negative during warm-up)
    scoring: bool             #: this step was scored (not warm-up, not finished)
    goal: float               #: goal yaw in force at this step (rad)
    next_goal: float          #: goal yaw in force after this step (differs after a discrete completion)
    object_yaw: float         #: object yaw as given (rad; NaN if it was not finite)
    error: float              #: wrap(goal - object yaw) (rad; NaN if the yaw was not finite)
    region: Region            #: WHITE / BLUE / GREEN (GREEN for an invalid yaw)
    in_fit: bool              #: |error| <= fit tolerance and the step was scored: one point
    fit_count: int            #: points so far (Eq. 10)
    targets_completed: int    #: targets held within tolerance for hold_time so far
    target_index: int         #: index of the target in force at this step (discrete; 0 for continuous)
    completed_now: bool       #: a target was completed at this step
    held_for: float           #: how long the current hold has lasted (s; 0 outside the band)
    finished: bool            #: the trial is over (this step was not scored)
    valid: bool               #: the object yaw was finite


def discrete_targets(config: GameConfig, seed: int, n: int) -> list[float]:
    """The first ``n`` targets of the discrete schedule (rad); target i depends only on (config, seed, i)."""
    c = config
    out: list[float] = []
    prev = c.center
    for i in range(n):
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, i])
        size = float(rng.uniform(c.min_jump, c.max_jump))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        up = c.center + c.target_range - prev       # room above / below (sum = 2 * target_range)
        down = prev - (c.center - c.target_range)
        room = up if sign > 0 else down
        if size > room:                             # does not fit: the other way (the larger room)
            sign = 1.0 if up >= down else -1.0
            size = min(size, max(up, down))         # >= target_range >= min_jump
        cand = min(max(prev + sign * size, c.center - c.target_range), c.center + c.target_range)
        out.append(float(cand))
        prev = cand
    return out


@dataclass(frozen=True)
class ContinuousTarget:
    """θ(τ) = center + Σ a_k sin(2π f_k τ + φ_k) (rad, τ in s since scoring began)."""

    center: float
    amplitudes: tuple[float, ...]
    frequencies: tuple[float, ...]
    phases: tuple[float, ...]

    @classmethod
    def make(cls, config: GameConfig, seed: int) -> "ContinuousTarget":
        """The seeded target of ``config`` (see the module docstring)."""
        inv = [1.0 / r for r in CONTINUOUS_RATIOS]
        amps = tuple(config.continuous_amplitude * w / sum(inv) for w in inv)
        freqs = tuple(config.continuous_frequency * r for r in CONTINUOUS_RATIOS)
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5C0])
        phases = tuple(float(x) for x in rng.uniform(0.0, 2.0 * math.pi, size=len(inv)))
        return cls(config.center, amps, freqs, phases)

    def __call__(self, tau: float) -> float:
        """Target yaw at ``tau`` s (rad)."""
        return self.center + sum(a * math.sin(2.0 * math.pi * f * tau + p)
                                 for a, f, p in zip(self.amplitudes, self.frequencies, self.phases))

    def rate(self, tau: float) -> float:
        """dθ/dτ (rad/s)."""
        return sum(a * 2.0 * math.pi * f * math.cos(2.0 * math.pi * f * tau + p)
                   for a, f, p in zip(self.amplitudes, self.frequencies, self.phases))


class Game:
    """One trial of the telemanipulation game; see the module docstring.

    Args:
        config: parameters (defaults: documented above).
        seed: seeds the target schedule.
    """

    def __init__(self, config: GameConfig | None = None, seed: int = 0) -> None:
        self.config = config if config is not None else GameConfig()
        self.seed = int(seed)
        self._continuous = ContinuousTarget.make(self.config, self.seed)
        self._targets: list[float] = []
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Start the trial again (same schedule); the next update sets t0."""
        self._t0: float | None = None
        self._t_last: float | None = None
        self._fit = 0
        self._completed = 0
        self._target_index = 0
        self._target_since: float | None = None   # time the current discrete target appeared
        self._hold_start: float | None = None
        self._armed = True
        self._finished = False
        self._last: GameStep | None = None
        self.rejected = 0        #: samples dropped (non-finite or non-increasing time)
        self.invalid_steps = 0   #: steps with a non-finite object yaw
        self._goal = self.start_goal

    @property
    def start_goal(self) -> float:
        """Goal during warm-up (rad): the centre (discrete) or θ(0) (continuous)."""
        if self.config.scene == "continuous":
            return self._continuous(0.0)
        return self.config.center

    @property
    def goal(self) -> float:
        """The goal in force now (rad): what to show/publish before the next update."""
        return self._goal

    @property
    def finished(self) -> bool:
        """The trial is over."""
        return self._finished

    @property
    def last_step(self) -> GameStep | None:
        """The latest step (None before the first update)."""
        return self._last

    @property
    def fit_count(self) -> int:
        """Points so far."""
        return self._fit

    @property
    def targets_completed(self) -> int:
        """Targets completed so far."""
        return self._completed

    def target(self, i: int) -> float:
        """Discrete target i (rad)."""
        if i >= len(self._targets):
            self._targets = discrete_targets(self.config, self.seed, max(2 * len(self._targets), i + 16))
        return self._targets[i]

    def goal_at_elapsed(self, elapsed: float) -> float:
        """Continuous scene: the target at ``elapsed`` s of scoring (rad)."""
        return self._continuous(elapsed)

    # ------------------------------------------------------------------ update
    def update(self, t: float, object_yaw: float) -> GameStep | None:
        """One control step at time ``t`` (s) with the cube's yaw (rad, wrapped or unwrapped).

        Returns the step, or None when the sample is dropped (time not finite or not
        increasing). After the trial has finished every call returns the final step.
        """
        if self._finished:
            return self._last
        try:
            t = float(t)
        except (TypeError, ValueError):
            self.rejected += 1
            return None
        if not math.isfinite(t) or (self._t_last is not None and t <= self._t_last):
            self.rejected += 1
            return None
        try:
            y = float(object_yaw)
        except (TypeError, ValueError):
            y = math.nan
        valid = math.isfinite(y)
        if not valid:
            self.invalid_steps += 1
        if self._t0 is None:
            self._t0 = t
        self._t_last = t
        c = self.config
        elapsed = t - self._t0 - c.warmup
        in_warmup = elapsed < -_EPS
        finished = not in_warmup and elapsed >= c.trial_duration - _EPS
        scoring = not in_warmup and not finished

        # goal in force at this step
        if in_warmup or finished:
            goal = self.start_goal if in_warmup else self._goal
        elif c.scene == "continuous":
            goal = self._continuous(max(elapsed, 0.0))
        else:
            if self._target_since is None:
                self._target_since = t
            elif c.target_timeout and t - self._target_since >= c.target_timeout - _EPS:
                self._next_target(t)
            goal = self.target(self._target_index)

        error = wrap_angle(goal - y) if valid else math.nan
        region = region_of(error, c.theta_s, c.theta_n) if valid else Region.GREEN
        inside = valid and abs(error) <= c.fit_tolerance
        in_fit = scoring and inside
        completed_now = False
        target_index = self._target_index if c.scene == "discrete" else 0
        held = 0.0
        if scoring:
            if in_fit:
                self._fit += 1
                if self._hold_start is None:
                    self._hold_start = t
                held = t - self._hold_start
                if self._armed and held >= c.hold_time - _EPS:
                    self._completed += 1
                    completed_now = True
                    self._armed = False
                    if c.scene == "discrete":
                        self._next_target(t)
            else:
                self._hold_start = None
                self._armed = True
        if finished:
            self._finished = True
            next_goal = goal
        elif c.scene == "discrete" and scoring:
            next_goal = self.target(self._target_index)
        else:
            next_goal = goal
        self._goal = next_goal
        step = GameStep(t=t, elapsed=elapsed, scoring=scoring, goal=goal, next_goal=next_goal,
                        object_yaw=y, error=error, region=region, in_fit=in_fit, fit_count=self._fit,
                        targets_completed=self._completed, target_index=target_index,
                        completed_now=completed_now, held_for=held, finished=finished, valid=valid)
        self._last = step
        return step

    def _next_target(self, t: float) -> None:
        """Move on to the next discrete target at ``t`` (a new hold must start)."""
        self._target_index += 1
        self._target_since = t
        self._hold_start = None
        self._armed = True


def play(config: GameConfig, seed: int, times: Iterable[float], object_yaws: Iterable[float]) -> list[GameStep]:
    """Run a whole trace through a fresh game (e.g. to re-score a recorded bag): every step kept."""
    game = Game(config, seed)
    out: list[GameStep] = []
    for t, y in zip(times, object_yaws):
        step = game.update(t, y)
        if step is None:
            continue
        out.append(step)
        if step.finished:
            break
    return out


__all__ = [
    "CONTINUOUS_RATIOS",
    "ContinuousTarget",
    "FIT_TOLERANCE_RAD",
    "Game",
    "GameConfig",
    "GameError",
    "GameStep",
    "HOLD_TIME_S",
    "Region",
    "SCENES",
    "discrete_targets",
    "play",
    "region_of",
    "wrap_angle",
]
