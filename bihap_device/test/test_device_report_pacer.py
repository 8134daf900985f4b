"""ReportPacer: device reports at the rate all pass, faster ones are thinned, silence gets keep-alives."""
from __future__ import annotations

import pytest

from bihap_device.report_pacer import ReportPacer


def _passed(pacer: ReportPacer, times: list[float]) -> list[float]:
    return [t for t in times if pacer.report(t, t)]


def test_reports_at_the_rate_all_pass_even_with_jitter():
    pacer = ReportPacer(100.0, 0.05)
    times = [k * 0.01 + (0.0005 if k % 2 else -0.0005) for k in range(200)]  # 100 Hz, +-0.5 ms
    assert len(_passed(pacer, times)) == 200


def test_faster_reports_are_thinned_to_the_rate():
    pacer = ReportPacer(50.0, 0.05)
    passed = _passed(pacer, [k * 0.01 for k in range(1000)])  # 100 Hz reports, 10 s
    assert len(passed) == pytest.approx(500, abs=2)
    assert min(b - a for a, b in zip(passed, passed[1:])) >= 0.9 * 0.02 - 1e-12


def test_after_a_gap_it_resynchronises_instead_of_bursting():
    pacer = ReportPacer(100.0, 0.05)
    _passed(pacer, [k * 0.01 for k in range(10)])
    later = [5.0 + k * 0.001 for k in range(100)]  # 1 kHz burst after a 5 s gap
    assert len(_passed(pacer, later)) == pytest.approx(10, abs=1)


def test_keepalive_due_only_after_silence():
    pacer = ReportPacer(100.0, 0.05)
    assert pacer.keepalive_due(0.0)
    pacer.report(1.0, 1.0)
    assert not pacer.keepalive_due(1.04) and pacer.keepalive_due(1.05)
    pacer.sent(1.05)
    assert not pacer.keepalive_due(1.09)


def test_bad_rates_are_refused():
    with pytest.raises(ValueError, match="rate"):
        ReportPacer(0.0, 0.05)
