"""Calibrate the emulated device to the paper's hardware (issue 13): fit the motor/flywheel model,
the firmware's unstated limits and the link delay so that the paper's own velocity-PID gains
(P 0.2, I 20, D 0, Tf 0.01 s) reproduce its Tables IV and V.

What is fitted (:class:`PlantFit`; the paper gives J = 4.8e-5 kg·m², the gains and a 12 V
battery, nothing else about the drive):

- ``resistance`` R (Ω) and ``kt`` = Ke (N·m/A) of the BLDC in SimpleFOC voltage mode,
- ``coulomb`` (N·m), the bearing friction of the wheel,
- ``voltage_limit`` (V), the firmware's phase-voltage clamp (≤ the 12 V battery),
- ``torque_slew`` (N·m/s), a slew limit of the commanded torque before it becomes the wheel's
  acceleration (``FirmwareConstants.torque_slew``). The paper does not say how its torque
  command becomes a speed target; its Table V says the edges are slew-limited: the rise time
  grows in proportion to the step (0.098 s for 2A = 0.02, 0.226 s for 0.04 N·m: ~0.17 N·m/s
  both) and the square RMSE is what a ramp of that slope leaves,
- ``link_delay_s``, the one-way host → device delay of the paper's Wi-Fi link (the latencies of
  Table IV include it),
- ``sensor_noise`` (N·m rms), the rig torque sensor's white noise: Eq. 9 takes the raw peak, so
  on a well-damped device Table V's overshoot is mostly the noise's extreme (27 % of 0.01 and
  11 % of 0.02 N·m are both ~3 mN·m).

Every test starts with the wheel at the centre of its speed swing
(:func:`~bihap_eval.experiments.device_torque.swing_centre`), as the experiment's tests do.

The speed limit is the firmware's hard limit (250 rad/s: the A = 0.02 square swings the wheel by
262 rad/s) and our momentum washout is off (dead band 250 rad/s: the paper describes none); the
rest is fixed at the emulator's defaults (L 2 mH, viscous friction). The firmware's own model of
the fitted plant carries the emulator's usual identification error
(:func:`bihap_device.emulator.believed_model`; the velocity loop uses no model, the feed-forward
mode does).

Procedure (:func:`fit`): every candidate runs the in-process experiment of
:mod:`bihap_eval.experiments.device_torque` (:func:`~bihap_eval.experiments.device_torque.run_trial`:
the emulator's firmware and physics driven over the wire protocol, 200 Hz commands, 500 Hz torque
sensor, the same analysis windows and estimators as the tables) on the six conditions, one test
each on the *fit* seed; the cost is :func:`cost`, a Cauchy loss of the relative residuals, each
divided by its tolerance (:data:`TOLERANCE`: Table V overshoot and rise ±25 %, Table IV RMSE and latency ±30 %,
Table V RMSE ±50 %, weighted in for shape only). Nelder–Mead in log-parameters from
:data:`START`, bounded by :data:`BOUNDS`. The fitted values are then *validated* on 5 tests per
condition on a disjoint seed block (:data:`VALIDATION_SEED`) and their sensitivity is measured
(each parameter ±10 %, the change of every metric).

    ./bihap python -m bihap_eval.experiments.device_calibration --out doc/calibration/device_calibration.json

writes the whole record (start, bounds, every evaluation, fitted values, residuals, validation,
sensitivity); :mod:`bihap_device.calibration` holds the fitted values that the emulator uses.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bihap_common.provenance import code_state
from bihap_device import calibration
from bihap_device import protocol as p
from bihap_device.emulator import EmulatorOptions
from bihap_device.physics import MotorParams
from bihap_eval import metrics
from bihap_eval.experiments import device_torque as te

#: metric -> the overshoot key of trial_metrics that Table V's "overshoot" is (Eq. 9, p_d = A)
SQUARE_KEYS = ("rmse", "overshoot", "rise_time")
SINE_KEYS = ("rmse", "latency")
#: relative tolerance of each table's metrics (issue 13); square RMSE is only weighted in
TOLERANCE = {("IV", "rmse"): 0.30, ("IV", "latency"): 0.30,
             ("V", "rmse"): 0.50, ("V", "overshoot"): 0.25, ("V", "rise_time"): 0.25}
FIT_SEED = 900
VALIDATION_SEED = 901
PARAMS = ("resistance", "kt", "coulomb", "voltage_limit", "torque_slew", "link_delay_s", "sensor_noise")



@dataclass(frozen=True)
class PlantFit:
    """Fitted parameters of the emulated paper device (SI units: Ω, N·m/A, V, rad/s, s)."""

    resistance: float
    kt: float
    coulomb: float
    voltage_limit: float
    torque_slew: float
    link_delay_s: float
    sensor_noise: float

    def options(self, mode: int = p.MODE_VELOCITY_PID) -> EmulatorOptions:
        """EmulatorOptions of this device in rendering ``mode`` (the mode's own gains)."""
        plant = dataclasses.replace(MotorParams(), resistance=self.resistance, kt=self.kt, ke=self.kt,
                                    coulomb=self.coulomb)
        return calibration.device_options(plant, self.voltage_limit, self.torque_slew, mode,
                                          sensor_noise=self.sensor_noise)

    def as_vector(self) -> np.ndarray:
        return np.array([getattr(self, k) for k in PARAMS], dtype=float)

    @classmethod
    def from_vector(cls, v: Any) -> "PlantFit":
        return cls(**{k: float(x) for k, x in zip(PARAMS, v)})


START = PlantFit(resistance=1.0, kt=0.08, coulomb=1.0e-3, voltage_limit=12.0, torque_slew=0.17, link_delay_s=0.01,
                 sensor_noise=1.0e-3)
BOUNDS = {"resistance": (0.8, 60.0), "kt": (0.003, 0.3), "coulomb": (1e-5, 0.01), "voltage_limit": (1.0, 12.0),
          "torque_slew": (0.01, 100.0), "link_delay_s": (0.0, 0.05), "sensor_noise": (1e-5, 0.005)}


def paper_targets() -> dict[tuple[str, float, float], dict[str, float]]:
    """(signal, A, ω) -> the paper's numbers of the velocity-PID device."""
    return {c: te.paper_of(*c) for c in te.conditions()}


def measure(fit: PlantFit, *, tests: int = 1, seed: int = FIT_SEED, mode: int = p.MODE_VELOCITY_PID,
            duration_s: float = te.FULL["duration_s"],
            options: EmulatorOptions | None = None) -> dict[tuple[str, float, float], dict[str, Any]]:
    """Mean metrics (and per-test values) of every condition on the emulated device ``fit``
    (``options``: the device instead of ``fit.options(mode)``, e.g. with a plant term the fit
    does not have; the link delay stays ``fit``'s)."""
    out = {}
    opts = options if options is not None else fit.options(mode)
    for cond in te.conditions():
        kind, a, w = cond
        per = []
        for j in range(tests):
            tr = te.run_trial(kind, a, w, mode, seed=seed * 1000 + j, duration_s=duration_s,
                              link_delay_s=fit.link_delay_s, options=opts, start_speed=te.swing_centre(kind, a, w))
            m = te.trial_metrics(kind, a, tr)
            m["voltage_saturated_share"] = tr.voltage_saturated_share
            m["speed_limited_share"] = tr.speed_limited_share
            per.append(m)
        keys = SINE_KEYS if kind == "sine" else SQUARE_KEYS
        out[cond] = {"mean": {k: float(np.mean([m[k] for m in per])) for k in keys},
                     "ci95": {k: metrics.mean_interval([m[k] for m in per]) for k in keys} if tests > 1 else {},
                     "voltage_saturated_share": float(np.mean([m["voltage_saturated_share"] for m in per])),
                     "speed_limited_share": float(np.mean([m["speed_limited_share"] for m in per])),
                     "tests": tests}
    return out


def residuals(measured: dict, targets: dict | None = None) -> list[dict]:
    """One row per (condition, metric): ours, paper, relative error, tolerance, within."""
    targets = targets or paper_targets()
    rows = []
    for cond, paper_row in targets.items():
        table = "IV" if cond[0] == "sine" else "V"
        for k, pv in paper_row.items():
            ours = measured[cond]["mean"][k]
            rel = (ours - pv) / abs(pv)
            tol = TOLERANCE[(table, k)]
            rows.append({"table": table, "signal": cond[0], "amplitude": cond[1], "omega": cond[2], "metric": k,
                         "ours": ours, "paper": pv, "relative_error": rel, "tolerance": tol,
                         "within": bool(abs(rel) <= tol)})
    return rows


def cost(rows: list[dict]) -> float:
    """Sum of log(1 + (relative error / tolerance)²): a row within its tolerance costs < 0.69, and
    one row the model cannot reproduce does not outweigh all the others (a Cauchy loss)."""
    return float(sum(math.log1p((r["relative_error"] / r["tolerance"]) ** 2) for r in rows))


UNDEFINED_COST = 1000.0
"""The cost of a device on which a metric is undefined (a step never reached: no rise time, a NaN
relative error): finite, so that the optimiser and the JSON record stay well-defined, and far
above any defined cost (the committed fit's is ~12)."""


def score(fit: PlantFit) -> float:
    """:func:`cost` of ``fit`` on the fit seed, :data:`UNDEFINED_COST` where a metric is undefined."""
    c = cost(residuals(measure(fit)))
    return c if math.isfinite(c) else UNDEFINED_COST


def _to_z(fit: PlantFit) -> np.ndarray:
    """Fit space: log of each parameter within its bounds (link delay: linear, in 10 ms units)."""
    z = []
    for k, v in zip(PARAMS, fit.as_vector()):
        z.append(v / 0.01 if k == "link_delay_s" else math.log(v))
    return np.array(z)


def _from_z(z: np.ndarray) -> PlantFit:
    v = []
    for k, x in zip(PARAMS, z):
        lo, hi = BOUNDS[k]
        val = x * 0.01 if k == "link_delay_s" else math.exp(x)
        v.append(min(max(val, lo), hi))
    return PlantFit.from_vector(v)


def fit(start: PlantFit = START, *, max_evals: int = 300, progress: bool = True) -> dict:
    """Nelder–Mead on :func:`cost` from ``start``; the record of the fit."""
    from scipy.optimize import minimize  # noqa: PLC0415 - lazy: scipy is slow to import

    history: list[dict] = []
    t0 = time.monotonic()

    def f(z: np.ndarray) -> float:
        cand = _from_z(z)
        c = score(cand)
        history.append({"params": dataclasses.asdict(cand), "cost": c})
        best = min(h["cost"] for h in history)
        if progress and (len(history) % 5 == 0 or len(history) == 1):
            bp = min(history, key=lambda h: h["cost"])["params"]
            print(f"[calibrate] eval {len(history)}/{max_evals}: cost {c:.2f} (best {best:.2f}: "
                  + ", ".join(f"{k} {v:.4g}" for k, v in bp.items()) + f"), {time.monotonic() - t0:.0f} s",
                  file=sys.stderr, flush=True)
        return c

    res = minimize(f, _to_z(start), method="Nelder-Mead",
                   options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-3, "adaptive": True})
    best = min(history, key=lambda h: h["cost"])
    return {"start": dataclasses.asdict(start), "bounds": BOUNDS, "fitted": best["params"],
            "cost": best["cost"], "evaluations": len(history), "optimizer": "scipy Nelder-Mead (adaptive)",
            "converged": bool(res.success), "message": str(res.message), "history": history,
            "fit_s": round(time.monotonic() - t0, 1)}


def _z_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the fit space (:func:`_to_z` of :data:`BOUNDS`' ends)."""
    return (_to_z(PlantFit(**{k: b[0] for k, b in BOUNDS.items()})),
            _to_z(PlantFit(**{k: b[1] for k, b in BOUNDS.items()})))


def global_search(samples: int, *, seed: int = 0, progress: bool = True) -> dict:
    """Scrambled Sobol points over the whole fit space (:data:`BOUNDS`, log-uniform; the link delay
    uniform), each scored by :func:`score` on the fit seed: whether another basin than the local
    fit's exists. ``samples`` is rounded up to a power of two (Sobol balance). The record: every
    point, the best, the cost quantiles."""
    from scipy.stats import qmc  # noqa: PLC0415 - lazy: scipy is slow to import

    m = max(0, math.ceil(math.log2(max(samples, 1))))
    lo, hi = _z_bounds()
    points = qmc.scale(qmc.Sobol(len(PARAMS), scramble=True, seed=seed).random_base2(m), lo, hi)
    history: list[dict] = []
    t0 = time.monotonic()
    for k, z in enumerate(points):
        cand = _from_z(z)
        history.append({"params": dataclasses.asdict(cand), "cost": score(cand)})
        if progress and ((k + 1) % 16 == 0 or k + 1 == len(points)):
            best = min(history, key=lambda h: h["cost"])
            print(f"[calibrate] global {k + 1}/{len(points)}: best cost {best['cost']:.2f} ("
                  + ", ".join(f"{n} {v:.4g}" for n, v in best["params"].items())
                  + f"), {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    costs = np.array([h["cost"] for h in history])
    best = min(history, key=lambda h: h["cost"])
    return {"sampler": "scipy.stats.qmc.Sobol (scrambled), log-uniform within BOUNDS", "seed": seed,
            "samples": len(points), "best": best,
            "cost_quantiles": {q: float(np.quantile(costs, float(q))) for q in ("0", "0.01", "0.1", "0.5")},
            "undefined": int(np.sum(costs >= UNDEFINED_COST)),
            "history": history, "search_s": round(time.monotonic() - t0, 1)}


def sensitivity(fitted: PlantFit, *, step: float = 0.10) -> list[dict]:
    """Each parameter ±``step`` (relative; link delay ±2 ms): the relative change of every metric."""
    base = measure(fitted)
    rows = []
    for k in PARAMS:
        for sgn in (-1.0, 1.0):
            v = getattr(fitted, k)
            new = v + sgn * 0.002 if k == "link_delay_s" else v * (1.0 + sgn * step)
            lo, hi = BOUNDS[k]
            if not lo <= new <= hi:  # (e.g. a voltage limit at the battery's 12 V: only downwards)
                continue
            m = measure(dataclasses.replace(fitted, **{k: new}))
            for cond, row in m.items():
                for mk, val in row["mean"].items():
                    b = base[cond]["mean"][mk]
                    rows.append({"parameter": k, "change": (f"{sgn * 2:+.0f} ms" if k == "link_delay_s"
                                                            else f"{sgn * step * 100:+.0f} %"),
                                 "signal": cond[0], "amplitude": cond[1], "omega": cond[2], "metric": mk,
                                 "base": b, "value": val,
                                 "relative_change": (val - b) / abs(b) if b else math.nan})
    return rows


def _jsonable(measured: dict) -> list[dict]:
    return [{"signal": c[0], "amplitude": c[1], "omega": c[2], **v} for c, v in measured.items()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="device_calibration", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON record of the fit")
    ap.add_argument("--max-evals", type=int, default=300)
    ap.add_argument("--start", nargs=len(PARAMS), type=float, metavar=tuple(p.upper() for p in PARAMS),
                    help="start point (default START)")
    ap.add_argument("--no-sensitivity", action="store_true")
    ap.add_argument("--global-samples", type=int, default=0, metavar="N",
                    help="first score N Sobol points over the whole fit space (rounded up to a power of two) "
                         "and start the local fit from the best of them and --start, whichever costs less")
    a = ap.parse_args(argv)
    start = PlantFit.from_vector(a.start) if a.start else START
    command = " ".join(["./bihap python -m bihap_eval.experiments.device_calibration", *(argv or sys.argv[1:])])
    began = {"command": command, "code": code_state(Path(__file__).resolve().parent),
             "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
    searched = {}
    if a.global_samples > 0:
        searched = global_search(a.global_samples)
        start_cost = score(start)
        searched["start_cost"] = start_cost
        if searched["best"]["cost"] < start_cost:
            start = PlantFit(**searched["best"]["params"])
        searched["local_fit_from"] = dataclasses.asdict(start)
    rec = {"provenance": began, **({"global": searched} if searched else {}), **fit(start, max_evals=a.max_evals)}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(rec, indent=1))  # the fit itself first: validation and sensitivity follow
    fitted = PlantFit(**rec["fitted"])
    rec["fit_residuals"] = residuals(measure(fitted))
    print("[calibrate] validating on 5 tests per condition (seed block "
          f"{VALIDATION_SEED})", file=sys.stderr, flush=True)
    val = measure(fitted, tests=5, seed=VALIDATION_SEED)
    rec["validation"] = {"seed": VALIDATION_SEED, "tests": 5, "measured": _jsonable(val),
                         "residuals": residuals(val)}
    if not a.no_sensitivity:
        print("[calibrate] sensitivity (each parameter ±10 %, delay ±2 ms)", file=sys.stderr, flush=True)
        rec["sensitivity"] = sensitivity(fitted)
    rec["fit_seed"] = FIT_SEED
    rec["tolerance"] = {f"{t}/{k}": v for (t, k), v in TOLERANCE.items()}
    a.out.write_text(json.dumps(rec, indent=1))
    for r in rec["validation"]["residuals"]:
        print(f"{r['table']:>2} {r['signal']:6} A={r['amplitude']:<5} ω={r['omega']:<4} {r['metric']:9} "
              f"ours {r['ours']:.4g} paper {r['paper']:.4g} ({r['relative_error']:+.0%}, tol ±{r['tolerance']:.0%})"
              f"{'' if r['within'] else '  OUT'}")
    print(json.dumps(rec["fitted"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
