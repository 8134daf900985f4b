"""Parameters of the ``reference_generator`` node (rclpy-free): the table and the pure function
turning their values into :class:`ReferenceNodeConfig`.

The defaults are the paper's first sine test. Units: rad, s, Hz; ``omega`` in rad per control
step or rad/s (``time_base``).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from bihap_common.params import Param

from .waveforms import TIME_BASES, WAVEFORMS, ReferenceConfig

__all__ = ["PARAMETERS", "MAX_RATE", "ReferenceNodeConfig", "reference_node_config"]

MAX_RATE = 1000.0  #: Hz

PARAMETERS: tuple[Param, ...] = (
    Param("waveform", "sine", "reference shape, one of: " + ", ".join(WAVEFORMS)),
    Param("amplitude", 0.25, "amplitude A (rad)", -2 * math.pi, 2 * math.pi),
    Param("omega", 0.1, "angular frequency ω (rad per control step, or rad/s; see time_base)"),
    Param("time_base", "step", "unit of ω: per control step or per second, one of: " + ", ".join(TIME_BASES)),
    Param("control_period", 0.04, "control period Δt of the 'step' time base (s)", 1e-4, 10.0),
    Param("phase", 0.0, "phase φ (rad)"),
    Param("offset", 0.0, "offset θ₀ added to the output (rad)"),
    Param("step_time", 0.0, "time of the step of the 'step' waveform (s)"),
    Param("rate", 25.0, "publishing rate (Hz), on the node clock", 0.1, MAX_RATE),
    Param("frame_id", "world", "header.frame_id of the published pose"),
    Param("time_origin", -1.0, "node-clock time of t = 0 (s); < 0: first tick with a valid clock"),
    Param("lead_periods", 0, "publish θ this many timer periods ahead of the clock, stamped with that time "
          "(lockstep: step k + 1's target waits when its observation arrives)", 0, 100),
)


@dataclass(frozen=True)
class ReferenceNodeConfig:
    """The ``reference_generator`` node's configuration (see :data:`PARAMETERS`)."""

    reference: ReferenceConfig
    rate: float = 25.0
    frame_id: str = "world"
    time_origin: float = -1.0
    lead_periods: int = 0


def reference_node_config(values: Mapping[str, Any]) -> ReferenceNodeConfig:
    """The :class:`ReferenceNodeConfig` of the parameter ``values`` (name -> value); ValueError
    naming the parameter (:class:`~bihap_eval.reference.waveforms.ReferenceConfigError` for the
    waveform's fields, e.g. an infinite ``omega``; a ``rate`` outside (0, MAX_RATE] Hz, an empty
    ``frame_id``, a non-finite ``time_origin``)."""
    reference = ReferenceConfig.from_mapping(values)   # ReferenceConfigError (a ValueError)
    rate = values["rate"]
    if not (isinstance(rate, float) and math.isfinite(rate) and 0.0 < rate <= MAX_RATE):
        raise ValueError(f"rate must be in (0, {MAX_RATE:g}] Hz, got {rate!r}")
    if not isinstance(values["frame_id"], str) or not values["frame_id"]:
        raise ValueError("frame_id must be a non-empty string")
    if not math.isfinite(values["time_origin"]):
        raise ValueError(f"time_origin must be finite, got {values['time_origin']!r}")
    lead = values.get("lead_periods", 0)
    if isinstance(lead, bool) or not isinstance(lead, int) or not 0 <= lead <= 100:
        raise ValueError(f"lead_periods must be an integer in [0, 100], got {lead!r}")
    return ReferenceNodeConfig(reference=reference, rate=float(rate), frame_id=values["frame_id"],
                               time_origin=float(values["time_origin"]), lead_periods=int(lead))
