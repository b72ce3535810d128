"""Which state each recorded command answers, read from the bag: the audit of the answer tags.

Every controller answer carries in its lowest significand bits a tag of the
stamp of the state it answers (:mod:`msg_adapters.answer`), and the
supervisor forwards an answer to ``/sip/voltage`` unchanged, only when it
carries its state's tag. So the bag alone says, for every command the plant
was sent, which recorded state it answers, or that it answers none:

- *a recorded state*: it carries the tag of one of the states the recorder
  received within :data:`REACH` states of the command's receipt (the lag is
  counted: 0 = the newest state received before it; the recorder's
  subscriptions see the state and the command in their own order, so a lag
  of +1 is a state received just after its answer, -1 the one before the
  newest);
- *the supervisor's own*: exactly 0 V (idle, fault, a missing answer), the
  one value it sends untagged. Its other values (an answer clamped at the
  voltage limit, homing's law) carry the tag of the state they answer, as
  the plant requires (:class:`sip_plant.commander.AnswerCheck`); a bag
  recorded before the supervisor tagged them has them untagged, and they
  count as its own;
- *none*: anything else. On a healthy run there is none: a command of no
  recorded state came from another writer, or the supervisor forwarded an
  answer it should not have. A tag matches by chance once in 65536.

Pure numpy over the arrays of a :class:`msg_adapters.bag.Run`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from msg_adapters.answer import stamp_tags, value_tags

__all__ = ["REACH", "PairingAudit", "audit_answers"]

#: States searched on either side of a command's receipt for the state it answers (50 ms at 500 Hz).
REACH = 25
_UNPAIRED = np.iinfo(np.int64).max   # the lag of an answer whose tag no state within REACH carries


@dataclass(frozen=True)
class PairingAudit:
    """What :func:`audit_answers` found for one topic of answers.

    Attributes
    ----------
    topic : str
    messages : int
        Messages on the topic in the bag.
    newest : int
        Answers to the newest state the recorder had received before them.
    other : int
        Answers to another recorded state within :data:`REACH` (``lags``: how many at each lag).
    own : int
        The supervisor's own values (0 V; untagged clamped or homing values of older bags; ``/sip/voltage`` only).
    none : int
        Of no recorded state.
    lags : dict of int to int
        Answers per lag other than 0: the answered state's place in the recorder's order from the newest
        state received before the answer (-1 the one before it, +1 one received just after the answer).
    """

    topic: str
    messages: int
    newest: int
    other: int
    own: int
    none: int
    lags: dict[int, int]

    def format_line(self) -> str:
        """One line of ``sip analyze``."""
        lag = ", ".join(f"{n} at lag {d:+d}" for d, n in sorted(self.lags.items()))
        own = f", {self.own} the supervisor's own (0 V, or untagged)" if self.own else ""
        return (f"{self.topic}: {self.messages} messages: {self.newest} answer the newest recorded state, "
                f"{self.other} another recorded state{f' ({lag})' if lag else ''}{own}, "
                f"{self.none} no recorded state")


def audit_answers(
    topic: str,
    values: np.ndarray,
    recv_ns: np.ndarray,
    state_stamp_ns: np.ndarray,
    state_recv_ns: np.ndarray,
    own: np.ndarray | None = None,
) -> PairingAudit:
    """Pair every answer of a topic with the recorded state whose tag it carries.

    Parameters
    ----------
    topic : str
        For the report.
    values : ndarray, shape (N,)
        The answers (V).
    recv_ns : ndarray of int64, shape (N,)
        Their receipt by the recorder (ns).
    state_stamp_ns, state_recv_ns : ndarray of int64, shape (K,)
        The recorded states' stamps and receipts (ns).
    own : ndarray of bool, shape (N,), optional
        Which values may be the supervisor's own (default none): counted as its own unless they carry a
        recorded state's tag and are not exactly 0 V.

    Returns
    -------
    PairingAudit
        Non-finite values carry every tag (:func:`msg_adapters.answer.carries`): counted as answers to the
        newest state.
    """
    values = np.asarray(values, dtype=float)
    n = values.shape[0]
    own = np.zeros(n, dtype=bool) if own is None else np.asarray(own, dtype=bool)
    order = np.argsort(state_recv_ns, kind="stable")
    s_recv = np.asarray(state_recv_ns, dtype=np.int64)[order]
    s_tags = stamp_tags(np.asarray(state_stamp_ns, dtype=np.int64)[order]) if len(order) else np.zeros(0, np.uint64)
    tags = value_tags(values)
    i = np.searchsorted(s_recv, np.asarray(recv_ns, dtype=np.int64), side="right") - 1   # the newest before
    found = np.full(n, _UNPAIRED)   # the lag of the nearest state whose tag the answer carries
    for d in sorted(range(-REACH, REACH + 1), key=abs):
        j = i - d
        ok = (j >= 0) & (j < len(s_tags)) & (found == _UNPAIRED)
        hit = ok.copy()
        hit[ok] = s_tags[j[ok]] == tags[ok]
        found[hit] = -d
    own = own & ~((found != _UNPAIRED) & (values != 0.0))   # tagged: an answer, though clamped or homing's
    finite = np.isfinite(values)
    answer = (found != _UNPAIRED) & finite & ~own
    found[~finite & ~own] = 0
    answer |= ~finite & ~own
    lags: dict[int, int] = {}
    for d in found[answer & (found != 0)]:
        lags[int(d)] = lags.get(int(d), 0) + 1
    newest = int(np.count_nonzero(answer & (found == 0)))
    other = int(np.count_nonzero(answer)) - newest
    n_own = int(np.count_nonzero(own))
    return PairingAudit(topic, n, newest, other, n_own, n - newest - other - n_own, lags)
