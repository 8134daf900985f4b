"""The machine-speed reference recorded beside every experiment (bihap_eval.experiments.machine)."""
from __future__ import annotations

import pytest

from bihap_eval.experiments.machine import machine_reference
from bihap_eval.report import provenance_lines


def test_machine_reference_steps_the_core_and_reports_a_plausible_rate():
    ref = machine_reference(steps=20)
    assert ref["steps"] == 20
    # a MuJoCo hand step takes ~1-2 ms here: far from 0 and from a loop that skipped the physics
    assert 20.0 < ref["core_steps_per_s"] < 50_000.0


def test_machine_reference_refuses_no_steps():
    with pytest.raises(ValueError, match="steps must be >= 1"):
        machine_reference(steps=0)


def test_report_prints_the_machine_speed_beside_the_provenance():
    result = {"provenance": {"command": "./bihap experiment game", "machine": {
        "before": {"core_steps_per_s": 701.1}, "after": {"core_steps_per_s": 487.7}}}}
    lines = "\n".join(provenance_lines(result))
    assert "701.1 steps/s before the run, 487.7 after" in lines
    assert "machine speed" not in "\n".join(provenance_lines({"provenance": {"command": "x"}}))
