"""Experiment ``device-torque``: the paper's Tables IV and V, both rendering modes.

This version runs **in-process** (``"over_ros_graph": false`` in the JSON): it calls
:func:`bihap_device.torque_experiment.run_device_torque`, which drives the device
emulator's firmware and physics through the real wire protocol (TorqueCommand frames
in, 500 Hz torque-sensor frames out, every frame encoded and decoded) and computes the
metrics with :mod:`bihap_eval.metrics` against the reference sampled at the sensor's
time stamps. The ROS-graph version (reference torque -> ``/bihap/feedback/command`` ->
``device_bridge`` -> ``device_emulator`` over a pty -> ``/bihap/device/torque_sensor``,
recorded to a bag) is not used yet: in real time on this shared 2-core machine the
bridge's host-side timing adds scheduling jitter that is not the device's, and the
emulator's lockstep clock is driven by the simulator's 25 Hz ``/clock``, too coarse for
8-16 rad/s torque tests. Known gap, stated in every result.

Conditions: sine A in {0.015, 0.030} N·m, ω in {8, 16} rad/s; square A in {0.01, 0.02}
N·m, ω = 5 rad/s; 5 tests each (noise seeds) in the full run, 1 with ``--quick``; modes
``velocity_pid`` (the paper's) and ``feedforward``.
"""
from __future__ import annotations

import math
import time
from typing import Any

NAME = "device-torque"
FULL = {"tests": 5}
QUICK = {"tests": 1}


def run(opts: Any) -> dict:
    """Run Tables IV/V (in-process emulator); the JSON result."""
    from bihap_device import protocol as p  # noqa: PLC0415
    from bihap_device import torque_experiment as te  # noqa: PLC0415

    from bihap_eval.graph_runner import Progress  # noqa: PLC0415

    tests = int(opts.tests or (QUICK if opts.quick else FULL)["tests"])
    seed = 0 if opts.seed is None else int(opts.seed)
    modes = (p.MODE_VELOCITY_PID, p.MODE_FEEDFORWARD)
    conditions = [("sine", a, w) for a, w in te.SINE_CONDITIONS] + \
                 [("square", a, w) for a, w in te.SQUARE_CONDITIONS]
    prog = Progress(NAME, len(modes) * len(conditions) * tests, unit="tests", enabled=not opts.quiet)
    per_test: list[dict] = []
    t0 = time.monotonic()
    done = 0
    for mode in modes:
        for cond in conditions:
            per_test += te.run_device_torque((mode,), tests, seed, conditions=[cond])
            done += tests
            prog.update(done, f"{te.MODE_NAMES[mode]} {cond[0]} A={cond[1]} ω={cond[2]}")
    prog.update(done, "done", force=True)
    rows = []
    for s in te.summarize(per_test):
        paper = s["paper"] or {}
        rows.append({
            "table": "IV" if s["signal"] == "sine" else "V", "mode": s["mode"], "signal": s["signal"],
            "amplitude": s["amplitude"], "omega": s["omega"], "tests": s["tests"],
            "ours": s["mean"], "std": s["std"], "paper": paper,
            "ratio": {k: (s["mean"][k] / v if k in s["mean"] and v else None) for k, v in paper.items()},
        })
    # one trace per signal shape for the report's plot (the paper's Fig. 8)
    plots = {}
    for kind, a, w in (("sine", 0.015, 8.0), ("square", 0.010, 5.0)):
        tr = te.run_trial(kind, a, w, p.MODE_VELOCITY_PID, seed=seed * 1000)
        n = min(tr.t.size, 1500)
        plots[f"{kind} A={a} ω={w}"] = {"t": [round(float(x), 4) for x in tr.t[:n]],
                                        "desired": [round(float(x), 6) for x in tr.desired[:n]],
                                        "measured": [round(float(x), 6) for x in tr.measured[:n]]}
    return {
        "experiment": NAME, "tables": ["IV", "V"], "rows": rows, "per_test": per_test, "plots": plots,
        "over_ros_graph": False,
        "how": "in-process: bihap_device.torque_experiment.run_device_torque (emulator firmware + physics "
               "through the wire protocol; 500 Hz torque sensor); no bag",
        "metrics_source": te.METRICS_SOURCE, "seed": seed, "quick": bool(opts.quick), "tests_per_row": tests,
        "run_s": round(time.monotonic() - t0, 2),
    }


def table_lines(result: dict) -> list[str]:
    """Markdown tables per mode."""
    lines = []
    for table, keys in (("IV", ("rmse", "latency")), ("V", ("rmse", "overshoot", "rise_time"))):
        rows = [r for r in result["rows"] if r["table"] == table]
        if not rows:
            continue
        head = " | ".join(f"{k} ours | paper | ratio" for k in keys)
        lines += [f"Table {table} ({rows[0]['signal']}; over the ROS graph: {result['over_ros_graph']})", "",
                  f"| mode | A (N·m) | ω (rad/s) | {head} | tests |",
                  "|---|---|---|" + "---|" * (3 * len(keys)) + "---|"]
        for r in rows:
            cells = []
            for k in keys:
                cells += [_fmt(r["ours"].get(k)), _fmt(r["paper"].get(k)), _fmt(r["ratio"].get(k), 2)]
            lines.append(f"| {r['mode']} | {r['amplitude']:g} | {r['omega']:g} | " + " | ".join(cells)
                         + f" | {r['tests']} |")
        lines.append("")
    return lines


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


__all__ = ["NAME", "run", "table_lines"]
