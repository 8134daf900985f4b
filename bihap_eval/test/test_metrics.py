"""Metric tests on synthetic signals with known answers (paper Eqs. 7-10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.optimize import brentq

from bihap_eval import metrics as mt


def second_order_step(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * np.sin(wd * t + math.acos(zeta))


def analytic_rise_0_90(zeta: float, wn: float) -> float:
    wd = wn * math.sqrt(1.0 - zeta**2)
    return brentq(lambda x: second_order_step(np.array([x]), zeta, wn)[0] - 0.9, 1e-9, math.pi / wd)


# ----------------------------------------------------------------------------- RMSE


def test_rmse_known_values() -> None:
    t = np.linspace(0.0, 10.0, 10001)[:-1]  # exactly 10 periods of 1 Hz
    d = 0.3 * np.sin(2 * np.pi * t)
    assert mt.rmse(d + 0.05, d) == pytest.approx(0.05, rel=1e-12)
    assert mt.rmse(np.zeros_like(d), d) == pytest.approx(0.3 / math.sqrt(2.0), rel=1e-9)
    assert mt.rmse(d, d) == 0.0


def test_rmse_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match='length'):
        mt.rmse([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match='NaN'):
        mt.rmse([1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match='empty'):
        mt.rmse([], [])


# -------------------------------------------------------------------------- latency


@pytest.mark.parametrize(
    ('amp', 'omega', 'rate', 'delay', 'duration'),
    [
        (0.25, 2.5, 25.0, 0.0629, 41.3),  # policy test: 0.1 rad/step at dt = 0.04 s
        (0.50, 1.25, 25.0, 0.0698, 63.7),  # 0.05 rad/step
        (0.015, 8.0, 500.0, 0.0126, 7.77),  # device test, torque sensor at 500 Hz
        (0.030, 16.0, 500.0, 0.0174, 5.03),
    ],
)
def test_latency_of_delayed_sine_with_non_integer_periods(
    amp: float, omega: float, rate: float, delay: float, duration: float
) -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, duration, 1.0 / rate)
    t = t + rng.uniform(-0.1, 0.1, t.size) / rate  # sampling jitter
    d = amp * np.sin(omega * t)
    m = amp * np.sin(omega * (t - delay)) + rng.normal(0.0, 0.02 * amp, t.size)
    lag = mt.phase_lag(t, m, d)
    assert lag.frequency == pytest.approx(omega / (2 * np.pi), rel=2e-3)
    assert lag.latency == pytest.approx(delay, abs=2e-3 * (2 * np.pi / omega) / 10)
    assert lag.gain == pytest.approx(1.0, abs=0.02)
    assert mt.latency(t, m, d) == lag.latency


def test_latency_with_separate_sample_times() -> None:
    """A 100 Hz command against a 500 Hz sensor: own sample times give the true lag;
    zero-order-holding the command onto the sensor times would add ~half a command period."""
    omega, delay = 8.0, 0.0126
    t_cmd = np.arange(0.0, 9.1, 0.01)
    t_sen = np.arange(0.0013, 9.1, 0.002)
    cmd = 0.015 * np.sin(omega * t_cmd)
    sen = 0.015 * np.sin(omega * (t_sen - delay))
    lag = mt.phase_lag(t_sen, sen, cmd, t_desired=t_cmd)
    assert lag.latency == pytest.approx(delay, abs=1e-5)
    held = cmd[np.searchsorted(t_cmd, t_sen, side='right') - 1]
    assert mt.latency(t_sen, sen, held) == pytest.approx(delay - 0.005, abs=0.0015)


def test_latency_is_negative_when_measured_leads() -> None:
    t = np.arange(0.0, 30.0, 0.01)
    d = np.sin(2.0 * t)
    m = np.sin(2.0 * (t + 0.1))
    assert mt.latency(t, m, d) == pytest.approx(-0.1, abs=1e-6)


def test_latency_of_delayed_square_wave() -> None:
    t = np.arange(0.0, 37.0, 0.002)
    omega, delay = 5.0, 0.043
    d = 0.02 * np.sign(np.sin(omega * t))
    m = 0.02 * np.sign(np.sin(omega * (t - delay)))
    assert mt.latency(t, m, d) == pytest.approx(delay, abs=0.002)


@pytest.mark.parametrize(('omega', 'tau'), [(8.0, 0.005), (16.0, 0.01), (2.5, 0.05)])
def test_latency_of_first_order_lag(omega: float, tau: float) -> None:
    """y' = (u - y)/tau driven by sin(omega t): lag atan(omega tau)/omega, gain 1/|1 + j omega tau|."""
    t = np.arange(0.0, 20.3, 0.001)
    u = np.sin(omega * t)
    y0 = -omega * tau / (1.0 + (omega * tau) ** 2)  # steady-state initial value: no transient
    system = signal.StateSpace([[-1.0 / tau]], [[1.0 / tau]], [[1.0]], [[0.0]])  # state = y
    _, y, _ = signal.lsim(system, u, t, X0=[y0])
    lag = mt.phase_lag(t, y, u)
    assert lag.latency == pytest.approx(math.atan(omega * tau) / omega, rel=5e-3)
    assert lag.gain == pytest.approx(1.0 / math.hypot(1.0, omega * tau), rel=5e-3)


@settings(max_examples=40, deadline=None)
@given(
    periods=st.floats(3.2, 30.0),
    frac=st.floats(-0.45, 0.45),
    phase0=st.floats(0.0, 2 * np.pi),
    offset=st.floats(-1.0, 1.0),
)
def test_latency_property_any_window(periods: float, frac: float, phase0: float, offset: float) -> None:
    """Any window length, start phase and DC offset: the lag comes back to within 0.2 % of T."""
    f = 1.3
    n_per = 64
    t = np.arange(0.0, periods / f, 1.0 / (f * n_per))
    delay = frac / f
    d = offset + np.sin(2 * np.pi * f * t + phase0)
    m = offset + 0.7 * np.sin(2 * np.pi * f * (t - delay) + phase0)
    assert mt.latency(t, m, d) == pytest.approx(delay, abs=2e-3 / f)


def test_latency_rejects_constant_desired() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match='oscillation'):
        mt.latency(t, np.sin(t), np.ones_like(t))


# ---------------------------------------------------------------- steps, overshoot


@pytest.mark.parametrize(('zeta', 'wn'), [(0.3, 20.0), (0.5, 10.0), (0.7, 40.0), (0.85, 8.0)])
def test_second_order_step_overshoot_and_rise_time(zeta: float, wn: float) -> None:
    amp = 0.25
    dt = 1e-4
    t = np.arange(-0.1, 3.0, dt)
    d = np.where(t >= 0.0, amp, 0.0)
    m = np.where(t >= 0.0, amp * second_order_step(np.clip(t, 0.0, None), zeta, wn), 0.0)
    mp = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    assert mt.overshoot(m, amp) == pytest.approx(100.0 * mp, abs=1e-3)
    assert mt.step_overshoot(m, d) == pytest.approx(100.0 * mp, abs=1e-3)
    assert mt.rise_time(t, m, d) == pytest.approx(analytic_rise_0_90(zeta, wn), abs=2 * dt)


def test_first_order_step_rise_time_is_tau_ln10() -> None:
    tau = 0.08
    t = np.arange(0.0, 2.0, 1e-3)
    d = np.where(t >= 0.5, -0.02, 0.01)  # a downward step, levels not 0
    m = np.where(t >= 0.5, 0.01 - 0.03 * (1 - np.exp(-(t - 0.5) / tau)), 0.01)
    assert mt.rise_time(t, m, d) == pytest.approx(tau * math.log(10.0), abs=1e-4)
    assert mt.step_overshoot(m, d) == pytest.approx(0.0, abs=1e-9)


def test_square_wave_steps_through_second_order_system() -> None:
    """Square +-A through a second-order system: every step rises like the analytic one.

    Eq. 9 measures the peak against A, so a -A -> +A swing with per-step overshoot Mp
    gives (A + 2 A Mp - A)/A = 2 Mp there.
    """
    zeta, wn, amp, omega = 0.5, 30.0, 0.5, 1.0
    dt = 5e-4
    t = np.arange(0.0, 4 * 2 * np.pi / omega, dt)
    d = amp * np.sign(np.sin(omega * t))
    d[0] = amp  # start at +A (no 0-level first sample)
    # state (y, dy/dt), starting at rest at +A
    system = signal.StateSpace([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]], [[0.0], [wn**2]], [[1.0, 0.0]], [[0.0]])
    _, m, _ = signal.lsim(system, d, t, X0=[amp, 0.0])
    steps = mt.detect_steps(d)
    assert len(steps) == 7
    assert all(abs(s.size) == pytest.approx(2 * amp) for s in steps)
    rts = mt.rise_times(t, m, d)
    assert rts.shape == (7,)
    np.testing.assert_allclose(rts, analytic_rise_0_90(zeta, wn), atol=2 * dt)
    mp = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    np.testing.assert_allclose(mt.step_overshoots(m, d), 100 * mp, atol=0.05)
    assert mt.overshoot(m, amp) == pytest.approx(200 * mp, abs=0.1)


def test_detect_steps() -> None:
    t = np.arange(0.0, 20.0, 0.04)
    assert mt.detect_steps(0.5 * np.sin(2.5 * t)) == []
    assert mt.detect_steps(np.ones(10)) == []
    d = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0])  # second step spread over two samples
    steps = mt.detect_steps(d)
    assert [(s.index, s.end, s.before, s.after) for s in steps] == [(2, 5, 0.0, 1.0), (6, 8, 1.0, 0.0)]


def test_rise_time_step_not_reached_is_nan() -> None:
    t = np.arange(0.0, 1.0, 0.01)
    d = np.where(t >= 0.5, 1.0, 0.0)
    m = np.where(t >= 0.5, 0.5, 0.0)
    assert np.isnan(mt.rise_times(t, m, d)).all()
    assert math.isnan(mt.rise_time(t, m, d))
    assert math.isnan(mt.rise_time(t, m, np.zeros_like(t)))  # no steps


def test_overshoot_eq9() -> None:
    assert mt.overshoot([0.0, 0.21, 0.19], 0.2) == pytest.approx(5.0)
    assert mt.overshoot([0.0, -0.22], 0.2) == pytest.approx(10.0)
    assert mt.overshoot([1.0, 1.18], 0.2, reference=1.0) == pytest.approx(-10.0)
    with pytest.raises(ValueError, match='amplitude'):
        mt.overshoot([0.1], 0.0)


# --------------------------------------------------------------------- game metrics


def test_fit_count_inclusive_tolerance() -> None:
    tol = mt.FIT_TOLERANCE_RAD
    e = np.array([0.0, tol, -tol, tol * 1.0001, -1.0, 0.01])
    assert mt.fit_count(e) == 4
    assert mt.fit_count(e, tolerance=0.0) == 1
    with pytest.raises(ValueError):
        mt.fit_count(e, tolerance=-1.0)


def test_count_completions_hold_time() -> None:
    dt = 0.04
    segs = [(2.0, True), (0.4, False), (1.0, True), (0.2, False), (3.3, True), (0.5, False)]
    e = np.concatenate([np.full(round(s / dt), 0.0 if ok else 0.5) for s, ok in segs])
    t = np.arange(e.size) * dt
    assert mt.count_completions(t, e, hold_time=1.6) == 2
    # repeat: 2.0 s -> 1, 1.0 s -> 0, 3.3 s -> 2
    assert mt.count_completions(t, e, hold_time=1.6, repeat=True) == 3
    assert mt.count_completions(t, e, hold_time=0.0) == 3
    assert mt.count_completions(t, np.ones_like(t), hold_time=0.1) == 0


def test_mean_interval_covers_the_mean_is_seeded_and_counts_undefined() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(1.0, 0.2, size=20)
    r = mt.mean_interval(np.r_[x, np.nan])
    assert r["n"] == 20 and r["undefined"] == 1 and r["mean"] == pytest.approx(float(x.mean()))
    assert r["lo"] < r["mean"] < r["hi"]
    # about 1.96 standard errors each side
    se = float(x.std(ddof=1) / np.sqrt(x.size))
    assert (r["hi"] - r["lo"]) == pytest.approx(2 * 1.96 * se, rel=0.25)
    assert mt.mean_interval(np.r_[x, np.nan]) == r  # seeded
    one = mt.mean_interval([0.5])
    assert one["mean"] == 0.5 and one["lo"] is None and one["hi"] is None
    assert mt.mean_interval([np.nan])["mean"] is None


def test_rise_time_summary_censors_a_step_never_reached() -> None:
    t = np.arange(0.0, 4.0, 0.01)
    desired = np.where((t >= 1.0) & (t < 2.0), 1.0, 0.0) + np.where(t >= 3.0, 1.0, 0.0)
    measured = np.where((t >= 1.1) & (t < 2.0), 1.0, 0.0)  # the first step after 0.1 s; the last never
    r = mt.rise_time_summary(t, measured, desired)
    assert r["steps"] == 3 and r["reached"] == 2  # up at 1, down at 2 (at once), up at 3 (never)
    assert r["mean_reached"] == pytest.approx(mt.rise_time(t, measured, desired))
    # the unreached step counts as its whole window (3.0 -> 3.99 s): the censored mean is larger
    assert r["censored_mean"] == pytest.approx((r["mean_reached"] * 2 + 0.99) / 3, abs=0.011)
    assert r["censored_mean"] > r["mean_reached"]


def test_edge_delays_measure_the_pure_delay_of_a_step_response() -> None:
    t = np.arange(0.0, 2.0, 0.001)
    desired = np.where(t >= 0.5, 1.0, 0.0)
    measured = np.clip((t - 0.52) / 0.1, 0.0, 1.0)  # 20 ms dead time, then a 100 ms ramp
    d = mt.edge_delays(t, measured, desired)
    assert d["delay_10"] == pytest.approx(0.03, abs=0.002) and d["delay_50"] == pytest.approx(0.07, abs=0.002)
    assert math.isnan(mt.edge_delays(t, np.zeros_like(t), desired)["delay_50"])  # never reached


def test_crossing_delay_is_the_shift_of_a_delayed_sine_and_negative_for_a_lead():
    t = np.arange(0.0, 4.0, 0.002)
    d = np.sin(8.0 * t)
    assert mt.crossing_delay(t, np.sin(8.0 * (t - 0.013)), d) == pytest.approx(0.013, abs=2e-4)
    assert mt.crossing_delay(t, 0.5 * np.sin(8.0 * (t + 0.004)), d) == pytest.approx(-0.004, abs=2e-4)
    assert math.isnan(mt.crossing_delay(t, np.ones_like(t), d))  # a response that never changes sign
