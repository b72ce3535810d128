"""The tag that says which state an answer answers (msg_adapters.answer)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from msg_adapters.answer import TAG_BITS, carries, stamp_tag, state_tag, tag_answer
from msg_adapters.joint_state import ns_to_stamp, state_to_msg


@pytest.mark.parametrize("u", [0.0, -0.0, 1e-300, 0.37, -7.77, 10.0, -1e6])
def test_a_tagged_answer_carries_its_tag_and_moves_the_voltage_by_at_most_the_tag_bits(u):
    for tag in (0, 1, 0x5A5A, (1 << TAG_BITS) - 1):
        v = tag_answer(u, tag)
        assert carries(v, tag)
        assert not carries(v, tag ^ 1)
        assert abs(v - u) <= abs(u) * 2.0 ** -(52 - TAG_BITS) + 1e-318
        assert math.copysign(1.0, v) == math.copysign(1.0, u)


@pytest.mark.parametrize("u", [10.0, -10.0, 9.999999999999999, 3.0, -1e-300])
def test_a_value_within_a_limit_is_tagged_within_it(u):
    """A clamped answer, tagged with ``limit``, stays at or below it (a plant clipping at it counts nothing)."""
    for tag in (0, 1, 0x8000, (1 << TAG_BITS) - 1):
        v = tag_answer(u, tag, 10.0)
        assert carries(v, tag) and abs(v) <= 10.0
        assert abs(v - u) <= abs(u) * 2.0 ** -(52 - TAG_BITS - 1) + 1e-318
    assert tag_answer(10.0, 0xFFFF) > 10.0   # without the limit: above it


def test_non_finite_answers_pass_unchanged():
    assert math.isnan(tag_answer(math.nan, 7)) and tag_answer(math.inf, 7) == math.inf
    assert carries(math.nan, 7) and carries(-math.inf, 7)


def test_the_tag_is_the_state_stamp_s_and_neighbouring_states_differ():
    ns = 1_766_400_000_123_456_789
    msg = state_to_msg(np.zeros(4), 0.0)
    msg.header.stamp = ns_to_stamp(ns)
    assert state_tag(msg) == stamp_tag(ns)
    tags = [stamp_tag(ns + 2_000_000 * k) for k in range(1000)]   # 2 s at 500 Hz
    assert all(a != b for a, b in zip(tags, tags[1:], strict=False))
    assert all(0 <= t < 1 << TAG_BITS for t in tags)


def test_a_value_from_elsewhere_carries_a_given_tag_about_once_in_two_to_the_tag_bits():
    rng = np.random.default_rng(3)
    values = rng.uniform(-10.0, 10.0, 200_000)
    hits = sum(carries(float(v), 0x1234) for v in values)
    assert hits <= 20   # expected 3 (200000 / 65536); 20 is far beyond any plausible count
