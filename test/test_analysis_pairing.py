"""The audit of the answer tags from a bag's arrays (sip_control.analysis.pairing)."""

from __future__ import annotations

import math

import numpy as np

from msg_adapters.answer import stamp_tag, tag_answer
from sip_control.analysis.pairing import REACH, audit_answers

PERIOD_NS = 2_000_000  # 500 Hz
STAMPS = 1_798_000_000_000_000_000 + PERIOD_NS * np.arange(200, dtype=np.int64)
RECV = STAMPS + 300_000  # each state recorded 0.3 ms after its stamp


def _answer(k: int, u: float = 1.25) -> float:
    return tag_answer(u, stamp_tag(int(STAMPS[k])))


def test_each_answer_is_paired_with_the_state_whose_tag_it_carries_and_its_lag_counted():
    # answers to states 10..19, each received 1 ms after its state: the newest before it
    values = [_answer(k) for k in range(10, 20)]
    recv = [int(RECV[k]) + 1_000_000 for k in range(10, 20)]
    # an answer to state 30 received after state 31 (lag -1), one to 40 after 43 (lag -3)
    values += [_answer(30), _answer(40)]
    recv += [int(RECV[31]) + 1000, int(RECV[43]) + 1000]
    # an answer received just before its state reached the recorder (lag +1)
    values += [_answer(50)]
    recv += [int(RECV[50]) - 1000]
    a = audit_answers("/t", np.array(values), np.array(recv), STAMPS, RECV)
    assert (a.messages, a.newest, a.other, a.own, a.none) == (13, 10, 3, 0, 0)
    assert a.lags == {-1: 1, -3: 1, 1: 1}


def test_a_value_of_no_recorded_state_is_counted_and_the_supervisors_own_values_apart():
    foreign = 7.77  # the law's value untouched: its low bits are not a state's tag (checked below)
    assert all(_answer(k, foreign) != foreign for k in range(60, 60 + 2 * REACH + 1))
    far = _answer(100)  # the tag of a state far beyond the reach of its receipt
    values = np.array([foreign, 0.0, 10.0, far, _answer(70), math.nan])
    recv = np.array([int(RECV[70]) + 1000] * 5 + [int(RECV[80]) + 1000])
    own = (values == 0.0) | (np.abs(values) >= 10.0)
    a = audit_answers("/sip/voltage", values, recv, STAMPS, RECV, own)
    assert (a.messages, a.newest, a.other, a.own, a.none) == (6, 2, 0, 2, 2)  # NaN carries every tag
    assert "2 no recorded state" in a.format_line() and "2 the supervisor's own" in a.format_line()


def test_no_states_no_pairs():
    a = audit_answers("/t", np.array([1.0, 2.0]), np.array([1, 2]), np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert (a.newest, a.other, a.none) == (0, 0, 2)


def test_a_tagged_clamp_is_an_answer_and_an_untagged_one_of_an_older_bag_the_supervisors_own():
    """The supervisor tags its clamped values (the plant takes no other): a tagged one answers its state."""
    values = np.array([_answer(70, 10.0), _answer(71, -10.0), 10.0, 0.0])
    recv = np.array([int(RECV[70]) + 1000, int(RECV[71]) + 1000, int(RECV[72]) + 1000, int(RECV[73]) + 1000])
    own = (values == 0.0) | (np.abs(values) >= 10.0 - 1e-9)
    a = audit_answers("/sip/voltage", values, recv, STAMPS, RECV, own)
    assert (a.newest, a.other, a.own, a.none) == (2, 0, 2, 0)
