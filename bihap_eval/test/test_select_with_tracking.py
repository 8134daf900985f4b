"""``./bihap policy select --tracking-tests``: the tracking term on selection-block seeds."""
from __future__ import annotations

import json

import pytest

from bihap_eval.experiments.policy_tracking import select_main
from bihap_policy.policy import SHIPPED_POLICY
from bihap_policy.seeds import SELECTION_TRACKING_BASE
from bihap_policy.ship import SELECTION_RULE_TRACKING, selection_score, tracking_score


def test_select_with_tracking_adds_the_term_and_records_its_rows(tmp_path) -> None:
    out = tmp_path / "sel.json"
    rc = select_main(["--candidates", str(SHIPPED_POLICY), "--episodes", "2", "--out", str(out),
                      "--tracking-tests", "1", "--tracking-steps", "40"])
    assert rc == 0
    sel = json.loads(out.read_text())
    assert sel["rule"] == SELECTION_RULE_TRACKING
    assert sel["tracking_seeds"] == [SELECTION_TRACKING_BASE, SELECTION_TRACKING_BASE + 5000]
    row = sel["candidates"][0]
    assert len(row["tracking"]) == 6 and all(r["tests"] == 1 for r in row["tracking"])
    assert row["upstream_score"] == pytest.approx(selection_score(row["scores"]))
    assert row["tracking_score"] == pytest.approx(tracking_score(row["tracking"]))
    assert row["score"] == pytest.approx(row["upstream_score"] + row["tracking_score"])
    assert "--seed 3500000" in sel["tracking_command"]


def test_select_refuses_tracking_on_the_tables_seeds(tmp_path, capsys) -> None:
    rc = select_main(["--candidates", str(SHIPPED_POLICY), "--episodes", "2", "--out", str(tmp_path / "s.json"),
                      "--tracking-tests", "1", "--tracking-seed", "2000000"])
    assert rc == 2
    assert "selection block" in capsys.readouterr().err
    assert not (tmp_path / "s.json").exists()
