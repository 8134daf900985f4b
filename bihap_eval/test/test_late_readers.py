"""LateReaderResend: the last EF_t goes out again only for readers that may have missed it."""
from __future__ import annotations

import pytest

from bihap_eval.reference.late_readers import LateReaderResend


def test_nothing_published_nothing_to_resend():
    r = LateReaderResend(0.5)
    assert not r.due(0.0, 1) and not r.due(10.0, 3)


def test_a_reader_that_matches_after_the_sample_gets_it_once_after_settling():
    r = LateReaderResend(0.5)
    r.due(0.0, 1)
    r.published(1.0, 1)  # the one reader matched 1 s before: reached
    assert not r.due(2.0, 1)
    assert not r.due(2.1, 2)  # a second reader matches at 2.1 s
    assert not r.due(2.5, 2)  # not settled yet
    assert r.due(2.6, 2)
    assert not r.due(3.0, 2) and not r.due(9.0, 2)  # once


def test_a_reader_matched_just_before_the_publish_may_have_missed_it():
    r = LateReaderResend(0.5)
    r.due(0.0, 1)
    r.due(0.9, 2)  # matched 0.1 s before the publish: one side of the match may not be done
    r.published(1.0, 2)
    assert not r.due(1.3, 2)
    assert r.due(1.5, 2)
    assert not r.due(1.6, 2)


def test_a_flowing_stream_is_never_resent():
    r = LateReaderResend(0.5)
    r.due(0.0, 1)
    t, resends = 0.0, 0
    for k in range(100):  # 25 Hz, a reader joins at 1 s and another at 2 s
        t = 0.04 * k
        count = 1 + (t >= 1.0) + (t >= 2.0)
        r.published(t, count)
        resends += r.due(t + 0.02, count)
    assert resends == 0


def test_a_reader_replaced_by_another_gets_the_sample():
    r = LateReaderResend(0.5)
    r.due(0.0, 2)
    r.published(1.0, 2)
    assert not r.due(2.0, 1)  # one left
    assert not r.due(2.2, 2)  # its successor joined
    assert r.due(2.8, 2)


def test_no_readers_nothing_to_resend():
    r = LateReaderResend(0.5)
    r.due(0.0, 1)
    r.due(0.8, 0)
    r.published(0.9, 0)
    assert not r.due(5.0, 0)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_settle_must_be_positive(bad):
    with pytest.raises(ValueError):
        LateReaderResend(bad)
