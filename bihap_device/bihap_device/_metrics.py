"""Private fallback metrics for the device-torque experiment (rclpy-free).

Used only when ``bihap_eval.metrics`` is not importable; same signatures:
``rmse(measured, desired)``, ``latency(t, measured, desired)``,
``overshoot(measured, amplitude)``, ``rise_time(t, measured, desired)``.
Definitions follow the paper (Eqs. 7-9):

* RMSE: sqrt(mean((m - d)^2)).
* latency: phase difference at the dominant FFT frequency of the desired signal,
  (phi_d - phi_m) / (2 pi f), wrapped to half a period; positive when measured lags.
  Both signals have their mean removed first.
* overshoot: (max(measured) - A) / A * 100 %.
* rise time: for every edge of the desired square wave, the time from the edge until
  the measured signal first covers 90 % of the step (start + 0.9 (end - start));
  the mean over edges (s). Edges the response never completes are skipped; NaN when none.
"""

from __future__ import annotations

import math

import numpy as np


def rmse(measured, desired) -> float:
    """Root-mean-square error (units of the inputs)."""
    m = np.asarray(measured, dtype=float)
    d = np.asarray(desired, dtype=float)
    if m.shape != d.shape or m.size == 0:
        raise ValueError("measured and desired must be non-empty and of equal length")
    return float(np.sqrt(np.mean((m - d) ** 2)))


def latency(t, measured, desired) -> float:
    """Delay of ``measured`` behind ``desired`` at the dominant frequency, s (uniform ``t``)."""
    t = np.asarray(t, dtype=float)
    m = np.asarray(measured, dtype=float)
    d = np.asarray(desired, dtype=float)
    if not (t.shape == m.shape == d.shape) or t.size < 4:
        raise ValueError("t, measured and desired must have equal length >= 4")
    dt = float(np.mean(np.diff(t)))
    fm = np.fft.rfft(m - m.mean())
    fd = np.fft.rfft(d - d.mean())
    k = int(np.argmax(np.abs(fd[1:]))) + 1
    f = k / (t.size * dt)
    dphi = math.remainder(float(np.angle(fd[k]) - np.angle(fm[k])), 2.0 * math.pi)
    return dphi / (2.0 * math.pi * f)


def overshoot(measured, amplitude: float) -> float:
    """Max-percent overshoot of the measured peak over ``amplitude``, %."""
    m = np.asarray(measured, dtype=float)
    if amplitude == 0 or m.size == 0:
        raise ValueError("amplitude must be non-zero and measured non-empty")
    return float((np.max(m) - amplitude) / amplitude * 100.0)


def rise_time(t, measured, desired) -> float:
    """Mean 0 -> 90 % rise time over the desired signal's edges, s (NaN when none)."""
    t = np.asarray(t, dtype=float)
    m = np.asarray(measured, dtype=float)
    d = np.asarray(desired, dtype=float)
    edges = np.flatnonzero(np.diff(d) != 0.0) + 1
    times = []
    for n, i in enumerate(edges):
        start, end = d[i - 1], d[i]
        stop = edges[n + 1] if n + 1 < len(edges) else len(d)
        level = start + 0.9 * (end - start)
        seg = m[i:stop]
        hit = np.flatnonzero(seg >= level) if end > start else np.flatnonzero(seg <= level)
        if hit.size:
            times.append(t[i + hit[0]] - t[i])  # edge time: first sample at the new level
    return float(np.mean(times)) if times else float("nan")
