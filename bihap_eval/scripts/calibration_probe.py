"""Probe a mechanism the device calibration does not have: cogging (detent) torque (issue 13).

    ./bihap python bihap_eval/scripts/calibration_probe.py [--cogging 0 0.001 0.0015 0.0025]
        [--periods 14 28] [--noise 0.0002 0.00064] [--json OUT]

Table IV's small sines come out *cleaner* on the calibrated emulated device than on the paper's
hardware (RMSE −33 … −52 %), which suggests an error the clean loop lacks. Cogging torque
``c sin(n θ)`` (``MotorParams.cogging``, ``cogging_periods``) adds RMSE without lag; the rig's
sensor noise is what gives Table V's overshoot (Eq. 9 takes the raw peak), so each variant also
sets the noise. Every variant runs the calibration's own trial (``device_calibration.measure``:
in-process firmware + physics over the wire protocol, one test a condition, fit seed block 900)
on the committed calibration (``bihap_device.calibration``) with only those terms changed, and
prints the cost (``device_calibration.cost``) and which of the 14 paper values are within
tolerance. Units: N·m, periods per revolution, N·m rms.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time
from pathlib import Path

from bihap_common.provenance import code_state
from bihap_device import calibration
from bihap_eval.experiments import device_calibration as dc


def committed_fit() -> dc.PlantFit:
    """The calibration the emulator uses (``bihap_device.calibration``) as a PlantFit."""
    return dc.PlantFit(resistance=calibration.PAPER_RESISTANCE, kt=calibration.PAPER_KT,
                       coulomb=calibration.PAPER_COULOMB, voltage_limit=calibration.PAPER_VOLTAGE_LIMIT,
                       torque_slew=calibration.PAPER_TORQUE_SLEW, link_delay_s=calibration.WIFI_MEAN_DELAY_S,
                       sensor_noise=calibration.PAPER_SENSOR_NOISE)


def probe(cogging: float, periods: int, noise: float, base: dc.PlantFit) -> dict:
    """One variant: the committed device with cogging ``cogging`` × sin(``periods`` θ) and sensor noise ``noise``."""
    fit = dataclasses.replace(base, sensor_noise=noise)
    opts = fit.options()
    opts = dataclasses.replace(opts, plant=dataclasses.replace(opts.plant, cogging=cogging, cogging_periods=periods))
    rows = dc.residuals(dc.measure(fit, options=opts))
    return {"cogging_nm": cogging, "cogging_periods": periods, "sensor_noise_nm": noise, "cost": dc.cost(rows),
            "within": sum(r["within"] for r in rows),
            "within_table_iv": sum(r["within"] for r in rows if r["table"] == "IV"),
            "within_table_v": sum(r["within"] for r in rows if r["table"] == "V"), "residuals": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cogging", type=float, nargs="+", default=[0.0, 0.001, 0.0015, 0.0025], help="N·m")
    ap.add_argument("--periods", type=int, nargs="+", default=[14, 28], help="per revolution")
    ap.add_argument("--noise", type=float, nargs="+", default=[2e-4, calibration.PAPER_SENSOR_NOISE], help="N·m rms")
    ap.add_argument("--json", type=Path, help="write every variant's residuals here")
    a = ap.parse_args(argv)
    if any(c < 0 for c in a.cogging) or any(n < 1 for n in a.periods) or any(x < 0 for x in a.noise):
        ap.error("--cogging and --noise must be >= 0, --periods >= 1")
    began = {"command": " ".join(["./bihap python bihap_eval/scripts/calibration_probe.py", *(argv or sys.argv[1:])]),
             "code": code_state(Path(__file__).resolve().parent), "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
             "device": calibration.describe(), "fit_seed": dc.FIT_SEED}
    base = committed_fit()
    out = []
    for c, n, x in itertools.product(a.cogging, a.periods, a.noise):
        if c == 0.0 and n != a.periods[0]:
            continue  # no cogging: the periods do not matter
        r = probe(c, n, x, base)
        out.append(r)
        cells = " ".join(f"{q['table']} {q['signal']} {q['amplitude']}/{q['omega']:g} {q['metric'][:4]} "
                         f"{q['relative_error']:+.0%}"
                         + ("" if q["within"] else "!") for q in r["residuals"])
        print(f"cogging {c:.4g} N·m × sin({n} θ), noise {x:.2g}: cost {r['cost']:.2f}, within {r['within']}/14 "
              f"(IV {r['within_table_iv']}/8, V {r['within_table_v']}/6) | {cells}", flush=True)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"provenance": began, "variants": out}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
