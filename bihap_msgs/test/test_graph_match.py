"""bihap_common.graph_match: a message published now reaches the wanted reader only when the
graph shows that reader and every reader the graph shows is matched."""
from bihap_common.graph_match import reaches_wanted_reader

POLICY = ("/", "policy_node")
RECORDER = ("/", "recorder")


def test_a_matched_recorder_is_not_enough_while_the_wanted_reader_is_missing() -> None:
    assert not reaches_wanted_reader([RECORDER], 1, [POLICY])


def test_every_reader_the_graph_shows_must_be_matched() -> None:
    assert not reaches_wanted_reader([RECORDER, POLICY], 1, [POLICY])
    assert reaches_wanted_reader([RECORDER, POLICY], 2, [POLICY])


def test_one_of_several_wanted_readers_is_enough() -> None:
    assert reaches_wanted_reader([POLICY], 1, [("/", "probe"), POLICY])


def test_node_names_work_as_ids_and_no_readers_is_never_ready() -> None:
    assert reaches_wanted_reader(["recorder", "policy_node"], 2, ["policy_node"])
    assert not reaches_wanted_reader([], 0, ["policy_node"])
    assert not reaches_wanted_reader([], 5, ["policy_node"])
