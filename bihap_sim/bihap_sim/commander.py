"""When a lockstep sim may publish its first observation (rclpy-free; sim_node asks the graph).

The first observation must reach the node that answers it, and its answer must reach the sim:
otherwise the graph waits ``lockstep_timeout`` for an answer to an observation nobody got.
Matching is asynchronous and per endpoint, so "some observation reader is matched" is not
enough: in a graph with a recorder, the recorder's reader can match before the policy's
subscription even exists.
"""
from __future__ import annotations

from collections.abc import Iterable

from bihap_common.graph_match import reaches_wanted_reader

__all__ = ["commander_ready"]

NodeId = tuple[str, str]
"""(namespace, name) of a node as the ROS graph reports it."""


def commander_ready(command_publishers_matched: int, commanders: Iterable[NodeId],
                    observation_readers: Iterable[NodeId], observation_readers_matched: int) -> bool:
    """True once the first observation will reach a commander and its answer will reach the sim.

    ``command_publishers_matched``: publishers matched to the sim's command subscription;
    ``commanders``: the nodes the graph shows publishing commands; ``observation_readers``: the
    nodes the graph shows subscribing to observations (one entry per subscription);
    ``observation_readers_matched``: subscriptions matched to the sim's observation publisher.
    Ready when a command publisher is matched, a commander also subscribes to observations, and
    every observation subscription the graph shows is matched.
    """
    if command_publishers_matched <= 0:
        return False
    return reaches_wanted_reader(observation_readers, observation_readers_matched, commanders)
