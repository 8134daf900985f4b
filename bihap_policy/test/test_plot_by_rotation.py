"""scripts/plot_by_rotation.py: LABEL=PATH parsing, clear errors, and a PNG from committed evaluations."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "doc"


@pytest.fixture(scope="module")
def plot(load_script):
    return load_script("plot_by_rotation")


def test_committed_evaluations_plot_side_by_side(plot, tmp_path) -> None:
    out = tmp_path / "by_rotation.png"
    assert plot.main([f"shipped={DOC / 'shipped_by_rotation_62b637b.json'}",
                      f"tqc={DOC / 'tqc533k_by_rotation_6dcc5e8.json'}", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_bad_specs_and_files_are_clear_errors(plot, tmp_path, capsys) -> None:
    with pytest.raises(ValueError, match="LABEL=PATH"):
        plot.load(["no-equals-sign"])
    with pytest.raises(ValueError, match="cannot read"):
        plot.load([f"x={tmp_path / 'missing.json'}"])
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"episodes": 10}))
    with pytest.raises(ValueError, match="by_required_rotation"):
        plot.load([f"old={old}"])
    other = json.loads((DOC / "shipped_by_rotation_62b637b.json").read_text())
    other["by_required_rotation"] = other["by_required_rotation"][:2]
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(ValueError, match="different rotation bins"):
        plot.load([f"a={DOC / 'shipped_by_rotation_62b637b.json'}", f"b={tmp_path / 'other.json'}"])
    assert plot.main([f"x={tmp_path / 'missing.json'}", "--out", str(tmp_path / "x.png")]) == 2
    assert "cannot read" in capsys.readouterr().err
