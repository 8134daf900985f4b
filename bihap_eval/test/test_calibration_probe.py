"""scripts/calibration_probe.py (issue 13): without cogging it reproduces the committed
calibration's residuals; cogging reaches the emulated plant and changes them."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "calibration_probe.py"


@pytest.fixture(scope="module")
def probe_mod():
    spec = importlib.util.spec_from_file_location("calibration_probe", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_probe_starts_from_the_committed_device_and_cogging_reaches_it(probe_mod, tmp_path) -> None:
    from bihap_eval.experiments import device_calibration as dc

    base = probe_mod.committed_fit()
    plain = probe_mod.probe(0.0, 14, base.sensor_noise, base)
    direct = dc.cost(dc.residuals(dc.measure(base)))
    assert plain["cost"] == pytest.approx(direct, rel=1e-9)
    cogged = probe_mod.probe(2e-3, 14, base.sensor_noise, base)
    over = {(r["amplitude"], r["metric"]): r["ours"] for r in cogged["residuals"] if r["table"] == "V"}
    over0 = {(r["amplitude"], r["metric"]): r["ours"] for r in plain["residuals"] if r["table"] == "V"}
    # a 2 mN·m detent torque shows in the square's raw peak (Eq. 9) on a 0.01 N·m square
    assert over[(0.01, "overshoot")] > over0[(0.01, "overshoot")] + 0.05
    out = tmp_path / "probe.json"
    assert probe_mod.main(["--cogging", "0", "--noise", "0.0006", "--json", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert len(rec["variants"]) == 1 and rec["provenance"]["fit_seed"] == dc.FIT_SEED
    with pytest.raises(SystemExit):
        probe_mod.main(["--cogging", "-1"])
