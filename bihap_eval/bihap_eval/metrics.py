"""The paper's evaluation metrics (Bi-Hap, section IV), as plain numpy functions.

No rclpy here: these functions take 1-D numpy arrays and return floats or ints.

Units: every function is unit-agnostic in the signal (rad for yaw tests, N·m for
torque tests; the result of :func:`rmse` has the unit of the signal). Times are in
seconds (any consistent time base: sim time or wall time, whatever ``t`` holds);
latencies and rise times come out in the unit of ``t``. Overshoots are percent.

Definitions (``PAPER.md``):

- Eq. 7  RMSE = sqrt(mean((v_m - v_d)^2)).
- Eq. 8  latency L = (phi_d - phi_m) / (2 pi f) at the dominant frequency f of the
  desired signal; positive when the measured signal lags. Phases are obtained by a
  least-squares sinusoid fit at f (with offset and linear trend), not by reading
  FFT bins, so a record that holds a non-integer number of periods gives an
  unbiased phase; f itself is found from a Hann-windowed, zero-padded FFT and then
  refined to the frequency whose sinusoid fit leaves the least residual. A lag is only
  defined modulo one period: the result lies in [-T/2, T/2).
- Eq. 9  overshoot OS = (p_m - p_d) / p_d * 100 %, p_d = A (the commanded
  amplitude), p_m the peak of |measured - reference| (:func:`overshoot`). A
  per-step variant relative to each step's size is :func:`step_overshoot`.
- rise time: from the instant of each step of the desired signal (0 % = the
  previous level) until the measured signal first reaches 90 % of the way to the
  new level (linear interpolation between samples), averaged over the steps reached
  (:func:`rise_time`); :func:`rise_time_summary` adds the censored mean (a step never
  reached counts as the time to the next edge) and the steps reached / total. Steps are
  detected on the desired signal (:func:`detect_steps`). :func:`edge_delays`: the pure delay
  from each edge to the 10 % and 50 % crossings. :func:`crossing_delay`: the pure delay of a
  sine, from each zero crossing of the desired signal to the measured one's.
- Eq. 10 fit count FC = number of samples with |e| <= tolerance (default 1.6 deg),
  and :func:`count_completions`, targets held within tolerance for a hold time.
- Uncertainty of a table row: :func:`mean_interval`, the mean over its tests with a 95 %
  percentile-bootstrap interval (resampling tests), and the number of tests that define it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from bihap_common.angles import tilt_from_quaternion

__all__ = [
    'FIT_TOLERANCE_RAD',
    'HOLD_TIME_S',
    'TIP_TILT_RAD',
    'is_tipped',
    'PhaseLag',
    'Step',
    'count_completions',
    'crossing_delay',
    'detect_steps',
    'dominant_frequency',
    'fit_count',
    'latency',
    'overshoot',
    'phase_lag',
    'rise_time',
    'rise_times',
    'rmse',
    'step_overshoot',
    'step_overshoots',
]

#: Fit tolerance of the telemanipulation game (paper Eq. 10): 1.6 degrees, in rad.
FIT_TOLERANCE_RAD: float = math.radians(1.6)
#: Hold time after which a target counts as completed (paper section IV), in s.
HOLD_TIME_S: float = 1.6
#: Tilt (rad) past which a test or trial counts as ``tipped``: the cube's top face turned half way
#: to a side without the cube falling (its yaw then says little; the drop test, the cube's height,
#: does not see it).
TIP_TILT_RAD: float = math.radians(45.0)


def _as_1d(name: str, x: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise ValueError(f'{name} must be a 1-D array, got shape {a.shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} contains NaN or Inf')
    return a


def _pair(measured: ArrayLike, desired: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    m = _as_1d('measured', measured)
    d = _as_1d('desired', desired)
    if m.shape != d.shape:
        raise ValueError(f'measured and desired differ in length: {m.size} != {d.size}')
    if m.size == 0:
        raise ValueError('empty signals')
    return m, d


def _time(t: ArrayLike, n: int) -> NDArray[np.float64]:
    tt = _as_1d('t', t)
    if tt.size != n:
        raise ValueError(f't has {tt.size} samples, signals have {n}')
    if n > 1 and np.any(np.diff(tt) <= 0.0):
        raise ValueError('t must be strictly increasing')
    return tt


def rmse(measured: ArrayLike, desired: ArrayLike) -> float:
    """Root-mean-square error (Eq. 7), in the unit of the signals."""
    m, d = _pair(measured, desired)
    return float(np.sqrt(np.mean((m - d) ** 2)))


# --------------------------------------------------------------------------- latency


@dataclass(frozen=True)
class PhaseLag:
    """Result of :func:`phase_lag`.

    Attributes:
        latency: time lag of measured behind desired (unit of ``t``; positive = lags).
        frequency: the dominant frequency of the desired signal (1 / unit of ``t``).
        phase: phase lag (rad) in [-pi, pi).
        gain: amplitude ratio measured / desired at that frequency (unitless).
    """

    latency: float
    frequency: float
    phase: float
    gain: float


def _sine_fit(
    t: NDArray[np.float64], x: NDArray[np.float64], f: float, t_ref: float
) -> tuple[float, float, float]:
    """Least-squares fit x ~ a cos(w (t - t_ref)) + b sin(w (t - t_ref)) + c + d (t - t_ref).

    Solved by the 4x4 normal equations (fast for long records). Returns
    (a, b, residual sum of squares).
    """
    tc = t - t_ref
    wt = (2.0 * math.pi * f) * tc
    basis = np.empty((t.size, 4))
    np.cos(wt, out=basis[:, 0])
    np.sin(wt, out=basis[:, 1])
    basis[:, 2] = 1.0
    span = float(tc[-1] - tc[0]) or 1.0
    basis[:, 3] = tc / span  # scaled for conditioning
    gram = basis.T @ basis
    rhs = basis.T @ x
    try:
        coef = np.linalg.solve(gram, rhs)
    except np.linalg.LinAlgError:
        coef = np.linalg.lstsq(basis, x, rcond=None)[0]
    r = x - basis @ coef  # explicit residual: no cancellation near a perfect fit
    return float(coef[0]), float(coef[1]), float(r @ r)


#: the frequency search runs on at most this many (uniformly resampled) points
_MAX_SEARCH_POINTS = 1 << 16


def dominant_frequency(t: ArrayLike, x: ArrayLike) -> float:
    """Dominant frequency of ``x(t)`` (cycles per unit of ``t``, Hz for seconds).

    The signal is resampled onto a uniform grid (its median sample interval, or
    coarser so that the grid has at most 65536 points), linearly detrended,
    Hann-windowed and zero-padded; the FFT peak is then refined, within one FFT
    bin, to the frequency whose least-squares sinusoid fit leaves the smallest
    residual (the nonlinear least-squares frequency estimate).

    Raises:
        ValueError: fewer than 8 samples, or a signal without oscillation.
    """
    xx = _as_1d('x', x)
    tt = _time(t, xx.size)
    if xx.size < 8:
        raise ValueError('need at least 8 samples for a frequency estimate')
    dt = float(np.median(np.diff(tt)))
    span = float(tt[-1] - tt[0])
    dt = max(dt, span / (_MAX_SEARCH_POINTS - 1))
    grid = tt[0] + dt * np.arange(int(span / dt) + 1)
    xg = np.interp(grid, tt, xx)
    n = xg.size
    idx = np.arange(n)
    xu = xg - np.polyval(np.polyfit(idx, xg, 1), idx)
    if np.ptp(xu) <= 1e-12 * max(1.0, float(np.max(np.abs(xx)))):
        raise ValueError('signal has no oscillation (constant or a pure ramp)')
    nfft = 8 * n
    spec = np.abs(np.fft.rfft(xu * np.hanning(n), n=nfft))
    freqs = np.fft.rfftfreq(nfft, d=dt)
    spec[0] = 0.0
    k = int(np.argmax(spec))
    f0 = float(freqs[k])
    bin_width = 1.0 / (n * dt)
    lo = max(f0 - bin_width, 0.25 * bin_width)
    hi = f0 + bin_width
    t_ref = float(grid[0])

    def residual(f: float) -> float:
        return _sine_fit(grid, xg, f, t_ref)[2]

    res = minimize_scalar(residual, bounds=(lo, hi), method='bounded', options={'xatol': bin_width * 1e-7})
    f_best = float(res.x)
    return f_best if residual(f_best) <= residual(f0) else f0


def phase_lag(
    t: ArrayLike,
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    frequency: float | None = None,
    t_desired: ArrayLike | None = None,
) -> PhaseLag:
    """Phase lag of measured behind desired at the desired signal's dominant frequency.

    Args:
        t: sample times of ``measured`` (strictly increasing; need not be uniform).
        measured: measured signal.
        desired: desired (reference) signal: on ``t``, or on ``t_desired``.
        frequency: evaluate at this frequency (1 / unit of ``t``) instead of the
            dominant one.
        t_desired: the desired signal's own sample times, when it was sampled apart
            from the measured one (e.g. a 100 Hz command against a 500 Hz sensor):
            each phase then comes from its own samples, with no resampling delay.

    Returns:
        :class:`PhaseLag`; ``latency`` is in the unit of ``t``, wrapped to [-T/2, T/2).
    """
    m = _as_1d('measured', measured)
    tm = _time(t, m.size)
    d = _as_1d('desired', desired)
    td = tm if t_desired is None else _time(t_desired, d.size)
    if d.size != td.size or m.size == 0 or d.size == 0:
        raise ValueError(f'measured and desired differ in length: {m.size} != {d.size}')
    f = dominant_frequency(td, d) if frequency is None else float(frequency)
    if not (f > 0.0 and math.isfinite(f)):
        raise ValueError(f'frequency must be positive and finite, got {f}')
    t_ref = float(min(tm[0], td[0]))  # one time origin for both phases
    ad, bd, _ = _sine_fit(td, d, f, t_ref)
    am, bm, _ = _sine_fit(tm, m, f, t_ref)
    amp_d = math.hypot(ad, bd)
    if amp_d == 0.0:
        raise ValueError('desired signal has no component at the analysis frequency')
    # x ~ R cos(w t - psi) with psi = atan2(b, a); a delay D adds w*D to psi.
    psi_d = math.atan2(bd, ad)
    psi_m = math.atan2(bm, am)
    dphi = (psi_m - psi_d + math.pi) % (2.0 * math.pi) - math.pi
    return PhaseLag(
        latency=dphi / (2.0 * math.pi * f),
        frequency=f,
        phase=dphi,
        gain=math.hypot(am, bm) / amp_d,
    )


def latency(t: ArrayLike, measured: ArrayLike, desired: ArrayLike) -> float:
    """Latency (Eq. 8): time lag at the dominant frequency of ``desired``.

    Positive when ``measured`` lags ``desired``; in the unit of ``t`` (s).
    See :func:`phase_lag` for the method and the [-T/2, T/2) ambiguity.
    """
    return phase_lag(t, measured, desired).latency


# --------------------------------------------------------------------------- steps


@dataclass(frozen=True)
class Step:
    """One step of a piecewise-constant desired signal.

    Attributes:
        index: first sample at the new level.
        end: one past the last sample before the next step (or the signal end).
        before: level before the step (signal unit).
        after: level after the step (signal unit).
    """

    index: int
    end: int
    before: float
    after: float

    @property
    def size(self) -> float:
        """Signed step size after - before (signal unit)."""
        return self.after - self.before


def detect_steps(desired: ArrayLike, *, threshold: float | None = None) -> list[Step]:
    """Steps of a piecewise-constant desired signal.

    A step is a run of consecutive samples whose sample-to-sample change exceeds
    ``threshold`` (default: 10 % of the signal's peak-to-peak range); it goes from
    the value before the run to the value at its end. Smooth signals (a sampled sine)
    change by far less than that per sample and yield no steps.

    Returns:
        The steps in order; an empty list for a constant signal.
    """
    d = _as_1d('desired', desired)
    if d.size < 2:
        return []
    span = float(np.ptp(d))
    if span == 0.0:
        return []
    thr = 0.1 * span if threshold is None else float(threshold)
    if not thr > 0.0:
        raise ValueError(f'threshold must be positive, got {threshold}')
    jump = np.abs(np.diff(d)) > thr
    idx = np.flatnonzero(jump)  # a jump between idx and idx+1
    if idx.size == 0:
        return []
    # group consecutive jump indices into one step
    starts = [int(idx[0])]
    ends = []
    for a, b in zip(idx[:-1], idx[1:]):
        if b != a + 1:
            ends.append(int(a))
            starts.append(int(b))
    ends.append(int(idx[-1]))
    steps: list[Step] = []
    for k, (s, e) in enumerate(zip(starts, ends)):
        first_new = e + 1
        stop = starts[k + 1] + 1 if k + 1 < len(starts) else d.size
        steps.append(Step(index=first_new, end=stop, before=float(d[s]), after=float(d[first_new])))
    return steps


def rise_times(
    t: ArrayLike,
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    fraction: float = 0.9,
    threshold: float | None = None,
) -> NDArray[np.float64]:
    """Rise time of every step of ``desired`` (unit of ``t``).

    For a step from level a to level b at sample i (time t[i]), the rise time is the
    time from t[i] until ``measured`` first reaches a + fraction (b - a), linearly
    interpolated between samples and never negative. A step during which the
    measured signal never gets there (before the next step) gives NaN.
    """
    m, d = _pair(measured, desired)
    return _rise_times(_time(t, m.size), m, detect_steps(d, threshold=threshold), fraction)


def _rise_times(tt: NDArray[np.float64], m: NDArray[np.float64], steps: list[Step],
                fraction: float) -> NDArray[np.float64]:
    """:func:`rise_times` for steps already detected."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f'fraction must be in (0, 1], got {fraction}')
    out = []
    for st in steps:
        size = st.size
        # progress towards the new level, 0 at the old level, 1 at the new one
        prog = (m[st.index : st.end] - st.before) / size
        hit = np.flatnonzero(prog >= fraction)
        if hit.size == 0:
            out.append(math.nan)
            continue
        j = st.index + int(hit[0])
        if j == st.index:
            out.append(0.0)
            continue
        p0 = (m[j - 1] - st.before) / size
        p1 = (m[j] - st.before) / size
        tc = tt[j - 1] + (fraction - p0) / (p1 - p0) * (tt[j] - tt[j - 1])
        out.append(max(0.0, float(tc - tt[st.index])))
    return np.asarray(out, dtype=np.float64)


def rise_time(
    t: ArrayLike,
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    fraction: float = 0.9,
    threshold: float | None = None,
) -> float:
    """Mean 0 -> 90 % rise time over the steps of ``desired`` (unit of ``t``).

    See :func:`rise_times`. Steps never reached are left out of the mean; NaN when
    no step was detected or none was reached.
    """
    r = rise_times(t, measured, desired, fraction=fraction, threshold=threshold)
    r = r[np.isfinite(r)]
    return float(np.mean(r)) if r.size else math.nan


def rise_time_summary(
    t: ArrayLike,
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    fraction: float = 0.9,
    threshold: float | None = None,
) -> dict[str, float | int]:
    """Rise times with the steps never reached accounted for (unit of ``t``).

    Returns ``{"mean_reached", "censored_mean", "reached", "steps"}``: the mean over the steps
    reached (:func:`rise_time`), the mean over *all* steps where a step never reached counts as
    the time to the next edge (a lower bound of its rise time: right-censored, so a policy that
    reaches few steps cannot look fast), and how many of the steps were reached.
    """
    m, d = _pair(measured, desired)
    tt = _time(t, m.size)
    steps = detect_steps(d, threshold=threshold)
    r = _rise_times(tt, m, steps, fraction)
    censored = [float(x) if math.isfinite(x) else float(tt[st.end - 1] - tt[st.index])
                for x, st in zip(r, steps)]
    reached = r[np.isfinite(r)]
    return {"mean_reached": float(np.mean(reached)) if reached.size else math.nan,
            "censored_mean": float(np.mean(censored)) if censored else math.nan,
            "reached": int(reached.size), "steps": len(steps)}


def edge_delays(
    t: ArrayLike,
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    fractions: tuple[float, ...] = (0.1, 0.5),
    threshold: float | None = None,
) -> dict[str, float]:
    """Pure delay of a step response: from each edge of ``desired`` to the instant ``measured``
    first crosses 10 % and 50 % of the way to the new level, averaged over the steps that get
    there (unit of ``t``; keys ``delay_10``, ``delay_50``). Unlike the phase lag (Eq. 8), which a
    leading controller can make zero or negative, this is a delay a person feels."""
    m, d = _pair(measured, desired)
    tt, steps = _time(t, m.size), detect_steps(d, threshold=threshold)
    out = {}
    for f in fractions:
        r = _rise_times(tt, m, steps, f)
        out[f"delay_{round(100 * f)}"] = float(np.mean(r[np.isfinite(r)])) if np.isfinite(r).any() else math.nan
    return out


def _zero_crossings(tt: NDArray[np.float64], x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int8]]:
    """Times (linear interpolation) and directions (+1 up, -1 down) of the sign changes of ``x``."""
    s = np.sign(x)
    i = np.nonzero((s[:-1] != 0) & (s[1:] != 0) & (s[:-1] != s[1:]))[0]
    frac = x[i] / (x[i] - x[i + 1])
    return tt[i] + frac * (tt[i + 1] - tt[i]), np.sign(x[i + 1] - x[i]).astype(np.int8)


def crossing_delay(t: ArrayLike, measured: ArrayLike, desired: ArrayLike) -> float:
    """Pure delay of a periodic response (unit of ``t``): from each zero crossing of ``desired`` to
    the nearest crossing of ``measured`` in the same direction within a quarter period (the period
    from the desired crossings), averaged over the crossings matched; NaN when none match.

    Beside Eq. 8's phase lag, which a leading controller can make zero or negative: this is when the
    response actually changes sign. Pass a low-passed ``measured`` (noise adds crossings)."""
    m, d = _pair(measured, desired)
    tt = _time(t, m.size)
    td, sd = _zero_crossings(tt, d)
    tm, sm = _zero_crossings(tt, m)
    if td.size < 2 or tm.size == 0:
        return math.nan
    quarter = float(np.median(np.diff(td))) / 2.0  # crossings are half a period apart
    delays = []
    for t0, s0 in zip(td, sd):
        cand = tm[(sm == s0) & (np.abs(tm - t0) <= quarter)]
        if cand.size:
            delays.append(float(cand[np.argmin(np.abs(cand - t0))] - t0))
    return float(np.mean(delays)) if delays else math.nan


def overshoot(measured: ArrayLike, amplitude: float, *, reference: float = 0.0) -> float:
    """Maximum percent overshoot (Eq. 9): (p_m - A) / A * 100.

    Args:
        measured: measured signal (signal unit).
        amplitude: commanded amplitude A > 0 (p_d in Eq. 9; signal unit).
        reference: centre the amplitude is measured from (e.g. the initial yaw).

    Returns:
        Percent; p_m is the peak of |measured - reference|. Negative when the
        measured signal never reaches the amplitude.
    """
    m = _as_1d('measured', measured)
    if m.size == 0:
        raise ValueError('empty signal')
    a = float(amplitude)
    if not (a > 0.0 and math.isfinite(a)):
        raise ValueError(f'amplitude must be positive and finite, got {amplitude}')
    peak = float(np.max(np.abs(m - float(reference))))
    return (peak - a) / a * 100.0


def step_overshoots(
    measured: ArrayLike,
    desired: ArrayLike,
    *,
    threshold: float | None = None,
) -> NDArray[np.float64]:
    """Per-step percent overshoot relative to each step's size.

    For a step a -> b the overshoot is max(s (m - b)) / |b - a| * 100 over the
    samples until the next step, s = sign(b - a); 0 when the measured signal never
    passes the new level (a late or undershooting response counts as 0 %).
    """
    m, d = _pair(measured, desired)
    out = []
    for st in detect_steps(d, threshold=threshold):
        s = math.copysign(1.0, st.size)
        peak = float(np.max(s * (m[st.index : st.end] - st.after)))
        out.append(max(0.0, peak) / abs(st.size) * 100.0)
    return np.asarray(out, dtype=np.float64)


def step_overshoot(measured: ArrayLike, desired: ArrayLike, *, threshold: float | None = None) -> float:
    """Mean of :func:`step_overshoots` (percent); NaN without steps."""
    r = step_overshoots(measured, desired, threshold=threshold)
    return float(np.mean(r)) if r.size else math.nan


# --------------------------------------------------------------------------- game


def fit_count(error: ArrayLike, tolerance: float = FIT_TOLERANCE_RAD) -> int:
    """Fit count (Eq. 10): number of samples with |error| <= tolerance.

    Args:
        error: task error per control step (rad).
        tolerance: half-width of the fit band (rad); default 1.6 deg.
    """
    e = _as_1d('error', error)
    tol = float(tolerance)
    if not (tol >= 0.0 and math.isfinite(tol)):
        raise ValueError(f'tolerance must be finite and >= 0, got {tolerance}')
    return int(np.count_nonzero(np.abs(e) <= tol))


def is_tipped(x: float, y: float, z: float, w: float) -> bool:
    """True when the cube's orientation (quaternion, ROS order x, y, z, w) is tilted past
    :data:`TIP_TILT_RAD` from upright (``bihap_common.angles.tilt_from_quaternion``)."""
    return tilt_from_quaternion(x, y, z, w) > TIP_TILT_RAD


#: Slack on the hold-time comparison (s): k * 0.04 s sums are not exact in floating point.
_TIME_EPS = 1e-9


def count_completions(
    t: ArrayLike,
    error: ArrayLike,
    tolerance: float = FIT_TOLERANCE_RAD,
    hold_time: float = HOLD_TIME_S,
    *,
    repeat: bool = False,
) -> int:
    """Number of targets completed: |error| <= tolerance held for ``hold_time``.

    A hold starts at the first sample inside the band and completes at the first
    sample at least ``hold_time`` later with every sample in between inside the band.
    After a completion the error must leave the band before the next one counts,
    unless ``repeat`` is true, in which case every further ``hold_time`` spent inside
    counts again.

    Args:
        t: sample times (s), strictly increasing.
        error: task error (rad).
        tolerance: band half-width (rad).
        hold_time: required hold (s), >= 0.
    """
    e = _as_1d('error', error)
    tt = _time(t, e.size)
    tol = float(tolerance)
    hold = float(hold_time)
    if not (tol >= 0.0 and math.isfinite(tol)):
        raise ValueError(f'tolerance must be finite and >= 0, got {tolerance}')
    if not (hold >= 0.0 and math.isfinite(hold)):
        raise ValueError(f'hold_time must be finite and >= 0, got {hold_time}')
    inside = np.abs(e) <= tol
    count = 0
    start: float | None = None
    armed = True
    for ti, ok in zip(tt, inside):
        if not ok:
            start = None
            armed = True
            continue
        if start is None:
            start = float(ti)
        if armed and ti - start >= hold - _TIME_EPS:
            count += 1
            if repeat:
                start = float(ti)
            else:
                armed = False
    return count


#: Bootstrap resamples of :func:`mean_interval` and its fixed seed (rows are reproducible).
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


def mean_interval(values: ArrayLike, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
                  seed: int = BOOTSTRAP_SEED) -> dict[str, float | int | None]:
    """Mean of the finite ``values`` (one per test) with a percentile-bootstrap interval.

    Returns ``{"mean", "lo", "hi", "n", "undefined"}``: the mean and the ``level`` interval over
    ``resamples`` resamplings of the tests (seeded: the same values give the same interval), n the
    finite values, undefined the non-finite ones left out. With fewer than two values the interval
    is None (one test says nothing about its spread); with none the mean is None too.
    """
    a = np.asarray(values, dtype=np.float64).ravel()
    ok = a[np.isfinite(a)]
    out: dict[str, float | int | None] = {"mean": None, "lo": None, "hi": None, "n": int(ok.size),
                                          "undefined": int(a.size - ok.size)}
    if ok.size == 0:
        return out
    out["mean"] = float(ok.mean())
    if ok.size < 2:
        return out
    rng = np.random.default_rng(seed)
    means = ok[rng.integers(0, ok.size, size=(resamples, ok.size))].mean(axis=1)
    alpha = (1.0 - level) / 2.0
    out["lo"], out["hi"] = (float(x) for x in np.quantile(means, [alpha, 1.0 - alpha]))
    return out
