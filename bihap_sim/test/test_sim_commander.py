"""bihap_sim.commander: when a lockstep sim may publish its first observation."""
from __future__ import annotations

from bihap_sim.commander import commander_ready

POLICY = ("/", "policy_node")
RECORDER = ("/", "recorder")


def test_a_matched_recorder_alone_does_not_start_the_sim():
    # the policy's command publisher is up, its observation subscription not yet
    assert not commander_ready(1, [POLICY], [RECORDER], 1)


def test_every_observation_reader_the_graph_shows_must_be_matched():
    assert not commander_ready(1, [POLICY], [RECORDER, POLICY], 1)
    assert commander_ready(1, [POLICY], [RECORDER, POLICY], 2)


def test_no_matched_command_publisher_means_no_answer_can_arrive():
    assert not commander_ready(0, [POLICY], [POLICY], 1)


def test_a_commander_that_reads_no_observations_does_not_count():
    assert not commander_ready(1, [("/", "probe")], [RECORDER], 1)
    assert commander_ready(1, [("/", "probe"), POLICY], [POLICY], 1)
