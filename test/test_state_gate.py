"""The pure pairing and acceptance rule of :mod:`sip_control.state_gate`.

A small simulation of the two sides: a controller that answers every state
its :func:`counting_gate` counts, in order, and a supervisor that counts by
the same rule, pairs answer k with state k, drops late ones after pairing
and answers each other one with the paired answer. Sequences with late, out-of-order, future and duplicate
states, answers before and after their state, and a controller restarted
mid-run; after each, every answer given must be the law at its state.
"""

from __future__ import annotations

import pytest

from sip_control.state_gate import (
    ACCEPTED,
    DUPLICATE,
    FUTURE,
    LATE,
    OUT_OF_ORDER,
    TAG_WINDOW,
    GateConfig,
    Pairing,
    StateGate,
    counting_gate,
)


def law(x: float) -> float:
    return 3.0 * x + 1.0


class Loop:
    """A controller and a supervisor over :func:`counting_gate`, :class:`Pairing` and the late check."""

    def __init__(self, past: float | None = 0.2) -> None:
        self.gate = counting_gate()          # the supervisor's count
        self.ctrl = counting_gate()          # the controller's, by the same rule
        self.past = past
        self.pairing = Pairing(("c",), resync_states=5)
        self.waiting: tuple[int, float] | None = None
        self.out: list[tuple[float, float]] = []   # (state value, command)
        self.late = 0

    def control(self, x: float, stamp: float, now: float) -> float | None:
        """The controller: the law's answer to a state it counts, None for the others."""
        return law(x) if self.ctrl.check(stamp, now) == ACCEPTED else None

    def state(self, x: float, stamp: float, now: float) -> None:
        """The supervisor receives a state."""
        if self.gate.check(stamp, now) != ACCEPTED:
            return
        k = self.pairing.on_state()
        if self.past is not None and now - stamp > self.past:
            self.late += 1
            return
        if self.waiting is not None:
            self.pairing.release(self.waiting[0])
        self.pairing.want(k)
        self.waiting = (k, x)
        self.try_answer()

    def both(self, x: float, stamp: float, now: float, before: bool = False) -> None:
        """A state reaching both, the controller's answer (if any) before or after the supervisor's receipt."""
        u = self.control(x, stamp, now)
        if before and u is not None:
            self.answer(u)
        self.state(x, stamp, now)
        if not before and u is not None:
            self.answer(u)

    def answer(self, u: float) -> None:
        self.pairing.on_answer("c", u)
        self.try_answer()

    def try_answer(self) -> None:
        if self.waiting is None:
            return
        k, x = self.waiting
        u = self.pairing.answer("c", k)
        if u is not None:
            self.out.append((x, u))
            self.pairing.release(k)
            self.waiting = None


def check(loop: Loop) -> None:
    assert loop.out, "nothing answered"
    for x, u in loop.out:
        assert u == law(x), (x, u)


def test_gate_verdicts_and_reset():
    g = StateGate(GateConfig(future_tolerance=0.1, past_tolerance=0.2))
    assert g.check(10.0, 10.0) == ACCEPTED
    assert g.check(10.0, 10.001) == DUPLICATE
    assert g.check(9.99, 10.002) == OUT_OF_ORDER
    assert g.check(9.0, 10.003) == LATE
    assert g.check(3610.0, 10.004) == FUTURE
    assert g.check(10.002, 10.004) == ACCEPTED      # the hour-ahead stamp left nothing behind
    assert g.check(float("nan"), 10.005) == OUT_OF_ORDER
    assert g.counts == {DUPLICATE: 1, OUT_OF_ORDER: 2, LATE: 1, FUTURE: 1}
    # a stamp ahead within tolerance is accepted and holds up the next ones, until reset
    assert g.check(10.09, 10.006) == ACCEPTED
    assert g.check(10.008, 10.008) == OUT_OF_ORDER
    g.reset()
    assert g.check(10.010, 10.010) == ACCEPTED
    # lockstep: no past tolerance
    g2 = StateGate(GateConfig(past_tolerance=None))
    assert g2.check(0.0, 100.0) == ACCEPTED


@pytest.mark.parametrize("before", [False, True], ids=["answer after", "answer before"])
def test_bad_states_in_between_pair_nothing_wrongly(before):
    loop = Loop()
    t = 100.0
    bad = {3: "late", 5: "future", 7: "dup", 9: "ooo", 10: "late", 12: "backlog"}
    last = None
    for i in range(1, 16):
        t += 0.002
        kind = bad.get(i, "ok")
        stamp = {"ok": t, "late": t - 5.0, "future": t + 3600.0, "dup": last, "ooo": (last or t) - 0.01,
                 "backlog": t - 0.5}[kind]
        x = float(i) if kind == "ok" else -1000.0 - i
        if kind == "backlog":            # a state newer than the last, old on arrival (a plant stall)
            stamp, now = t, t + 0.5
        else:
            now = t
        loop.both(x, stamp, now, before)
        if kind == "ok":
            last = stamp
    check(loop)
    assert [x for x, _ in loop.out] == [float(i) for i in range(1, 16) if i not in bad]
    assert loop.late == 1 and loop.gate.counts == {DUPLICATE: 1, OUT_OF_ORDER: 3, FUTURE: 1, LATE: 0}


@pytest.mark.parametrize("kind", ["ooo", "future", "dup", "late"])
def test_a_bad_state_interleaved_differently_in_the_two_readers(kind):
    """Another publisher's state reaches the controller before a plant state, the supervisor after it."""
    loop = Loop()
    t = 50.0
    for i in range(1, 12):
        t += 0.002
        if i == 6:
            stamp = {"ooo": t - 0.05, "future": t + 3600.0, "dup": t, "late": t - 1.0}[kind]
            xj = float(i) if kind == "dup" else -999.0        # a copy of the plant state, or not
            uj = loop.control(xj, stamp, t)                     # controller: the bad state first
            u = loop.control(float(i), t, t)
            loop.state(float(i), t, t)                          # supervisor: the plant's first
            loop.state(xj, stamp, t)
            for v in (uj, u):
                if v is not None:
                    loop.answer(v)
        else:
            loop.both(float(i), t, t)
    check(loop)
    assert len(loop.out) == 11


def test_slow_controller_answers_the_state_it_is_for():
    """Answers two states behind: the newest state waits for its own answer, older ones are given up."""
    loop = Loop()
    xs = [1.0, 2.0, 3.0, 4.0]
    for i, x in enumerate(xs):
        loop.state(x, 10.0 + 0.002 * i, 10.0 + 0.002 * i)
    for x in xs:
        loop.answer(law(x))            # the controller counted the same four
    assert loop.out == [(4.0, law(4.0))]


def test_restarted_controller_is_lost_then_rebased():
    loop = Loop()
    t = 10.0
    for i in range(1, 6):
        t += 0.002
        loop.state(float(i), t, t)
        loop.answer(law(float(i)))
    n_ok = len(loop.out)
    # the controller dies; states go on; a new one starts answering from state 9 on (its count from 0)
    loop.pairing.lose("c")
    for i in range(6, 20):
        t += 0.002
        loop.state(float(i), t, t)
        if i >= 9:
            loop.answer(law(float(i)))
    check(loop)
    assert loop.pairing.resyncs["c"] == 1 and not loop.pairing.lost["c"]
    assert len(loop.out) > n_ok
    # nothing was answered while lost (re-based at the 5th state whose earlier ones were all answered)
    assert all(x < 6 or x >= 13 for x, _ in loop.out)


def test_rebase_tolerates_some_late_answers():
    """A restarted controller whose answer comes after the next state now and then is re-based right."""
    loop = Loop()
    loop.pairing = Pairing(("c",), resync_states=10, resync_share=0.8)
    loop.pairing.lose("c")
    t = 10.0
    late = None
    for i in range(1, 60):
        t += 0.002
        loop.state(float(i), t, t)
        if late is not None:
            loop.answer(law(late))
            late = None
        if i >= 4:                       # the new controller's first state is the 4th
            if i % 7 == 0:
                late = float(i)          # answered after the next state
            else:
                loop.answer(law(float(i)))
    check(loop)
    assert loop.pairing.resyncs["c"] == 1 and len(loop.out) > 30


def test_answers_far_ahead_of_the_states_lose_the_controller():
    p = Pairing(("c",), max_ahead=3)
    p.on_state()
    for _ in range(4):
        assert p.on_answer("c", 0.0) is not None
    assert p.on_answer("c", 0.0) is None
    assert p.lost["c"]
    p.want(1)
    assert p.answer("c", 1) is None


def _tagged(k: int, value: float = 1.0) -> tuple[int, float]:
    """The tag of state ``k`` (as of a stamp k ms) and an answer ``value`` carrying it."""
    from msg_adapters.answer import stamp_tag, tag_answer

    tag = stamp_tag(k * 1_000_000)
    return tag, tag_answer(value + k, tag)


def test_an_answer_is_placed_by_its_tag_when_its_place_is_off():
    """The controller skipped state 3 (it did not count it): by place its next answer would be taken for state
    3's; its tag says 4, and every later answer lands on its own state."""
    p = Pairing(("c",))
    for k in range(1, 11):
        tag, _ = _tagged(k)
        assert p.on_state(tag) == k
        p.want(k)
        if k != 3:
            assert p.on_answer("c", _tagged(k)[1]) == k
    assert not p.lost["c"] and p.retagged["c"] == 1
    assert p.answer("c", 3) is None
    assert [p.answer("c", k) for k in (4, 10)] == [_tagged(4)[1], _tagged(10)[1]]


def test_a_lost_controller_is_paired_again_at_its_first_tagged_answer():
    """A restarted controller (lost) is re-based by the tag of its first answer, not after 25 states of lags."""
    p = Pairing(("c",))
    for k in range(1, 6):
        p.on_state(_tagged(k)[0])
        p.on_answer("c", _tagged(k)[1])
    p.lose("c")
    p.on_state(_tagged(6)[0])
    p.want(6)
    assert p.on_answer("c", _tagged(6)[1]) == 6   # the new controller's first answer, count 6 from before
    assert not p.lost["c"] and p.resyncs["c"] == 1 and p.answer("c", 6) == _tagged(6)[1]


def test_an_answer_carrying_no_recent_tag_is_dropped_and_the_next_keeps_its_place():
    """An answer to a state not counted here (or another process's value) in the place of state 1's answer:
    set aside, and the real answer to state 1 is still state 1's; dropped and counted once TAG_WINDOW states
    have come without its tag; a lost controller stays lost."""
    p = Pairing(("c",), tagged=True)
    p.on_state(_tagged(1)[0])
    p.want(1)
    assert p.on_answer("c", _tagged(99)[1]) is None
    assert not p.lost["c"] and p.answer("c", 1) is None
    assert p.on_answer("c", _tagged(1)[1]) == 1 and p.answer("c", 1) == _tagged(1)[1]
    for k in range(2, 2 + TAG_WINDOW):
        p.on_state(_tagged(k)[0])
        p.want(k)
        assert p.on_answer("c", _tagged(k)[1]) == k and p.answer("c", k) == _tagged(k)[1]
    assert p.unplaced["c"] == 1 and p.retagged["c"] == 0
    p.lose("c")
    assert p.on_answer("c", _tagged(99)[1]) is None and p.lost["c"]
    assert p.on_answer("c", float("nan")) is None   # non-finite: no tag to go by; still lost


def test_answers_before_the_first_state_and_answers_ahead_of_their_state_are_placed_by_their_tags():
    """A supervisor restarted in a running loop hears the controllers' answers to states it never counted,
    before its first state; then the executor may take an answer before the state it answers. With tags,
    none of the first is placed by its count (they would pass for the answers to states 1, 2, ...), and each
    of the second is placed at its state when it comes; the controller is never lost."""
    p = Pairing(("c",), tagged=True)
    for k in range(500, 580):   # answers to states this reader never got
        assert p.on_answer("c", _tagged(k)[1]) is None
    for k in range(1000, 1020):
        if k % 3 == 0:           # the answer first, then its state
            p.on_answer("c", _tagged(k)[1])
            n = p.on_state(_tagged(k)[0])
            p.want(n)
        else:
            n = p.on_state(_tagged(k)[0])
            p.want(n)
            p.on_answer("c", _tagged(k)[1])
        assert p.answer("c", n) == _tagged(k)[1], k
        p.release(n)
    assert not p.lost["c"] and p.unplaced["c"] == 80
    # without tags (a node that gives none), placing by count as before: the first answer is state 1's
    q = Pairing(("c",))
    q.on_answer("c", 1.0)
    q.on_state()
    q.want(1)
    assert q.answer("c", 1) == 1.0


def test_a_controller_is_current_only_while_its_answers_keep_up_with_the_states():
    """A supervisor working through a backlog of a controller's answers (a restart in a running loop) takes
    each answer after newer states: not current, so a start waits; once the answers catch up, current."""
    p = Pairing(("c",), tagged=True)
    assert p.current("c")                       # a graph's start: no answer yet
    for k in range(1, 4):
        p.want(p.on_state(_tagged(k)[0]))
        p.on_answer("c", _tagged(k)[1])
        assert p.current("c")
    for k in range(4, 14):                      # the answers now come 5 states late
        p.want(p.on_state(_tagged(k)[0]))
        if k >= 9:
            p.on_answer("c", _tagged(k - 5)[1])
        assert p.current("c") == (k == 4), k    # at state 4 the last answer is to the state before: current
    for k in range(9, 14):                      # the backlog taken: the answers keep up again
        p.on_answer("c", _tagged(k)[1])
    assert p.current("c")


def test_a_count_more_than_the_tag_window_behind_is_placed_by_the_tag():
    """A restarted supervisor whose state queue lagged the plant by 100 states: the swing-up's answers to them
    came before its first state, more than it sets aside; none placed, the count of the later answers fell
    100 states behind, beyond the window of known tags (seen in a fault run: every answer then discarded in
    idle, the controller never current, the start dropped twice). Such an answer is placed by its tag."""
    p = Pairing(("c",), tagged=True)
    for k in range(1, 101):                     # answers to states this reader has not counted yet
        p.on_answer("c", _tagged(k)[1])
    for k in range(1, 101):                     # the backlog of states: their early answers long dropped
        p.want(p.on_state(_tagged(k)[0]))
        p.release(k)
    assert p.unplaced["c"] == 100
    for k in range(101, 111):
        n = p.on_state(_tagged(k)[0])
        p.want(n)
        p.on_answer("c", _tagged(k)[1])
        assert p.answer("c", n) == _tagged(k)[1], k
        assert p.current("c")
    assert not p.lost["c"]
