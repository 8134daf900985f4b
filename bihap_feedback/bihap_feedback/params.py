"""Parameters of the error-adaptive feedback strategy (no ROS imports).

Every constant of paper section III-B, and every constant the paper leaves open,
is a field of :class:`FeedbackParams` with a documented unit, default and range.
The range metadata is the single source for :meth:`FeedbackParams.validate`, the
node's ROS parameter descriptors and the README's parameter table.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping

__all__ = ["FeedbackParams", "ParamSpec", "param_specs", "markdown_table", "NODE_PARAMETERS", "PARAMETERS",
           "FeedbackNodeConfig", "feedback_node_config", "check_parameter_changes"]


@dataclass(frozen=True)
class ParamSpec:
    """Unit, range and meaning of one parameter.

    ``low``/``high`` bound the value; ``low_open``/``high_open`` make a bound strict.
    """

    name: str
    default: float
    unit: str
    low: float
    high: float
    description: str
    low_open: bool = False
    high_open: bool = False

    def check(self, value: Any) -> None:
        """Raise ValueError when ``value`` is not a finite number inside the range."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{self.name}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: must be finite, got {value}")
        too_low = value <= self.low if self.low_open else value < self.low
        too_high = value >= self.high if self.high_open else value > self.high
        if too_low or too_high:
            lo = "(" if self.low_open else "["
            hi = ")" if self.high_open else "]"
            raise ValueError(
                f"{self.name}: {value:g} {self.unit} is outside {lo}{_num(self.low)}, "
                f"{_num(self.high)}{hi}"
            )

    def range_text(self) -> str:
        """The range in interval notation, e.g. ``(0, 0.1]``."""
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"{lo}{_num(self.low)}, {_num(self.high)}{hi}"


def _num(x: float) -> str:
    return "pi" if x == math.pi else f"{x:g}"


def _p(
    default: float,
    unit: str,
    low: float,
    high: float,
    description: str,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> Any:
    return field(
        default=default,
        metadata={
            "unit": unit,
            "low": low,
            "high": high,
            "description": description,
            "low_open": low_open,
            "high_open": high_open,
        },
    )


@dataclass(frozen=True)
class FeedbackParams:
    """Parameters of :class:`bihap_feedback.strategy.FeedbackStrategy`.

    Defaults: the paper's controller (K_e = 2.5, B_e = 1, theta_s = 0.028 rad,
    theta_n = 0.056 rad) plus documented choices for what the paper leaves open.
    All fields are floats so that each maps onto one ROS double parameter.
    """

    # --- impedance law and thresholds at the reference workload (paper values) ---
    stiffness: float = _p(
        2.5, "N·m/rad", 0.0, 100.0,
        "K_e of the law K_e e + B_e de/dt at the reference workload (paper: 2.5); the law is "
        "in the paper's units, torque_scale maps it to device torque")
    damping: float = _p(
        1.0, "N·m·s/rad", 0.0, 100.0,
        "B_e at the reference workload (paper: 1)")
    theta_s: float = _p(
        0.028, "rad", 1e-4, math.pi, "success threshold at the reference workload (paper: 0.028)")
    theta_n: float = _p(
        0.056, "rad", 1e-4, math.pi, "near-target threshold at the reference workload (paper: 0.056)")
    hysteresis: float = _p(
        0.15, "1", 0.0, 0.5,
        "leaving a band outward needs |e| >= threshold*(1+hysteresis); also widens the rate "
        "thresholds of OVERSHOOT/FAILURE exits")

    # --- workload estimate l_t = sigmoid(w . (lam phi_{t-1} + (1-lam) phi_t) - bias) ---
    workload_weight_error: float = _p(
        8.0, "1/rad", 0.0, 1000.0, "w for |e|")
    workload_weight_error_rate: float = _p(
        1.0, "s/rad", 0.0, 1000.0, "w for |de/dt|")
    workload_weight_torque: float = _p(
        40.0, "1/(N·m)", 0.0, 1.0e5, "w for |tau| delivered at the previous step")
    workload_weight_vibration: float = _p(
        1.0, "1", 0.0, 1000.0, "w for the vibration amplitude delivered at the previous step")
    workload_weight_success: float = _p(
        0.0, "1", 0.0, 1000.0,
        "w for the success indicator sigma (1 when the previous state was REACHED); 0 by "
        "default: with w >= 0 a success could only raise the workload")
    workload_bias: float = _p(
        2.0, "1", -100.0, 100.0,
        "subtracted inside the logistic (not in the paper: with w, phi >= 0 the paper's "
        "l_t could never fall below 0.5); at rest l = sigmoid(-bias) = 0.12")
    workload_smoothing: float = _p(
        0.5, "1", 0.0, 1.0, "lambda, weight of phi_{t-1}", high_open=True)
    workload_reference: float = _p(
        0.5, "1", 0.0, 1.0, "workload at which thresholds and gains equal the values above",
        low_open=True, high_open=True)
    threshold_adaptation: float = _p(
        0.5, "1", 0.0, 10.0,
        "kappa_theta: theta(l) = theta*(1 - kappa_theta*(l - l_ref)); 0 = fixed thresholds")
    gain_adaptation: float = _p(
        0.5, "1", 0.0, 10.0,
        "kappa_K: K(l) = K*(1 + kappa_K*(l - l_ref)), same for B; 0 = fixed gains")

    # --- rate estimation and goal handling ---
    rate_filter_time_constant: float = _p(
        0.06, "s", 0.0, 10.0,
        "first-order low-pass on de/dt and on the object yaw rate; 0 = raw finite differences")
    max_update_gap: float = _p(
        0.5, "s", 0.0, 60.0,
        "a longer gap between valid updates restarts rates, windows and timers",
        low_open=True)
    goal_jump_threshold: float = _p(
        0.25, "rad", 0.0, math.pi,
        "a goal change larger than this in one update is a new target: no derivative kick, "
        "no overshoot from the jump, stall timer restarted", low_open=True)

    # --- overshoot ---
    overshoot_window: float = _p(
        1.0, "s", 0.0, 60.0,
        "Delta: an error zero crossing at most this long ago can start OVERSHOOT",
        low_open=True)
    overshoot_rate_threshold: float = _p(
        0.05, "rad/s", 0.0, 100.0,
        "|de/dt| and the object's rate away from the goal must reach this to enter OVERSHOOT")
    overshoot_gain: float = _p(
        1.0, "1", 0.0, 10.0,
        "counter-torque in OVERSHOOT = overshoot_gain*(K_e e + B_e de/dt)")
    overshoot_vibration_amplitude: float = _p(
        0.0, "1", 0.0, 1.0,
        "optional vibration cue while in OVERSHOOT (0 = torque only)")

    # --- failure ---
    stall_rate_threshold: float = _p(
        0.05, "rad/s", 0.0, 100.0,
        "the object counts as stalled (de/dt ~ 0) while |object yaw rate| is below this")
    stall_hold_time: float = _p(
        1.0, "s", 0.0, 600.0,
        "stalled with |e| >= theta_s for this long -> FAILURE", low_open=True)
    failure_vibration_amplitude: float = _p(
        0.8, "1", 0.0, 1.0, "vibration amplitude of the FAILURE alert")
    vibration_frequency: float = _p(
        200.0, "Hz", 100.0, 300.0,
        "vibration carrier frequency (Pacinian range; 150-250 Hz feels best)")

    # --- device: scaling, saturation, momentum budget ---
    torque_sign: float = _p(
        1.0, "1", -1.0, 1.0,
        "+1: torque has the sign of e = goal - object (guides the device toward the goal); "
        "-1: reversed (virtual coupling when the goal is the operator's own device pose)")
    torque_scale: float = _p(
        0.1, "1", 0.0, 10.0,
        "device torque = torque_scale*(K_e e + B_e de/dt) before saturation", low_open=True)
    torque_limit: float = _p(
        0.03, "N·m", 0.0, 0.1, "saturation |tau| <= torque_limit (device renders ~0.01-0.03)",
        low_open=True)
    washout_time_constant: float = _p(
        1.0, "s", 0.0, 60.0,
        "high-pass washout of sustained torque (a constant command decays as exp(-t/T)); "
        "0 = off")
    flywheel_inertia: float = _p(
        4.8e-5, "kg·m²", 0.0, 1.0, "flywheel inertia J (paper: 4.8e-5)", low_open=True)
    flywheel_speed_limit: float = _p(
        300.0, "rad/s", 0.0, 1.0e4, "flywheel speed limit of the device", low_open=True)
    momentum_soft_fraction: float = _p(
        0.7, "1", 0.0, 1.0,
        "torque is tapered linearly to 0 as the predicted wheel speed in the push direction "
        "goes from this fraction of the limit to the limit", high_open=True)
    momentum_lookahead: float = _p(
        0.1, "s", 0.0, 10.0,
        "horizon over which the wheel speed is predicted for the taper; with an update "
        "period <= this, the command alone never pushes the wheel past the limit")

    # ------------------------------------------------------------------ API
    def validate(self) -> "FeedbackParams":
        """Check every field and the cross-field rules; return self.

        Raises:
            ValueError: with the offending parameter's name, value and allowed range.
        """
        for spec in param_specs():
            spec.check(getattr(self, spec.name))
        if self.torque_sign not in (-1.0, 1.0):
            raise ValueError(f"torque_sign: must be +1 or -1, got {self.torque_sign:g}")
        if not self.theta_s * (1.0 + self.hysteresis) < self.theta_n:
            raise ValueError(
                f"theta_n ({self.theta_n:g} rad) must exceed theta_s*(1+hysteresis) "
                f"({self.theta_s * (1.0 + self.hysteresis):g} rad)")
        lowest_theta = 1.0 - self.threshold_adaptation * (1.0 - self.workload_reference)
        if lowest_theta <= 0.0:
            raise ValueError(
                f"threshold_adaptation: {self.threshold_adaptation:g} with workload_reference "
                f"{self.workload_reference:g} would drive thresholds to <= 0 at high workload; "
                f"need threshold_adaptation < {1.0 / (1.0 - self.workload_reference):g}")
        lowest_gain = 1.0 - self.gain_adaptation * self.workload_reference
        if lowest_gain < 0.0:
            raise ValueError(
                f"gain_adaptation: {self.gain_adaptation:g} with workload_reference "
                f"{self.workload_reference:g} would make gains negative at low workload; "
                f"need gain_adaptation <= {1.0 / self.workload_reference:g}")
        return self

    def replace(self, **changes: float) -> "FeedbackParams":
        """A validated copy with ``changes`` applied (raises ValueError, TypeError)."""
        return dataclasses.replace(self, **changes).validate()

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "FeedbackParams":
        """Build from a mapping of field names; unknown names raise ValueError."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown feedback parameter(s): {', '.join(unknown)}")
        return cls(**{k: float(v) for k, v in values.items()}).validate()

    def as_dict(self) -> dict[str, float]:
        """Field name -> value."""
        return dataclasses.asdict(self)


def param_specs() -> Iterator[ParamSpec]:
    """The :class:`ParamSpec` of every :class:`FeedbackParams` field, in field order."""
    for f in dataclasses.fields(FeedbackParams):
        m = f.metadata
        yield ParamSpec(
            name=f.name,
            default=f.default,
            unit=m["unit"],
            low=m["low"],
            high=m["high"],
            description=m["description"],
            low_open=m["low_open"],
            high_open=m["high_open"],
        )


def markdown_table() -> str:
    """The parameter table for the README (name, unit, default, range, meaning)."""
    rows = ["| parameter | unit | default | range | meaning |", "|---|---|---|---|---|"]
    for s in param_specs():
        rows.append(
            f"| `{s.name}` | {s.unit} | {s.default:g} | {s.range_text()} | "
            f"{s.description.replace('|', chr(92) + '|')} |")
    return "\n".join(rows)


# Validate the defaults once at import so a bad edit fails loudly.
FeedbackParams().validate()


# ---------------------------------------------------------------- the node's parameter table
from bihap_common.params import Param  # noqa: E402 - rclpy-free

#: node-level parameters (not strategy ones); units in the descriptions
NODE_PARAMETERS: tuple[Param, ...] = (
    Param("rate_hz", 25.0, "keep-alive rate: the command is republished at least this often (Hz, node clock); "
          "with event_driven false, the only control rate", 1.0, 1000.0),
    Param("event_driven", True,
          "step on every new object pose / goal / device connection change (else only on the timer)"),
    Param("input_timeout", 0.2, "object pose / fallback target / device state older than this is stale (s)",
          0.001, 10.0),
    Param("task_goal_timeout", 0.0, "a task goal older than this no longer counts (s); 0 = holds until replaced",
          0.0, 3600.0),
    Param("goal_fallback_to_target", True, "use /bihap/end_effect_target as the goal while no task goal is known"),
)

#: every parameter of feedback_node: NODE_PARAMETERS, then one per FeedbackParams field
PARAMETERS: tuple[Param, ...] = NODE_PARAMETERS + tuple(
    Param(spec.name, float(spec.default), f"{spec.description} ({spec.unit}, {spec.range_text()})",
          float(spec.low), float(spec.high)) for spec in param_specs())


@dataclass(frozen=True)
class FeedbackNodeConfig:
    """feedback_node's configuration: the strategy's parameters and the node-level ones (see
    :data:`NODE_PARAMETERS`)."""

    strategy: FeedbackParams
    rate_hz: float = 25.0
    event_driven: bool = True
    input_timeout: float = 0.2
    task_goal_timeout: float = 0.0
    goal_fallback_to_target: bool = True


def feedback_node_config(values: Mapping[str, Any]) -> FeedbackNodeConfig:
    """The :class:`FeedbackNodeConfig` of the parameter ``values`` (name -> value); ValueError
    (naming the parameter) for a strategy value outside its range (open bounds included)."""
    strategy = FeedbackParams.from_mapping({s.name: values[s.name] for s in param_specs()})
    return FeedbackNodeConfig(strategy=strategy, rate_hz=float(values["rate_hz"]),
                              event_driven=bool(values["event_driven"]),
                              input_timeout=float(values["input_timeout"]),
                              task_goal_timeout=float(values["task_goal_timeout"]),
                              goal_fallback_to_target=bool(values["goal_fallback_to_target"]))


def check_parameter_changes(changes: Mapping[str, Any], current: FeedbackParams) -> None:
    """Validate a run-time parameter change as a whole; ValueError with the reason."""
    node = {p.name: p for p in NODE_PARAMETERS}
    strategy_names = {s.name for s in param_specs()}
    for name, value in changes.items():
        if name in node:
            prm = node[name]
            if isinstance(prm.default, bool):
                if not isinstance(value, bool):
                    raise ValueError(f"{name}: expected a bool, got {value!r}")
            elif isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not prm.min <= value <= prm.max:
                raise ValueError(f"{name}: {value!r} is outside [{prm.min:g}, {prm.max:g}]")
    strategy_changes = {k: v for k, v in changes.items() if k in strategy_names}
    if strategy_changes:
        for name, value in strategy_changes.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name}: expected a number, got {value!r}")
        dataclasses.replace(current, **{k: float(v) for k, v in strategy_changes.items()}).validate()
