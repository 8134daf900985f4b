"""Delay model of the host -> device link of the emulated device (rclpy-free).

A byte chunk the host sends at device time ``t`` acts on the device at

    arrival = max(previous arrival, t + delay + X),   X ~ Exponential(mean = jitter)

so the link is in order (TCP over Wi-Fi, a UART: nothing overtakes) and its extra delay is
right-skewed, as Wi-Fi latency is. ``delay`` = ``jitter`` = 0 is a wire (the pty, a USB
serial port): chunks act when they are read.

Defaults (s): :data:`SERIAL` (0, 0) and :data:`WIFI`, the one-way delay of the paper's Wi-Fi
link as fitted with the paper-calibrated device (:mod:`bihap_device.calibration`), with a
jitter of a quarter of it (an assumption: the paper reports no spread). Only the host -> device
direction is delayed: the rig's torque sensor, which the tables measure with, is not on the
device link, and the bridge's clock mapping takes the device's stamps as they come.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field


@dataclass
class LinkDelay:
    """One-way delay (s) and mean exponential jitter (s) of the host -> device link."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0
    _last: float = field(default=-math.inf, init=False, repr=False)
    _rng: random.Random = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"link {name} = {v!r}: must be finite, in [0, 1] s")
        self._rng = random.Random(self.seed)

    @property
    def enabled(self) -> bool:
        """True when chunks are delayed at all."""
        return self.delay_s > 0.0 or self.jitter_s > 0.0

    def arrival(self, sent: float) -> float:
        """Device time (s) at which a chunk sent at ``sent`` acts (non-decreasing)."""
        extra = self._rng.expovariate(1.0 / self.jitter_s) if self.jitter_s > 0.0 else 0.0
        self._last = max(self._last, sent + self.delay_s + extra)
        return self._last


SERIAL = (0.0, 0.0)
"""(delay, jitter) of a wired link (pty, USB serial), s."""
