"""The calibration's global stage (device_calibration.global_search): Sobol points over the whole
fit space, each within BOUNDS, the best one reported."""

import math

from bihap_eval.experiments import device_calibration as dc


def test_global_search_covers_the_bounds_and_reports_the_cheapest_point(monkeypatch):
    target = {"resistance": 8.0, "kt": 0.03}

    def fake_measure(fit, **_):
        return fit

    def fake_residuals(fit):  # distance in log space to a known optimum
        return [{"relative_error": math.log(getattr(fit, k) / v), "tolerance": 1.0} for k, v in target.items()]

    monkeypatch.setattr(dc, "measure", fake_measure)
    monkeypatch.setattr(dc, "residuals", fake_residuals)
    rec = dc.global_search(100, progress=False)
    assert rec["samples"] == 128  # rounded up to a power of two
    for h in rec["history"]:
        for k, (lo, hi) in dc.BOUNDS.items():
            assert lo <= h["params"][k] <= hi
    costs = [h["cost"] for h in rec["history"]]
    assert rec["best"]["cost"] == min(costs)
    assert rec["cost_quantiles"]["0"] == min(costs) < rec["cost_quantiles"]["0.5"]
    # 128 points spread over the log-range find one within a factor ~2 of the optimum in R and Kt
    assert abs(math.log(rec["best"]["params"]["resistance"] / 8.0)) < math.log(2.5)
    assert abs(math.log(rec["best"]["params"]["kt"] / 0.03)) < math.log(2.5)
    # the resistance range is covered, not a corner: points below 2 and above 20 ohm
    rs = [h["params"]["resistance"] for h in rec["history"]]
    assert min(rs) < 2.0 and max(rs) > 20.0


def test_a_device_with_an_undefined_metric_gets_a_finite_cost_above_every_defined_one(monkeypatch):
    monkeypatch.setattr(dc, "measure", lambda fit, **_: fit)
    monkeypatch.setattr(dc, "residuals", lambda fit: [{"relative_error": math.nan if fit.resistance > 10.0 else 0.5,
                                                       "tolerance": 0.25}])
    assert dc.score(dc.START) == math.log1p(4.0)
    assert dc.score(dc.START.__class__(**{**dc.START.__dict__, "resistance": 20.0})) == dc.UNDEFINED_COST
    rec = dc.global_search(64, progress=False)
    assert rec["best"]["params"]["resistance"] <= 10.0 and rec["best"]["cost"] == math.log1p(4.0)
    assert 0 < rec["undefined"] < 64
