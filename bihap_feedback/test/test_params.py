"""FeedbackParams: defaults, range checks, cross-field rules, the README table."""

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bihap_feedback.params import FeedbackParams, markdown_table, param_specs


def test_defaults_are_the_papers_controller():
    p = FeedbackParams().validate()
    assert (p.stiffness, p.damping, p.theta_s, p.theta_n) == (2.5, 1.0, 0.028, 0.056)
    assert p.flywheel_inertia == 4.8e-5
    assert 150.0 <= p.vibration_frequency <= 250.0


def test_every_field_has_a_spec_with_unit_and_description():
    names = [f.name for f in dataclasses.fields(FeedbackParams)]
    specs = list(param_specs())
    assert [s.name for s in specs] == names
    for s in specs:
        assert s.unit and s.description
        assert s.low <= s.default <= s.high
        assert isinstance(s.default, float)


@pytest.mark.parametrize("spec", list(param_specs()), ids=lambda s: s.name)
def test_out_of_range_values_are_rejected_with_the_name(spec):
    bad = [math.nan, math.inf, spec.high + 1.0 + abs(spec.high), spec.low - 1.0 - abs(spec.low)]
    if spec.low_open:
        bad.append(spec.low)
    if spec.high_open:
        bad.append(spec.high)
    for value in bad:
        with pytest.raises(ValueError, match=spec.name):
            dataclasses.replace(FeedbackParams(), **{spec.name: value}).validate()


def test_non_numbers_are_rejected():
    with pytest.raises(ValueError, match="torque_limit"):
        dataclasses.replace(FeedbackParams(), torque_limit="0.03").validate()
    with pytest.raises(ValueError, match="stiffness"):
        dataclasses.replace(FeedbackParams(), stiffness=True).validate()


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"theta_s": 0.06, "theta_n": 0.056}, "theta_n"),
        ({"theta_s": 0.05, "theta_n": 0.056, "hysteresis": 0.2}, "theta_n"),
        ({"threshold_adaptation": 2.0}, "threshold_adaptation"),
        ({"gain_adaptation": 2.5}, "gain_adaptation"),
        ({"torque_sign": 0.5}, "torque_sign"),
        ({"torque_sign": 0.0}, "torque_sign"),
    ],
)
def test_cross_field_rules(changes, match):
    with pytest.raises(ValueError, match=match):
        FeedbackParams().replace(**changes)


def test_torque_sign_minus_one_is_allowed():
    assert FeedbackParams().replace(torque_sign=-1.0).torque_sign == -1.0


def test_from_mapping():
    p = FeedbackParams.from_mapping({"stiffness": 3, "torque_limit": 0.02})
    assert p.stiffness == 3.0 and isinstance(p.stiffness, float)
    with pytest.raises(ValueError, match="unknown feedback parameter"):
        FeedbackParams.from_mapping({"stifness": 3.0})
    with pytest.raises(ValueError, match="torque_limit"):
        FeedbackParams.from_mapping({"torque_limit": 5.0})


def test_markdown_table_lists_every_parameter():
    table = markdown_table()
    for s in param_specs():
        assert f"| `{s.name}` |" in table


@settings(max_examples=100)
@given(st.data())
def test_validate_raises_only_value_error(data):
    changes = {}
    for s in param_specs():
        if data.draw(st.booleans()):
            changes[s.name] = data.draw(st.floats(allow_nan=True, allow_infinity=True))
    p = dataclasses.replace(FeedbackParams(), **changes)
    try:
        p.validate()
    except ValueError:
        pass


def test_readme_table_is_in_sync():
    import os

    readme = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")
    with open(readme, encoding="utf-8") as f:
        text = f.read()
    block = text.split("<!-- params-table:begin -->\n", 1)[1].split("<!-- params-table:end -->", 1)[0]
    assert block.strip() == markdown_table().strip(), "regenerate the README table (see README)"


def test_node_parameter_table_and_pure_config() -> None:
    import pytest

    from bihap_feedback.params import (
        NODE_PARAMETERS,
        PARAMETERS,
        FeedbackParams,
        check_parameter_changes,
        feedback_node_config,
        param_specs,
    )

    names = [p.name for p in PARAMETERS]
    assert names[:5] == ["rate_hz", "event_driven", "input_timeout", "task_goal_timeout", "goal_fallback_to_target"]
    assert names[5:] == [s.name for s in param_specs()] and len(set(names)) == len(names)
    assert {p.name: (p.min, p.max) for p in NODE_PARAMETERS}["rate_hz"] == (1.0, 1000.0)
    values = {p.name: p.default for p in PARAMETERS}
    cfg = feedback_node_config(values)
    assert cfg.strategy == FeedbackParams() and cfg.rate_hz == 25.0 and cfg.event_driven
    assert cfg.input_timeout == 0.2 and cfg.task_goal_timeout == 0.0 and cfg.goal_fallback_to_target
    spec = next(iter(param_specs()))
    with pytest.raises(ValueError, match=spec.name):
        feedback_node_config({**values, spec.name: spec.high * 10 + 1})
    check_parameter_changes({"rate_hz": 50.0, "event_driven": False}, FeedbackParams())
    with pytest.raises(ValueError, match="rate_hz"):
        check_parameter_changes({"rate_hz": 5000.0}, FeedbackParams())
    with pytest.raises(ValueError, match="expected a bool"):
        check_parameter_changes({"event_driven": 1}, FeedbackParams())
    with pytest.raises(ValueError, match="expected a number"):
        check_parameter_changes({spec.name: "x"}, FeedbackParams())
