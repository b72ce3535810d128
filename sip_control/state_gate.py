"""Which state a controller's answer belongs to, and which states the supervisor accepts.

Pure Python (no ROS): the rule that the controller nodes and the
``supervisor`` node apply, tested in-process (``test/test_state_gate.py``).

The problem
-----------
The controllers answer states on ``std_msgs/Float64`` topics: an answer
carries no stamp and no number, so the supervisor tells which state it
answers by its place in the controller's stream (below), and checks it by
the tag of its state's stamp that the answer carries in its lowest bits
(:mod:`msg_adapters.answer`, in the supervisor node: a check, not the
pairing; an answer that fails it is not used).

The rule
--------
1. **Count** (both sides, :func:`counting_gate`): the controllers and the
   supervisor count the same states, by the same rule: a JointState that
   decodes structurally (names, lengths; NaN and inf pass) whose stamp is
   strictly after the last counted stamp (else ``duplicate`` or
   ``out_of_order``) and not more than :data:`FUTURE_TOLERANCE` (0.1 s)
   ahead of the node's clock (else ``future``). A controller answers every
   counted state once, in order; its k-th answer belongs to the k-th
   counted state (:class:`Pairing`).
2. **Check** (supervisor only, after pairing): a counted state stamped
   more than ``state_timeout`` before the clock on arrival (``late``, real
   time) is not acted on, and its answers are discarded by number.

Why this split. A rule on the arrival time ("late on arrival") can give a
different verdict in two processes, and one disagreement would shift every
later pair by a sample: it is applied after pairing, by the supervisor
alone. The counting rule depends on the stream and on the clock only at a
tolerance far from where the plant's states are (its states are stamped
at or before the clock), so two processes disagree only on a state stamped
within their difference in arrival time (about a millisecond) of
``now + FUTURE_TOLERANCE``. And the order checks make the count
independent of where a rejected state falls in the stream: a state from
another publisher (stamped in the past, a copy of a plant state, or an
hour ahead) is rejected by every reader wherever it is interleaved with
the plant's states, whereas counting every decodable state would pair
differently in two readers that received it at different places (seen in
the graph test: the stabilizer got an injected state before the plant's
state that preceded it at the supervisor, after a retransmission).

What the stamp check leaves behind: an accepted stamp is at most
``FUTURE_TOLERANCE`` ahead of the clock, so a bad message can hold up the
plant's states for at most 0.1 s (on both sides alike), less than the
supervisor's ``state_timeout``; the one-hour stamp is rejected outright.
The supervisor's ``reset`` does not forget the last counted stamp: doing so
on one side only would part the counts.

Where the counts can still part, and what is done
-------------------------------------------------
- A controller restarts: its count starts again at some state the
  supervisor cannot know. The node sees its publisher change (a new
  endpoint in the graph) and calls :meth:`Pairing.lose`; the controller's
  answers are then not used (a fault if it is the active one) until
  :class:`Pairing` has re-based its count (:meth:`Pairing.on_state`): at
  each state's arrival it notes the lag, the number of earlier states
  minus the answers received; over ``resync_states`` (25) states the
  smallest lag, when it is seen in at least ``resync_share`` (80 %) of
  them, is the offset: those are the states at which the controller had
  answered every earlier one. This assumes the controller answers within
  one sample period most of that time (the one assumption that is not
  exact: a controller lagging by more than a period through 80 % of the
  window would be re-based one state off).
- An answer number far beyond the states counted (``max_ahead``): the
  counts are offset; the controller is lost as above.
- **By the tags**, where the node gives each state's tag to
  :meth:`Pairing.on_state` (the supervisor does): an answer whose place
  gives a state whose tag it does not carry (a state the controller skipped
  or counted that the supervisor did not) or a state older than the tags
  kept (a count fallen far behind), and every answer of a lost controller,
  is placed at the newest of the last :data:`TAG_WINDOW` states whose tag
  it carries, and the count re-based there at once. An
  answer that carries none of them is set aside, and the count shifted by
  one so that the next answer keeps its place: it may answer a state not
  counted yet (the controller's answer can be taken before the state it
  answers, when the node's executor finds both waiting), and is placed at
  that state, the count re-based there, when a state carrying its tag is
  counted within :data:`TAG_WINDOW` states. Otherwise it answered a state
  not counted here (one the reader did not get: a supervisor restarted
  in a running loop hears the controllers before its first state) or is
  another process's: dropped and counted (``unplaced``); a lost controller
  stays lost. With tags, no answer is placed by its count before the
  first state (it would answer a state that number never had). The lag
  rule above remains for answers without tags. A wrong tag matches by
  chance once in 65536 per state searched.
- A state from another publisher that passes the counting rule (stamped
  between two of the plant's, or slightly ahead) can be counted at
  different places by two readers; nothing in a Float64 answer can show it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from msg_adapters.answer import carries

__all__ = ["ACCEPTED", "DUPLICATE", "OUT_OF_ORDER", "FUTURE", "LATE", "REJECTIONS", "FUTURE_TOLERANCE",
           "GateConfig", "StateGate", "counting_gate", "Pairing"]

ACCEPTED = "accepted"
DUPLICATE = "duplicate"        # stamp equal to the last accepted state's
OUT_OF_ORDER = "out_of_order"  # stamp before the last accepted state's
FUTURE = "future"              # stamp more than future_tolerance ahead of the clock
LATE = "late"                  # stamp more than past_tolerance behind the clock
REJECTIONS = (DUPLICATE, OUT_OF_ORDER, FUTURE, LATE)
#: A state stamped more than this ahead of the node's clock is not counted (s). The same on both sides.
FUTURE_TOLERANCE = 0.1


@dataclass(frozen=True)
class GateConfig:
    """Tolerances of :class:`StateGate` (s).

    Attributes
    ----------
    future_tolerance : float
        A state stamped more than this ahead of the clock is rejected
        (``future``). Default :data:`FUTURE_TOLERANCE`, 0.1 s: 50 samples at
        500 Hz; in lockstep the clock (``/clock``) may trail a state by one
        sample.
    past_tolerance : float or None
        A state stamped more than this behind the clock on arrival is
        rejected (``late``); None: no such check (the counting rule).
    """

    future_tolerance: float = FUTURE_TOLERANCE
    past_tolerance: float | None = 0.2


class StateGate:
    """Checks on a state's stamp: :func:`counting_gate` is the counting rule of both sides.

    The checks, in order: ``future`` and ``late`` against the clock (so that a
    state stamped an hour ahead is rejected before it can become the last
    accepted stamp), then ``duplicate`` and ``out_of_order`` against the last
    accepted stamp. Every rejection is counted in :attr:`counts`.
    """

    def __init__(self, config: GateConfig | None = None) -> None:
        self.config = config or GateConfig()
        self.last_stamp: float | None = None
        self.counts = dict.fromkeys(REJECTIONS, 0)

    def check(self, stamp: float, now: float) -> str:
        """Verdict for a state stamped ``stamp`` received at ``now`` (same clock); accepted ones advance."""
        c = self.config
        if not math.isfinite(stamp):
            verdict = OUT_OF_ORDER
        elif stamp - now > c.future_tolerance:
            verdict = FUTURE
        elif c.past_tolerance is not None and now - stamp > c.past_tolerance:
            verdict = LATE
        elif self.last_stamp is not None and stamp == self.last_stamp:
            verdict = DUPLICATE
        elif self.last_stamp is not None and stamp < self.last_stamp:
            verdict = OUT_OF_ORDER
        else:
            self.last_stamp = stamp
            return ACCEPTED
        self.counts[verdict] += 1
        return verdict

    def reset(self) -> None:
        """Forget the last accepted stamp (the counters stay): the next state in tolerance is accepted."""
        self.last_stamp = None


def counting_gate() -> StateGate:
    """The counting rule of the controllers and the supervisor: future and order checks, no past tolerance."""
    return StateGate(GateConfig(future_tolerance=FUTURE_TOLERANCE, past_tolerance=None))


#: The states searched for the one whose tag an answer carries (the newest first; see the module docstring).
TAG_WINDOW = 8
#: Answers set aside per controller at most (while no state is counted, the oldest goes first).
ASIDE_LIMIT = 64


class Pairing:
    """Numbered states and numbered answers of the controllers: answer k of a controller belongs to state k.

    Parameters
    ----------
    names : tuple of str
        The controllers.
    resync_states : int
        The window (states) over which a lost controller's lag is measured
        before it is re-based (see the module docstring).
    resync_share : float
        The share of that window in which the controller must have answered
        every earlier state by the time the next arrived.
    max_ahead : int
        An answer numbered more than this beyond the states counted means
        the counts are offset: the controller is lost.
    tagged : bool
        The node gives every state's tag to :meth:`on_state` (the supervisor): answers are placed by their tags
        where their count does not fit, and never by their count before the first state.

    The states are numbered from 1 by :meth:`on_state`; the node calls
    :meth:`want` for a state it accepted and may answer, :meth:`answer` to
    read a controller's answer to it, :meth:`release` when done with it.
    Answers to states not wanted are discarded.
    """

    def __init__(self, names: tuple[str, ...], resync_states: int = 25, max_ahead: int = 200,
                 resync_share: float = 0.8, tagged: bool = False) -> None:
        self.names = names
        self.tagged = tagged
        self.resync_states = resync_states
        self.resync_share = resync_share
        self.max_ahead = max_ahead
        self.n = 0                                  # states counted
        self.received = dict.fromkeys(names, 0)     # answers received, per controller (all of them)
        self.offset = dict.fromkeys(names, 0)       # answer number r is the answer to state r + offset
        self.lost = dict.fromkeys(names, False)
        self._wanted: dict[int, dict[str, float]] = {}
        self._early: dict[str, dict[int, float]] = {c: {} for c in names}  # answers ahead of their state
        self._deltas: dict[str, deque[int]] = {c: deque(maxlen=resync_states) for c in names}
        self.resyncs = dict.fromkeys(names, 0)
        self.discarded = dict.fromkeys(names, 0)
        self._tags: dict[int, int] = {}             # state number -> its tag (the last TAG_WINDOW states)
        self.retagged = dict.fromkeys(names, 0)     # answers placed by their tag, not their count
        self.unplaced = dict.fromkeys(names, 0)     # answers that carry none of the recent states' tags
        # answers set aside: the tag of no counted state yet; (state count then, answer number, value)
        self._aside: dict[str, deque[tuple[int, int, float]]] = {c: deque() for c in names}
        self.last_placed = dict.fromkeys(names, 0)  # the state the last answer placed answers (0: none yet)

    # -- states -----------------------------------------------------------------
    def on_state(self, tag: int | None = None) -> int:
        """Count a state (``tag``: the tag its answers carry, :mod:`msg_adapters.answer`); returns its number
        (from 1). Re-bases a lost controller when it can."""
        self.n += 1
        if tag is not None:
            self._tags[self.n] = tag
            self._tags.pop(self.n - TAG_WINDOW, None)
            for c in self.names:
                self._place_aside(c, tag)
        for c in self.names:
            if self.lost[c]:
                # lag: answer r would belong to state r + lag if every earlier state was answered by now
                d = self._deltas[c]
                d.append((self.n - 1) - self.received[c])
                if len(d) == self.resync_states:
                    lag = min(d)
                    if sum(1 for v in d if v == lag) >= self.resync_share * self.resync_states:
                        self.offset[c] = lag
                        self.lost[c] = False
                        self.resyncs[c] += 1
                        d.clear()
        # an early answer to an earlier state that is not wanted now never will be (this one may still be)
        for c in self.names:
            early = self._early[c]
            if early:
                for k in [k for k in early if k < self.n and k not in self._wanted]:
                    del early[k]
                    self.discarded[c] += 1
        return self.n

    def want(self, k: int) -> None:
        """State ``k`` (the latest counted) is to be answered: collect its answers."""
        got = self._wanted.setdefault(k, {})
        for c in self.names:
            if k in self._early[c]:
                got[c] = self._early[c].pop(k)

    def release(self, k: int) -> None:
        """Done with state ``k`` (answered or abandoned): its later answers are discarded."""
        self._wanted.pop(k, None)

    def answer(self, name: str, k: int) -> float | None:
        """The answer of ``name`` to state ``k``, if it has arrived and the controller is paired."""
        if self.lost[name]:
            return None
        return self._wanted.get(k, {}).get(name)

    # -- answers ----------------------------------------------------------------
    def on_answer(self, name: str, value: float) -> int | None:
        """Take a controller's next answer; returns the number of the state it answers (None: not paired)."""
        self.received[name] += 1
        if not self._place_by_tag(name, value) or self.lost[name]:
            return None
        k = self.received[name] + self.offset[name]
        if k > self.n + self.max_ahead:
            self.lose(name)
            return None
        self.last_placed[name] = k
        if k in self._wanted:
            self._wanted[k][name] = value
        elif k > self.n:
            self._early[name][k] = value
        else:
            self.discarded[name] += 1
        return k

    def _place_by_tag(self, name: str, value: float) -> bool:
        """Re-base ``name`` where its answer's tag says, if its place gives a state whose tag it does not carry
        (or one older than the tags kept: a count far behind) or it is lost; False: the answer carries none of
        the recent states' tags, set aside (see the module docstring). Nothing without tags, for a non-finite
        answer, or for one ahead of the states counted."""
        if not math.isfinite(value) or not (self._tags or self.tagged):
            return True
        k = self.received[name] + self.offset[name]
        if self._tags and not self.lost[name] and (k > self.n or (k in self._tags and carries(value, self._tags[k]))):
            return True                              # in place (or ahead of the states: checked later)
        j = next((j for j in sorted(self._tags, reverse=True) if carries(value, self._tags[j])), None)
        if j is None:
            aside = self._aside[name]
            if len(aside) >= ASIDE_LIMIT:        # no state for a while (none counted yet): the oldest dropped
                aside.popleft()
                self.unplaced[name] += 1
            aside.append((self.n, self.received[name], value))  # its state may come yet
            if not self.lost[name]:
                self.offset[name] -= 1               # the next answer keeps its place
            return False
        self._rebase(name, j - self.received[name])
        return True

    def _place_aside(self, name: str, tag: int) -> None:
        """State ``n`` (just counted) carries ``tag``: the oldest answer set aside that carries it is its answer
        (the count re-based there); older ones, and those set aside more than TAG_WINDOW states ago, dropped."""
        aside = self._aside[name]
        while aside and aside[0][0] <= self.n - TAG_WINDOW:
            aside.popleft()
            self.unplaced[name] += 1
        i = next((i for i, (_, _, v) in enumerate(aside) if carries(v, tag)), None)
        if i is None:
            return
        for _ in range(i):
            aside.popleft()
            self.unplaced[name] += 1
        _, r, v = aside.popleft()
        self._rebase(name, self.n - r)
        self._early[name][self.n] = v
        self.last_placed[name] = self.n

    def _rebase(self, name: str, offset: int) -> None:
        """Answer number r answers state r + ``offset`` from now on (found by a tag); a lost controller is paired."""
        self.offset[name] = offset
        self.retagged[name] += 1
        if self.lost[name]:
            self.lost[name] = False
            self.resyncs[name] += 1
            self._deltas[name].clear()

    def current(self, name: str) -> bool:
        """Whether the answers of ``name`` keep up with the states here: none received yet (a graph's start),
        or its last answer placed answers the newest state counted or the one before (or a later one).

        False while this node works through a backlog of its answers: after a restart in a running loop its
        reader holds the answers to states it never counted, taken one per wake beside the states, so each
        state would be given up (a newer one came) before its answer is taken.
        """
        return self.received[name] == 0 or (not self.lost[name] and self.last_placed[name] >= self.n - 1)

    def lose(self, name: str) -> None:
        """The count of ``name`` can no longer be trusted (restart, offset): stop using its answers, re-base."""
        if not self.lost[name]:
            self.lost[name] = True
            self._deltas[name].clear()
            self._early[name].clear()
            self._aside[name].clear()
            for got in self._wanted.values():
                got.pop(name, None)
