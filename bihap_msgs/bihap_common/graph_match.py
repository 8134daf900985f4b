"""Will a message published now reach a given reader? (rclpy-free; the caller asks the graph.)

Endpoint matching is asynchronous and per endpoint: the graph can show a subscription before
it is matched to our publisher, and in a graph with a recorder the recorder's reader can match
before the reader we are waiting for exists at all. So "some reader is matched" is not enough:
a message published then is lost to the reader that matters. The rule used by the lockstep sim
(its first observation) and the game's conductor (its first EF_t): the graph shows a wanted
node among the topic's readers, and every reader the graph shows is matched to the publisher.
"""
from __future__ import annotations

from collections.abc import Hashable, Iterable

__all__ = ["reaches_wanted_reader"]


def reaches_wanted_reader(readers: Iterable[Hashable], readers_matched: int, wanted: Iterable[Hashable]) -> bool:
    """True once a message published now reaches one of ``wanted``.

    ``readers``: the topic's subscriptions as the graph shows them, one entry per subscription
    (a node id, e.g. ``(namespace, name)`` or a name: the same kind as ``wanted``);
    ``readers_matched``: subscriptions matched to our publisher (``get_subscription_count()``);
    ``wanted``: the nodes whose reader must be there.
    """
    shown = list(readers)
    if not set(wanted) & set(shown):
        return False
    return readers_matched >= len(shown)
