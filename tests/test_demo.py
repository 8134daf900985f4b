"""`./bihap demo` (the README's first command) runs its graph and writes its report."""
from __future__ import annotations

import csv
from pathlib import Path

from bihap_eval import demo


def test_demo_records_and_reports(tmp_path: Path, ros_domain: int):
    out = tmp_path / "demo"
    rc = demo.main(["--out", str(out), "--duration", "1.0", "--rate", "20.0",
                    "--waveform", "square", "--amplitude", "0.5", "--no-bag"])
    assert rc == 0
    report = (out / "report.md").read_text()
    assert "square A=0.5 rad" in report and "time base: **step**" in report
    assert "| bihap_eval/reference_generator | 0 |" in report
    rows = list(csv.DictReader(open(out / "reference.csv")))
    assert len(rows) >= 15
    for r in rows:
        assert abs(float(r["yaw_rad"]) - float(r["formula_rad"])) < 1e-6
    assert (out / "reference.png").stat().st_size > 1000


def test_demo_rejects_bad_options(tmp_path: Path):
    assert demo.main(["--out", str(tmp_path), "--duration", "-1"]) == 2
