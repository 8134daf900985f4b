"""The bihap_eval nodes' parameter tables and their pure config functions (no ROS graph)."""
from __future__ import annotations

import math

import pytest

from bihap_common.params import Param
from bihap_eval.bags.params import PLAYER_PARAMETERS, RECORDER_PARAMETERS, player_config, recorder_config
from bihap_eval.game.params import PARAMETERS as GAME
from bihap_eval.game.params import game_node_config
from bihap_eval.reference.params import PARAMETERS as REFERENCE
from bihap_eval.reference.params import reference_node_config
from bihap_eval.simulated_operator.params import PARAMETERS as OPERATOR
from bihap_eval.simulated_operator.params import operator_node_config
from bihap_eval.station.params import PARAMETERS as STATION
from bihap_eval.station.params import is_loopback, station_config

TABLES = {"game": (GAME, game_node_config), "simulated_operator": (OPERATOR, operator_node_config),
          "reference_generator": (REFERENCE, reference_node_config),
          "recorder": (RECORDER_PARAMETERS, recorder_config), "player": (PLAYER_PARAMETERS, player_config),
          "operator_station": (STATION, station_config)}


def _defaults(table: tuple[Param, ...], **changes) -> dict:
    return {**{p.name: p.default for p in table}, **changes}


@pytest.mark.parametrize("node", sorted(TABLES))
def test_every_table_is_unique_described_and_its_defaults_in_range(node):
    table, _ = TABLES[node]
    names = [p.name for p in table]
    assert len(names) == len(set(names))
    for p in table:
        assert p.description, p.name
        if p.has_range:
            assert p.min <= p.default <= p.max, p.name


@pytest.mark.parametrize("node", sorted(TABLES))
def test_the_defaults_build(node):
    table, build = TABLES[node]
    values = _defaults(table, bag="some_bag") if node == "player" else _defaults(table)
    build(values)


@pytest.mark.parametrize("node, changes, named", [
    ("game", {"theta_s": 0.07}, "theta_n"),
    ("game", {"warmup": math.nan}, "warmup"),
    ("game", {"trigger": "clock"}, "trigger"),
    ("game", {"frame_id": ""}, "frame_id"),
    ("simulated_operator", {"subject": "F"}, "subject"),
    ("simulated_operator", {"gain": math.inf}, "gain"),
    ("simulated_operator", {"clock": "wall"}, "clock"),
    ("reference_generator", {"omega": math.inf}, "omega"),
    ("reference_generator", {"waveform": "saw"}, "waveform"),
    ("reference_generator", {"time_origin": math.nan}, "time_origin"),
    ("recorder", {"executor": "multi"}, "executor"),
    ("recorder", {"flush_period": math.nan}, "flush_period"),
    ("recorder", {"metadata": "[1]"}, "metadata"),
    ("player", {"bag": ""}, "bag"),
    ("player", {"bag": "b", "clock": "wall"}, "clock"),
    ("operator_station", {"host": "0.0.0.0"}, "allow_remote"),
    ("operator_station", {"subject": "a b"}, "subject"),
    ("operator_station", {"operators": "robots"}, "operators"),
])
def test_a_bad_value_is_a_value_error_naming_the_parameter(node, changes, named):
    table, build = TABLES[node]
    with pytest.raises(ValueError, match=named):
        build(_defaults(table, **changes))


def test_configs_carry_the_values():
    cfg = game_node_config(_defaults(GAME, scene="continuous", seed=7, trigger="timer", rate=10.0))
    assert cfg.game.scene == "continuous" and cfg.seed == 7 and cfg.trigger == "timer" and cfg.rate == 10.0
    op = operator_node_config(_defaults(OPERATOR, subject="c", gain=1.0))
    assert op.subject.name == "C" and op.subject.gain == 1.0   # NaN overrides keep the subject's values
    assert op.subject.visual_delay == 0.22
    rec = recorder_config(_defaults(RECORDER_PARAMETERS, metadata='{"a": 1, "b": "x"}'))
    assert rec.metadata == {"a": "1", "b": "x"} and rec.executor == "events"
    st = station_config(_defaults(STATION, host="0.0.0.0", allow_remote=True, yaw_limit=1.0))
    assert st.limits.yaw_limit == 1.0 and st.study.subject == "S01"
    assert is_loopback("::1") and is_loopback("localhost") and not is_loopback("192.168.1.2")
