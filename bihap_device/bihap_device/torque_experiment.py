"""Torque-fidelity experiment of the paper's Tables IV/V, on the emulated device (rclpy-free).

Reference torque (host) -> TorqueCommand frames (encoded, through the wire protocol)
-> :class:`~bihap_device.emulator.DeviceEmulator` -> rig torque-sensor frames (500 Hz)
-> metrics against the reference sampled at the sensor's time stamps.

Conditions (paper section IV): sine tau = A sin(w t), A in {0.015, 0.030} N*m,
w in {8, 16} rad/s; square tau = A sgn(sin(w t)), A in {0.01, 0.02} N*m, w = 5 rad/s;
5 tests each (tests differ in their noise seeds), for each rendering mode.
Each test starts with the wheel at rest at t = 0. The metrics window is a whole number
of reference periods (so the dominant frequency falls on an FFT bin) after
``settle_periods`` periods of settling (the wheel's start-up momentum offset), the
whole run lasting at most ``duration_s``. The host streams commands at
``command_rate_hz`` (zero-order hold in between), optionally delayed by
``link_delay_s`` (one-way). Besides the paper's metrics each square row has
``overshoot_filtered`` (%), the overshoot of the measured torque after a zero-phase
50 Hz low-pass: the raw peak of a 500 Hz noisy signal is partly sensor noise.

Run ``python -m bihap_device.torque_experiment`` (or the ``main()`` entry) for JSON rows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from . import protocol as p
from .emulator import DeviceEmulator, EmulatorOptions
from .firmware import FirmwareConfig

try:  # the project's shared metrics when available
    from bihap_eval import metrics as _m  # type: ignore[import-not-found]
    METRICS_SOURCE = "bihap_eval.metrics"
except Exception:  # pragma: no cover - depends on the workspace state
    from . import _metrics as _m
    METRICS_SOURCE = "bihap_device._metrics"

MODE_NAMES = {p.MODE_VELOCITY_PID: "velocity_pid", p.MODE_FEEDFORWARD: "feedforward"}

SINE_CONDITIONS: tuple[tuple[float, float], ...] = ((0.015, 8.0), (0.015, 16.0), (0.030, 8.0), (0.030, 16.0))
SQUARE_CONDITIONS: tuple[tuple[float, float], ...] = ((0.010, 5.0), (0.020, 5.0))

PAPER_TABLE_IV = {  # (A, w): (RMSE N*m, latency s)
    (0.015, 8.0): (0.0021, 0.0126), (0.015, 16.0): (0.0058, 0.0239),
    (0.030, 8.0): (0.0081, 0.0253), (0.030, 16.0): (0.0095, 0.0174),
}
PAPER_TABLE_V = {  # (A, w): (RMSE N*m, overshoot %, rise time s)
    (0.010, 5.0): (0.0043, 27.38, 0.0979), (0.020, 5.0): (0.0140, 11.16, 0.2262),
}


def reference(kind: str, amplitude: float, omega: float, t: float) -> float:
    """Reference torque at time ``t`` (s): 'sine' A sin(w t) or 'square' A sgn(sin(w t)), N*m."""
    s = math.sin(omega * t)
    if kind == "sine":
        return amplitude * s
    if kind == "square":
        return amplitude * (1.0 if s > 0.0 else -1.0 if s < 0.0 else 0.0)
    raise ValueError(f"unknown reference kind {kind!r}")


@dataclass(frozen=True)
class TrialResult:
    """Samples of one test: sensor time (s), measured and desired torque (N*m)."""

    t: np.ndarray
    measured: np.ndarray
    desired: np.ndarray
    max_speed: float
    saturated: bool


def analysis_window(omega: float, duration_s: float, settle_periods: int) -> tuple[float, float]:
    """(start, end) of the metrics window, s: whole periods after the settling periods."""
    period = 2.0 * math.pi / omega
    n = int(math.floor(duration_s / period + 1e-9)) - settle_periods
    if n < 1:
        raise ValueError(f"duration {duration_s} s too short for {settle_periods} settling periods "
                         f"+ 1 period of {period:.3f} s")
    return settle_periods * period, (settle_periods + n) * period


def run_trial(kind: str, amplitude: float, omega: float, mode: int, *, seed: int = 0,
              duration_s: float = 5.0, settle_periods: int = 1, command_rate_hz: float = 200.0,
              link_delay_s: float = 0.0, options: EmulatorOptions | None = None) -> TrialResult:
    """One test: stream the reference to a fresh emulator and record its torque sensor
    over the analysis window (see :func:`analysis_window`)."""
    start, duration_s = analysis_window(omega, duration_s, settle_periods)
    if options is None:  # the mode's own default gains
        base = EmulatorOptions(config=FirmwareConfig.for_mode(mode))
        config = base.config
    else:  # the caller's gains, in this mode
        base = options
        config = dataclasses.replace(base.config, mode=mode)
    emu = DeviceEmulator(dataclasses.replace(base, config=config, torque_sensor=True), seed=seed)
    sequencer = p.Sequencer()
    decoder = p.StreamDecoder(accept=p.DEVICE_TO_HOST)
    period = 1.0 / command_rate_hz
    n_cmd = int(math.ceil(duration_s / period))
    pending: list[tuple[float, bytes]] = []  # (arrival time, frame)
    ts: list[float] = []
    meas: list[float] = []
    max_speed = 0.0
    saturated = False
    for k in range(n_cmd + 1):
        t_send = k * period
        if k < n_cmd:
            tau = reference(kind, amplitude, omega, t_send)
            frame = p.encode(sequencer.stamp(p.TorqueCommand(torque=tau), t_send * 1e6))
            pending.append((t_send + link_delay_s, frame))
        t_next = min((k + 1) * period, duration_s)
        while True:
            due = [f for f in pending if f[0] <= emu.time + 1e-12]
            for f in due:
                emu.receive(f[1])
                pending.remove(f)
            upcoming = [f[0] for f in pending if f[0] < t_next]
            stop = min(upcoming) if upcoming else t_next
            emu.advance_to(stop)
            if stop >= t_next - 1e-12:
                break
        for msg in decoder.feed(emu.read()):
            if isinstance(msg, p.TorqueSensorSample):
                ts.append(msg.stamp)
                meas.append(msg.torque_z)
            elif isinstance(msg, p.MotorState):
                max_speed = max(max_speed, abs(msg.speed))
            elif isinstance(msg, p.Status):
                saturated |= bool(msg.faults & (p.FAULT_BITS["SPEED_LIMIT"] | p.FAULT_BITS["VOLTAGE_SAT"]))
        if t_next >= duration_s:
            break
    t = np.asarray(ts)
    keep = (t >= start - 1e-9) & (t < duration_s - 1e-9)
    t = t[keep]
    desired = np.array([reference(kind, amplitude, omega, x) for x in t])
    return TrialResult(t, np.asarray(meas)[keep], desired, max_speed, saturated)


def trial_metrics(kind: str, amplitude: float, trial: TrialResult) -> dict[str, float]:
    """The paper's metrics of one test (Table IV for sines, Table V for squares), + latency for both."""
    out = {
        "rmse": _m.rmse(trial.measured, trial.desired),
        "latency": _m.latency(trial.t, trial.measured, trial.desired),
    }
    if kind == "square":
        out["overshoot"] = _m.overshoot(trial.measured, amplitude)
        out["rise_time"] = _m.rise_time(trial.t, trial.measured, trial.desired)
        out["overshoot_filtered"] = _m.overshoot(_zero_phase_lowpass(trial.t, trial.measured), amplitude)
    return out


def _zero_phase_lowpass(t: np.ndarray, x: np.ndarray, cutoff_hz: float = 50.0) -> np.ndarray:
    """4th-order Butterworth low-pass applied forward and backward (no delay)."""
    from scipy.signal import butter, sosfiltfilt

    fs = 1.0 / float(np.mean(np.diff(t)))
    sos = butter(4, cutoff_hz, fs=fs, output="sos")
    return sosfiltfilt(sos, x)


def run_device_torque(modes: Iterable[int] = (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD), tests: int = 5,
                      seed: int = 0, *, duration_s: float = 5.0, settle_periods: int = 1,
                      command_rate_hz: float = 200.0,
                      link_delay_s: float = 0.0, options: EmulatorOptions | None = None,
                      conditions: Iterable[tuple[str, float, float]] | None = None) -> list[dict]:
    """Run every condition x mode x test; one dict per test (JSON-ready).

    Row keys: table ('IV'|'V'), signal ('sine'|'square'), amplitude (N*m), omega (rad/s),
    mode (name), mode_id, test, seed, metrics (rmse N*m, latency s; overshoot %, rise_time s
    for squares), paper (the paper's numbers for that condition), max_speed (rad/s),
    saturated (the device reported speed/voltage saturation), samples, metrics_source.
    """
    if conditions is None:
        conditions = [("sine", a, w) for a, w in SINE_CONDITIONS] + \
                     [("square", a, w) for a, w in SQUARE_CONDITIONS]
    rows: list[dict] = []
    for mode in modes:
        if mode not in MODE_NAMES:
            raise ValueError(f"unknown rendering mode {mode}")
        for kind, amplitude, omega in conditions:
            for test in range(tests):
                s = seed * 1000 + test
                trial = run_trial(kind, amplitude, omega, mode, seed=s, duration_s=duration_s,
                                  settle_periods=settle_periods, command_rate_hz=command_rate_hz,
                                  link_delay_s=link_delay_s, options=options)
                if kind == "sine":
                    ref = PAPER_TABLE_IV.get((amplitude, omega))
                    paper = None if ref is None else {"rmse": ref[0], "latency": ref[1]}
                else:
                    ref = PAPER_TABLE_V.get((amplitude, omega))
                    paper = None if ref is None else {"rmse": ref[0], "overshoot": ref[1], "rise_time": ref[2]}
                rows.append({
                    "experiment": "device-torque", "table": "IV" if kind == "sine" else "V",
                    "signal": kind, "amplitude": amplitude, "omega": omega,
                    "mode": MODE_NAMES[mode], "mode_id": mode, "test": test, "seed": s,
                    "metrics": trial_metrics(kind, amplitude, trial), "paper": paper,
                    "max_speed": trial.max_speed, "saturated": trial.saturated,
                    "samples": int(trial.t.size), "duration_s": duration_s,
                    "window_s": [float(trial.t[0]), float(trial.t[-1])] if trial.t.size else None,
                    "settle_periods": settle_periods,
                    "command_rate_hz": command_rate_hz, "link_delay_s": link_delay_s,
                    "metrics_source": METRICS_SOURCE,
                })
    return rows


def summarize(rows: list[dict]) -> list[dict]:
    """Mean metrics per (mode, signal, amplitude, omega) beside the paper's numbers."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["mode"], r["signal"], r["amplitude"], r["omega"]), []).append(r)
    out = []
    for (mode, kind, a, w), rs in groups.items():
        keys = rs[0]["metrics"].keys()
        mean = {k: float(np.nanmean([r["metrics"][k] for r in rs])) for k in keys}
        std = {k: float(np.nanstd([r["metrics"][k] for r in rs])) for k in keys}
        out.append({"mode": mode, "signal": kind, "amplitude": a, "omega": w, "tests": len(rs),
                    "mean": mean, "std": std, "paper": rs[0]["paper"]})
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI: print one JSON object per test row (``--summary`` adds per-condition means)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="velocity_pid,feedforward",
                    help="comma list of: velocity_pid, feedforward")
    ap.add_argument("--tests", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=5.0, help="longest run per test, s")
    ap.add_argument("--settle-periods", type=int, default=1, help="reference periods left out at the start")
    ap.add_argument("--command-rate", type=float, default=200.0, help="host command rate, Hz")
    ap.add_argument("--link-delay", type=float, default=0.0, help="one-way host->device delay, s")
    ap.add_argument("--summary", action="store_true", help="also print per-condition means")
    args = ap.parse_args(argv)
    names = {v: k for k, v in MODE_NAMES.items()}
    try:
        modes = [names[m.strip()] for m in args.modes.split(",") if m.strip()]
    except KeyError as exc:
        ap.error(f"unknown mode {exc}")
    if args.tests < 1 or args.duration <= 0 or args.command_rate <= 0 or args.link_delay < 0 \
            or args.settle_periods < 0:
        ap.error("tests >= 1, duration > 0, settle-periods >= 0, command-rate > 0, link-delay >= 0 required")
    try:
        rows = run_device_torque(modes, args.tests, args.seed, duration_s=args.duration,
                                 settle_periods=args.settle_periods,
                                 command_rate_hz=args.command_rate, link_delay_s=args.link_delay)
    except ValueError as exc:
        print(f"device-torque: {exc}", file=sys.stderr)
        return 2
    for r in rows:
        print(json.dumps(r))
    if args.summary:
        for s in summarize(rows):
            print(json.dumps({"summary": s}))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
