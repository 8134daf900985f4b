"""TargetBuffer: which EF_t target answers an observation (newest vs causal), readiness, capacity."""
from __future__ import annotations

import pytest

from bihap_policy.target_buffer import TargetBuffer

MS = 1_000_000


def test_causal_never_takes_a_target_from_the_observation_s_future() -> None:
    b = TargetBuffer()
    for k in range(1, 4):  # a generator one step ahead: targets for 40, 80, 120 ms
        b.add(40 * k * MS, 0.1 * k)
    assert b.choose(80 * MS, 500 * MS, causal=True).yaw == pytest.approx(0.2)
    assert b.choose(100 * MS, 500 * MS, causal=True).yaw == pytest.approx(0.2)  # the last one before it
    assert b.choose(80 * MS, 500 * MS, causal=False).yaw == pytest.approx(0.3)  # real time: the newest
    assert b.choose(20 * MS, 500 * MS, causal=True).why == "none"  # all from its future


def test_ready_once_a_target_at_or_after_the_observation_arrived() -> None:
    b = TargetBuffer()
    assert not b.ready_for(40 * MS)
    b.add(40 * MS, 0.0)
    assert b.ready_for(40 * MS) and not b.ready_for(40 * MS + 1)
    b.add(120 * MS, 0.0)
    assert b.ready_for(80 * MS)  # (the 80 ms target may never come: a later one ends the wait)


def test_stale_targets_are_not_used() -> None:
    b = TargetBuffer()
    b.add(0, 0.5)
    assert b.choose(400 * MS, 500 * MS, causal=False).yaw == 0.5
    c = b.choose(600 * MS, 500 * MS, causal=False)
    assert c.yaw is None and c.why == "stale"
    assert TargetBuffer().choose(0, 500 * MS, causal=False).why == "none"


def test_out_of_order_and_repeated_stamps_and_capacity() -> None:
    b = TargetBuffer(capacity=3)
    b.add(80 * MS, 0.8)
    b.add(40 * MS, 0.4)  # late arrival: sorted in
    assert b.choose(60 * MS, 500 * MS, causal=True).yaw == 0.4
    b.add(40 * MS, -0.4)  # same stamp: replaced
    assert b.choose(60 * MS, 500 * MS, causal=True).yaw == -0.4 and len(b) == 2
    b.add(120 * MS, 1.2)
    b.add(160 * MS, 1.6)  # the oldest (40 ms) goes
    assert len(b) == 3 and b.choose(60 * MS, 500 * MS, causal=True).why == "none"
    with pytest.raises(ValueError):
        TargetBuffer(capacity=0)
