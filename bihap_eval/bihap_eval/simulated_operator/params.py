"""Parameters of the ``simulated_operator`` node (rclpy-free): the table and the pure function
turning their values into :class:`OperatorNodeConfig`.

The node's own parameters (``subject``, ``seed``, ``feedback_enabled``, ``clock``, ``rate``,
``torque_source``, ``initial_yaw``), then one double per numeric field of
:class:`bihap_eval.simulated_operator.model.SubjectParams` (NaN = the subject's value) that
overrides it. Units: s, rad, Hz, N*m (in each description).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param

from .model import SUBJECTS, SubjectParams, params_from_mapping, subject

__all__ = ["PARAMETERS", "NODE_PARAMETERS", "OVERRIDES", "CLOCK_MODES", "TORQUE_SOURCES", "OperatorNodeConfig",
           "operator_node_config"]

#: realtime: a timer at ``rate`` on the node clock; lockstep: one step per /clock message
CLOCK_MODES: tuple[str, ...] = ("realtime", "lockstep")
#: where the torque on the hand comes from: the device's torque sensor, or the feedback command
TORQUE_SOURCES: tuple[str, ...] = ("sensor", "command")

_FIELD_DOCS = {
    "visual_delay": "visual reaction delay (s)", "visual_noise": "visual error noise (rad rms)",
    "visual_noise_time": "visual noise correlation time (s)", "visual_deadband": "seen 'on target' dead zone (rad)",
    "visual_timeout": "no frame this long: no visual drive (s)", "gain": "visual-servo gain K (1/s)",
    "lead": "lead time constant T_L (s)", "pursuit_gain": "target-speed feed-forward (1)",
    "rate_filter_time": "low-pass of seen rates (s)", "jump_threshold": "goal change per frame seen as a jump (rad)",
    "max_speed": "largest intended hand speed (rad/s)", "motor_noise": "constant motor noise (rad/s rms)",
    "motor_noise_time": "motor noise correlation time (s)", "speed_noise": "signal-dependent speed error (1 rms)",
    "speed_noise_time": "speed error correlation time (s)", "hand_range": "intent limit (rad)",
    "hand_inertia": "hand + device inertia (kg m^2)", "hand_damping": "hand damping (N m s/rad)",
    "hand_stiffness": "hand stiffness (N m/rad)", "haptic_delay": "haptic cue delay (s)",
    "haptic_gain": "active following of the felt torque (rad/s per N m)",
    "haptic_threshold": "torque detection threshold (N m)", "haptic_filter_time": "low-pass of the felt torque (s)",
    "vibration_threshold": "vibration amplitude that alerts (1)",
    "vibration_slowdown": "intent-speed reduction while alerted (1)", "alert_hold": "alert outlasts vibration (s)",
    "integration_step": "model integration step (s, <= 0.002)",
}

#: the node's own parameters
NODE_PARAMETERS: tuple[Param, ...] = (
    Param("subject", "A", "simulated subject (see bihap_eval.simulated_operator.model.SUBJECTS), one of: "
          + ", ".join(sorted(SUBJECTS))),
    Param("seed", 0, "seed of the operator's noise", 0, 2**31 - 1),
    Param("feedback_enabled", True, "false: the device without feedback (the operator feels no torque, no vibration)"),
    Param("clock", "realtime", "realtime: timer at 'rate' on the node clock; lockstep: one step per /clock; one of: "
          + ", ".join(CLOCK_MODES), read_only=True),
    Param("rate", 100.0, "clock=realtime: integrate and publish at this rate (Hz, node clock)", 1.0, 1000.0),
    Param("torque_source", "sensor", "torque on the hand: device torque sensor, or the feedback command; one of: "
          + ", ".join(TORQUE_SOURCES)),
    Param("initial_yaw", 0.0, "hand yaw at start (rad)", -math.pi, math.pi),
)
#: overrides of the subject's parameters (NaN = the subject's value)
OVERRIDES: tuple[Param, ...] = tuple(
    Param(name, math.nan, f"override of the subject's {_FIELD_DOCS.get(name, name)}; NaN = subject value")
    for name in SubjectParams.numeric_fields())
#: every parameter of simulated_operator
PARAMETERS: tuple[Param, ...] = NODE_PARAMETERS + OVERRIDES


@dataclass(frozen=True)
class OperatorNodeConfig:
    """The ``simulated_operator`` node's configuration (see :data:`PARAMETERS`)."""

    subject: SubjectParams
    seed: int = 0
    feedback_enabled: bool = True
    clock: str = "realtime"
    rate: float = 100.0
    torque_source: str = "sensor"
    initial_yaw: float = 0.0


def operator_node_config(values: Mapping[str, Any]) -> OperatorNodeConfig:
    """The :class:`OperatorNodeConfig` of the parameter ``values`` (name -> value): the subject with
    its overrides. ValueError naming the parameter (a ``clock`` or ``torque_source`` outside its
    choices; :class:`~bihap_eval.simulated_operator.model.OperatorError` for an unknown subject or
    a bad override, e.g. an infinite ``gain``)."""
    if values["clock"] not in CLOCK_MODES:
        raise ValueError(f"clock must be one of {CLOCK_MODES}, got {values['clock']!r}")
    if values["torque_source"] not in TORQUE_SOURCES:
        raise ValueError(f"torque_source must be one of {TORQUE_SOURCES}, got {values['torque_source']!r}")
    params = params_from_mapping(subject(values["subject"]), values)   # OperatorError (a ValueError)
    return OperatorNodeConfig(subject=params, seed=int(values["seed"]),
                              feedback_enabled=bool(values["feedback_enabled"]), clock=str(values["clock"]),
                              rate=float(values["rate"]), torque_source=str(values["torque_source"]),
                              initial_yaw=float(values["initial_yaw"]))
