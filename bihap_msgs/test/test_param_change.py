"""Run-time parameter changes are merged and checked against the configuration builder."""
from types import SimpleNamespace as P

from bihap_common.param_change import change_error, merged


def _build(values: dict) -> dict:
    if values["rate"] <= 0:
        raise ValueError("rate must be > 0")
    return values


def test_merged_takes_known_names_only() -> None:
    assert merged({"rate": 1.0}, [P(name="rate", value=2.0), P(name="other", value=3)]) == {"rate": 2.0}


def test_merged_leaves_the_input_alone() -> None:
    values = {"rate": 1.0}
    merged(values, [P(name="rate", value=2.0)])
    assert values == {"rate": 1.0}


def test_change_error_reports_the_builder_reason() -> None:
    assert change_error({"rate": 1.0}, [P(name="rate", value=5.0)], _build) is None
    assert change_error({"rate": 1.0}, [P(name="rate", value=-1.0)], _build) == "rate must be > 0"
