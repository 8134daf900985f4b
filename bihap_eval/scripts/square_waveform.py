"""The square response of a calibration record's emulated device, around one edge (issue 13).

    ./bihap python bihap_eval/scripts/square_waveform.py doc/calibration/device_calibration.json \
        doc/calibration/device_calibration_global_2789174.json

For each record (its ``fitted`` device, the paper's velocity-PID mode, the validation seed block)
and each Table V amplitude, prints the rig torque sensor's reading, 50 Hz zero-phase low-passed,
as a fraction of A every 15 ms from 20 ms before the first edge of the analysis window: what the
paper's Fig. 8(b) shows ("rounded edges at transitions", a brief overshoot after each step) and
the tables' numbers do not. ``--json FILE`` writes the same numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bihap_device import protocol as p
from bihap_eval.experiments import device_calibration as dc
from bihap_eval.experiments import device_torque as te


def edge_response(fit: dc.PlantFit, amplitude: float, *, seed: int = dc.VALIDATION_SEED * 1000,
                  every_s: float = 0.015, span_s: float = 0.6) -> dict:
    """Times (s, from the first reference edge) and the low-passed measured torque / A there."""
    trial = te.run_trial("square", amplitude, 5.0, p.MODE_VELOCITY_PID, seed=seed,
                         link_delay_s=fit.link_delay_s, options=fit.options(p.MODE_VELOCITY_PID),
                         start_speed=te.swing_centre("square", amplitude, 5.0))
    edge = int(np.flatnonzero(np.diff(np.sign(trial.desired)) != 0)[0]) + 1
    smooth = te.zero_phase_lowpass(trial.t, trial.measured)  # the tables' own filter
    t_edge = trial.t[edge]
    times = np.arange(-0.02, span_s, every_s)
    idx = [int(np.argmin(np.abs(trial.t - (t_edge + x)))) for x in times]
    return {"t_s": [round(float(x), 3) for x in times],
            "torque_over_a": [round(float(smooth[i] / amplitude), 3) for i in idx],
            "step_sign": float(np.sign(trial.desired[edge]))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("records", nargs="+", type=Path, help="calibration records (JSON with 'fitted')")
    ap.add_argument("--json", type=Path, help="write the numbers here")
    a = ap.parse_args(argv)
    out = []
    for rec_path in a.records:
        try:
            fit = dc.PlantFit(**json.loads(rec_path.read_text())["fitted"])
        except (OSError, KeyError, TypeError, ValueError) as exc:
            print(f"square_waveform: {rec_path}: not a calibration record ({exc})", file=sys.stderr)
            return 2
        for amp in (0.01, 0.02):
            r = edge_response(fit, amp)
            out.append({"record": str(rec_path), "amplitude": amp, **r})
            print(f"{rec_path.name} A={amp}: torque/A from 20 ms before the edge, every 15 ms "
                  f"(the step goes to {r['step_sign']:+.0f}):")
            print("  " + " ".join(f"{v:+.2f}" for v in r["torque_over_a"]))
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
