"""The game's closed loop in one process, without ROS (for fast validation and sweeps).

    simulated operator ──hand yaw──► DeviceEmulator (1 kHz) ──IMU yaw = EF_t──► plant ──cube yaw──► game
          ▲   ▲                         ▲   │ torque sensor (500 Hz)                      │           │ goal
          │   └─────── reaction torque ─┼───┘                                             ▼           ▼
          └── screen (goal, cube) ──────┴── TorqueCommand ◄── FeedbackStrategy (25 Hz) ◄── cube yaw, goal

Per control step k (t_k = k·dt, dt = 0.04 s, the simulator's step):

1. the plant's cube yaw y_k is scored by :class:`~bihap_eval.game.rules.Game`, which gives
   the goal for the screen and the feedback;
2. :class:`bihap_feedback.strategy.FeedbackStrategy` turns (goal, y_k, flywheel speed
   from the last MotorState) into a torque/vibration command, handed to the emulator
   as a protocol ``TorqueCommand``;
3. the operator sees the frame (goal, y_k) and the commanded vibration;
4. the emulator and the operator run together for dt in 1 ms ticks: every
   torque-sensor sample (500 Hz) is the torque on the operator's hand, and the
   hand yaw holds the device at every tick;
5. EF_t = the yaw of the device's latest fused IMU quaternion relative to its value
   at t = 0 (the bridge's recentring), read at the start of the step, goes to the
   plant, which gives y_{k+1} (one control step of transport delay, as in lockstep).

The plant is a **stand-in** by default (:class:`FirstOrderPlant`): the cube follows
EF_t as a rate-limited first-order lag with small coloured jitter, with values
chosen to resemble the policy's step/sine behaviour in the paper (rise time
0.22 s for a 0.5 rad step and 0.54 s for 1 rad, Table II). It is not the MuJoCo
hand; :class:`HandSimPlant` runs the real ``bihap_sim.hand_sim.HandSim`` with any
policy callable instead. Numbers from this module come from a simulated operator
and (by default) a stand-in plant; say so wherever they are shown.

Run a sweep: ``./bihap python -m bihap_eval.experiments.game.in_process --trials 3`` (~1.4 s per
60 s trial here). Measured with it (simulated operators, stand-in plant, 3 trials
per cell, seeds 0-2, 60 s trials; mean fit count out of 1500 steps)::

    | scene      | feedback |   A |   B |   C |   D |   E | mean |
    | discrete   | on       | 972 | 977 | 791 | 781 | 968 |  898 |
    | discrete   | off      | 952 | 920 | 788 | 577 | 900 |  827 |
    | continuous | on       | 790 | 945 | 716 | 761 | 768 |  796 |
    | continuous | off      | 781 | 926 | 683 | 702 | 764 |  771 |

Feedback on scored more in 27 of the 30 paired trials (statsmodels MixedLM,
fit_count ~ feedback + scene, random intercept per subject: beta = 47.6 ± 17.5,
p = 0.006; the paper's people: 26.98 ± 12.46, p = 0.030). Subject D (high gain,
no lead) gains most: the strategy's damping term brakes its overshooting
approaches. These are properties of the model, not evidence about people.
"""
from __future__ import annotations

import argparse
import json
import math
import random
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Protocol

import numpy as np

from bihap_device import protocol as proto
from bihap_device.emulator import DeviceEmulator
from bihap_eval.game.rules import Game, GameConfig, GameStep
from bihap_eval.simulated_operator.model import SimulatedOperator, SubjectParams, subject
from bihap_feedback.strategy import FeedbackParams, FeedbackStrategy
from bihap_sim.hand_sim import CONTROL_DT


class Plant(Protocol):
    """What the loop needs from a hand + policy: cube yaw following the target yaw."""

    def reset(self, initial_yaw: float) -> float:
        """Restart with the cube at ``initial_yaw`` (rad); returns the cube yaw."""

    def step(self, target_yaw: float) -> tuple[float, bool]:
        """One control step toward ``target_yaw`` (rad): (cube yaw (rad), dropped)."""


@dataclass(frozen=True)
class PlantParams:
    """Stand-in plant: rate-limited first-order lag + OU jitter (rad, s)."""

    time_constant: float = 0.10   #: s, first-order lag of the cube behind EF_t
    max_rate: float = 2.0         #: rad/s, the fingers' fastest cube rotation
    jitter: float = 0.008         #: rad rms, slow wobble of the cube around the target (policy imprecision)
    jitter_time: float = 0.5      #: s, correlation time of the wobble
    dt: float = CONTROL_DT        #: s per step


class FirstOrderPlant:
    """A stand-in for hand + policy (documented in the module docstring); never drops the cube."""

    def __init__(self, params: PlantParams | None = None, seed: int = 0) -> None:
        self.params = params or PlantParams()
        self.seed = int(seed)
        self.reset(0.0)

    def reset(self, initial_yaw: float = 0.0) -> float:
        self._rng = random.Random(self.seed)
        self._base = float(initial_yaw)
        self._wobble = 0.0
        return self._base

    def step(self, target_yaw: float) -> tuple[float, bool]:
        p = self.params
        if math.isfinite(target_yaw):
            a = -math.expm1(-p.dt / p.time_constant) if p.time_constant > 0.0 else 1.0
            move = a * (target_yaw - self._base)
            lim = p.max_rate * p.dt
            self._base += min(max(move, -lim), lim)
        if p.jitter > 0.0:
            b = math.exp(-p.dt / p.jitter_time)
            self._wobble = b * self._wobble + p.jitter * math.sqrt(1.0 - b * b) * self._rng.gauss(0.0, 1.0)
        return self._base + self._wobble, False


class HandSimPlant:
    """The real MuJoCo hand (``bihap_sim.hand_sim.HandSim``) driven by ``policy(obs61, goal7) -> action20``."""

    def __init__(self, policy: Callable[[np.ndarray, np.ndarray], np.ndarray], seed: int = 0) -> None:
        from bihap_sim.hand_sim import HandSim  # MuJoCo: imported only when used  # noqa: PLC0415 - lazy: bihap_sim imports gymnasium (and MuJoCo)

        self.policy = policy
        self.seed = int(seed)
        self.sim = HandSim()
        self._state = None

    def reset(self, initial_yaw: float = 0.0) -> float:
        self._state = self.sim.reset(seed=self.seed, initial_yaw=initial_yaw, goal_yaw=initial_yaw)
        return float(self._state.object_yaw)

    def step(self, target_yaw: float) -> tuple[float, bool]:
        if math.isfinite(target_yaw):
            self.sim.set_goal_yaw(target_yaw, near_object=True)  # as the sim node: the short way
        st = self.sim.state()
        action = np.asarray(self.policy(st.observation, st.goal), dtype=np.float64)
        self._state = self.sim.step(action)
        return float(self._state.object_yaw), bool(self._state.dropped)


@dataclass(frozen=True)
class LoopConfig:
    """One trial of the closed loop."""

    scene: str = "discrete"                 #: game scene
    subject: str = "A"                      #: simulated subject A-E
    feedback_enabled: bool = True           #: False: the ablation device (operator feels nothing)
    seed: int = 0                           #: trial seed: game schedule, noise, device, plant
    game: GameConfig | None = None          #: None: GameConfig(scene=scene)
    subject_params: SubjectParams | None = None  #: None: subject(subject)
    plant: PlantParams = field(default_factory=PlantParams)
    feedback_params: Any = None             #: bihap_feedback FeedbackParams; None: its defaults
    control_period: float = CONTROL_DT      #: s


@dataclass
class TrialResult:
    """A trial's score and per-step trace (numpy arrays, one entry per control step)."""

    config: LoopConfig
    fit_count: int
    targets_completed: int
    steps: int                              #: scored steps
    trace: dict[str, np.ndarray]
    wall_time: float                        #: s of wall clock the trial took
    plant_name: str = "stand-in plant"      #: which plant ran ("stand-in plant" or the plant's class name)

    def summary(self) -> dict[str, Any]:
        """A flat dict (JSON-able) of the trial's numbers."""
        tr = self.trace
        scored = tr["scoring"].astype(bool)
        err = tr["error"][scored]
        return {
            "scene": self.config.scene, "subject": self.config.subject,
            "feedback": "on" if self.config.feedback_enabled else "off", "seed": self.config.seed,
            "fit_count": self.fit_count, "targets_completed": self.targets_completed,
            "scored_steps": self.steps,
            "rmse_error": float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan,
            "mean_abs_torque": float(np.mean(np.abs(tr["torque_command"][scored]))) if err.size else math.nan,
            "torque_active_share": float(np.mean(tr["torque_command"][scored] != 0.0)) if err.size else math.nan,
            "hand_path_length": float(np.sum(np.abs(np.diff(tr["hand_yaw"])))),
            "source": "simulated operator, " + self.plant_name,
            "wall_time_s": round(self.wall_time, 3),
        }


def _imu_yaw(msg: Any) -> float | None:
    """Yaw (rad) of a fused-quaternion ImuSample, None when the quaternion is not valid."""
    if not getattr(msg, "quat_valid", False):
        return None
    x, y, z, w = msg.quat_x, msg.quat_y, msg.quat_z, msg.quat_w
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def run_trial(config: LoopConfig, plant: Plant | None = None, *, initial_yaw: float = 0.0) -> TrialResult:
    """Play one trial of the game in process; see the module docstring."""

    started = time.perf_counter()
    dt = config.control_period
    seed = int(config.seed)
    game_cfg = config.game if config.game is not None else GameConfig(scene=config.scene)
    game = Game(game_cfg, seed)
    params = config.subject_params if config.subject_params is not None else subject(config.subject)
    op = SimulatedOperator(params, seed=seed * 7919 + 1, feedback_enabled=config.feedback_enabled,
                           initial_yaw=0.0)
    stand_in = plant is None
    if plant is None:
        plant = FirstOrderPlant(config.plant, seed=seed * 104729 + 2)
    y = plant.reset(initial_yaw)
    dropped = False
    strategy = FeedbackStrategy(config.feedback_params if config.feedback_params is not None
                                else FeedbackParams())
    emu = DeviceEmulator(seed=seed * 15485863 + 3)
    tick = emu.dt
    ticks_per_step = int(round(dt / tick))
    if abs(ticks_per_step * tick - dt) > 1e-9:
        raise ValueError(f"control period {dt} s is not a whole number of device ticks ({tick} s)")

    latest = {"speed": None, "imu_yaw": None}
    torque_samples: list[tuple[float, float]] = []

    def on_message(msg: Any) -> None:
        if isinstance(msg, proto.TorqueSensorSample):
            torque_samples.append((msg.stamp_us * 1e-6, msg.torque_z))
        elif isinstance(msg, proto.ImuSample):
            yaw = _imu_yaw(msg)
            if yaw is not None:
                latest["imu_yaw"] = yaw
        elif isinstance(msg, proto.MotorState):
            latest["speed"] = msg.speed

    emu.on_message = on_message
    emu.set_hand_orientation(op.hand_yaw)
    emu.step(1.0 / emu.options.imu.rate)  # the first IMU sample fixes the zero (recentre)
    emu.pop_messages()
    yaw_zero = latest["imu_yaw"] if latest["imu_yaw"] is not None else 0.0
    ef_unwrapped, ef_prev = 0.0, yaw_zero
    t_dev0 = emu.time                    # device time of the loop's t = 0

    keys = ("t", "goal", "object_yaw", "error", "region", "in_fit", "scoring", "hand_yaw", "intent",
            "end_effect_target", "torque_command", "vibration", "task_state", "felt_torque",
            "sensor_torque")
    rec: dict[str, list[float]] = {k: [] for k in keys}
    k = 0
    step: GameStep | None = None
    sensor_mean = 0.0
    while True:
        t = k * dt
        step = game.update(t, y)
        if step is None:                 # cannot happen with increasing t; guard anyway
            raise RuntimeError("the game dropped a control step")
        # EF_t at the start of the step (what the policy sees with observation k)
        if latest["imu_yaw"] is not None:
            d = math.remainder(latest["imu_yaw"] - ef_prev, 2.0 * math.pi)
            ef_unwrapped += d
            ef_prev = latest["imu_yaw"]
        ef = ef_unwrapped
        fb = strategy.update(t, step.next_goal, y, dropped=dropped, flywheel_speed=latest["speed"])
        emu.handle(proto.TorqueCommand(torque=fb.torque, vibration_amplitude=fb.vibration_amplitude,
                                       vibration_frequency=fb.vibration_frequency))
        op.observe_visual(t, step.next_goal, y)
        op.observe_vibration(t, fb.vibration_amplitude)
        for name, value in (("t", t), ("goal", step.goal), ("object_yaw", y), ("error", step.error),
                            ("region", int(step.region)), ("in_fit", step.in_fit),
                            ("scoring", step.scoring), ("hand_yaw", op.hand_yaw), ("intent", op.intent),
                            ("end_effect_target", ef), ("torque_command", fb.torque),
                            ("vibration", fb.vibration_amplitude), ("task_state", int(fb.state)),
                            ("felt_torque", op.state().felt_torque), ("sensor_torque", sensor_mean)):
            rec[name].append(float(value))
        if step.finished:
            break
        # device + operator for one control period, 1 ms ticks
        n_samples, acc = 0, 0.0
        for j in range(1, ticks_per_step + 1):
            emu.advance_to(t_dev0 + t + j * tick)
            for ts, tau in torque_samples:
                op.observe_torque(ts - t_dev0, tau)
                acc += tau
                n_samples += 1
            torque_samples.clear()
            op.advance_to(t + j * tick)
            emu.set_hand_orientation(op.hand_yaw)
        emu.pop_messages()               # everything was seen through on_message
        sensor_mean = acc / n_samples if n_samples else 0.0
        y, dropped = plant.step(ef)
        k += 1
    trace = {name: np.asarray(values) for name, values in rec.items()}
    scored = int(np.count_nonzero(trace["scoring"]))
    return TrialResult(config, step.fit_count, step.targets_completed, scored, trace,
                       time.perf_counter() - started,
                       "stand-in plant" if stand_in else type(plant).__name__)


def sweep(subjects: Iterable[str] = "ABCDE", scenes: Iterable[str] = ("discrete", "continuous"),
          feedback: Iterable[bool] = (True, False), trials: int = 1, *, seed: int = 0,
          trial_duration: float | None = None, progress: Callable[[str], None] | None = None) -> list[dict]:
    """Every (scene, subject, feedback, trial) as a summary row. Trial i has seed ``seed + i``
    for every subject and condition, so on/off trials share the target schedule."""
    rows = []
    for scene in scenes:
        for name in subjects:
            for fb in feedback:
                for i in range(trials):
                    game = GameConfig(scene=scene) if trial_duration is None else \
                        GameConfig(scene=scene, trial_duration=trial_duration)
                    res = run_trial(LoopConfig(scene=scene, subject=name, feedback_enabled=fb,
                                               seed=seed + i, game=game))
                    row = res.summary()
                    rows.append(row)
                    if progress is not None:
                        progress(f"{scene:10s} {name} feedback {row['feedback']:3s} trial {i}: "
                                 f"fit {row['fit_count']:4d}, targets {row['targets_completed']:2d} "
                                 f"({row['wall_time_s']:.1f} s)")
    return rows


def table(rows: list[dict]) -> str:
    """Markdown table of mean fit counts: scene × feedback rows, subjects as columns."""
    subjects = sorted({r["subject"] for r in rows})
    lines = ["| scene | feedback | " + " | ".join(subjects) + " | mean |",
             "|---|---|" + "---|" * (len(subjects) + 1)]
    for scene in ("discrete", "continuous"):
        for fb in ("on", "off"):
            cells, means = [], []
            for s in subjects:
                v = [r["fit_count"] for r in rows if r["scene"] == scene and r["feedback"] == fb
                     and r["subject"] == s]
                if v:
                    means.append(float(np.mean(v)))
                    cells.append(f"{np.mean(v):.0f}")
                else:
                    cells.append("—")
            if means:
                lines.append(f"| {scene} | {fb} | " + " | ".join(cells) + f" | {np.mean(means):.0f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """CLI: run a sweep with the stand-in plant and print the fit-count table (simulated operator)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", default="ABCDE")
    ap.add_argument("--scenes", default="discrete,continuous")
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None, help="trial_duration (s); default: the game's")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = ap.parse_args(argv)
    rows = sweep(a.subjects, a.scenes.split(","), (True, False), a.trials, seed=a.seed,
                 trial_duration=a.duration, progress=lambda s: print(s, file=sys.stderr, flush=True))
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        print("Fit counts (mean over trials) from a SIMULATED operator and a stand-in plant:")
        print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["CONTROL_DT", "FirstOrderPlant", "HandSimPlant", "LoopConfig", "Plant", "PlantParams",
           "TrialResult", "main", "run_trial", "sweep", "table"]
