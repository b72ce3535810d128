"""One commander: whether the plant may apply a command now. Pure.

Only the supervisor may drive the motor. The plant cannot see who sent a
given message: in rclpy 7.1.6 the message info of ``take_message`` holds
the source and reception timestamps and sequence numbers but no publisher
GID, and the events executor does not call callbacks that take message
info anyway (``msg_adapters/ros/runtime.py``). What it can see:

- the number of publishers *matched* with its own subscription, from the
  subscription's ``matched`` event. DDS delivers data only from matched
  writers, and the event is dispatched before the first message of a new
  writer (measured: 57 ms before, over UDP loopback), so this count is
  never behind the data;
- the publishers of the topic in the ROS graph (node name, namespace,
  GID: ``get_publishers_info_by_topic``), which lags: a new publisher shows
  first as ``_NODE_NAME_UNKNOWN_``, and its name arrives later (the old
  ``count_publishers`` check saw a second publisher 1.58 s late).

The rule: a command is applied only while exactly one writer is matched,
the graph shows exactly one publisher, and its node is the commander (by
name and namespace). Anything else (a second writer matched and not yet
named, an unknown name, two publishers of the same name while a killed
supervisor's participant lingers) and the command is refused: the plant
holds 0 V and says why. The GID of the accepted publisher is remembered;
a new one (a restarted supervisor) is accepted once it is alone, and
logged.

Counting writers can lag the data: the rmw's count is updated when Fast
DDS tells its listener of a match, while Fast DDS may already deliver the
new writer's first messages from another thread (measured: a rogue's first
two commands applied in 1 of 6 runs of the intrusion faults). So each
command is also judged on its own (:class:`AnswerCheck`): a command other
than exactly 0 V must carry the answer tag (:mod:`msg_adapters.answer`) of
one of the states the plant published last. The supervisor's commands
always do (it forwards the controllers' tagged answers and tags its own
values); another process's, which knows nothing of the tags, fail with
probability ``1 - window / 2**TAG_BITS`` per message.

What this does not stop: a process that names itself ``supervisor`` while
the real one is absent and answers the plant's states with their tags
(``docs/safety.md``: the trust boundary).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from msg_adapters.answer import stamp_tag, value_tag

from .startgate import Endpoint

__all__ = ["AnswerCheck", "CommanderCheck", "Verdict", "answer_window"]

UNKNOWN = "_NODE_NAME_UNKNOWN_"


@dataclass(frozen=True)
class Verdict:
    """Whether commands are taken now, and why not."""

    ok: bool
    reason: str = ""


class CommanderCheck:
    """Tracks who may command; see the module docstring.

    Parameters
    ----------
    topic : str
        The command topic (for the messages).
    commander : str
        The accepted node name; ``namespace`` its namespace. "" = not known
        yet: fixed by :meth:`set_commander` (a plant's start gate found it),
        or, with ``learn`` set, learnt as the first publisher found alone,
        named, with at most one writer matched.
    """

    def __init__(self, topic: str, commander: str = "", namespace: str = "/") -> None:
        self.topic = topic
        self.commander = commander
        self.namespace = namespace
        self.matched: int | None = None   # writers matched with our subscription (None: no event yet)
        self.publishers: list[Endpoint] = []
        self.gid: tuple[int, ...] | None = None   # the accepted commander's GID
        self.changes = 0                          # commanders accepted after the first
        self.verdict = Verdict(False, "no commander yet")
        self.refusals = 0                         # verdict changes to refused (episodes)
        self.learn = False                        # learn the commander (see the class docstring)

    def set_commander(self, name: str, namespace: str = "/") -> Verdict:
        """Fix the commander (a plant's start gate found it)."""
        self.commander, self.namespace, self.learn = name, namespace, False
        return self._update()

    def on_matched(self, current_count: int) -> Verdict:
        """The subscription's matched event: the number of writers now matched."""
        self.matched = int(current_count)
        return self._update()

    def on_graph(self, publishers: Sequence[Endpoint]) -> Verdict:
        """The topic's publishers as the ROS graph shows them now."""
        self.publishers = list(publishers)
        return self._update()

    def _update(self) -> Verdict:
        v = self._judge()
        if v.ok and self.gid != self.publishers[0].gid:
            if self.gid is not None:
                self.changes += 1
            self.gid = self.publishers[0].gid
        if self.verdict.ok and not v.ok:
            self.refusals += 1
        self.verdict = v
        return v

    def _judge(self) -> Verdict:
        pubs = self.publishers
        if (not self.commander and self.learn and len(pubs) == 1 and pubs[0].node != UNKNOWN
                and (self.matched is None or self.matched <= 1)):
            self.commander, self.namespace = pubs[0].node, pubs[0].namespace  # learnt: from now on, only it
        if not self.commander:
            return Verdict(False, f"no commander on {self.topic} yet")
        names = ", ".join(sorted(p.node if p.node != UNKNOWN else "an unnamed node" for p in pubs)) or "none"
        if self.matched is not None and self.matched > 1:
            return Verdict(False, f"{self.matched} publishers on {self.topic} (graph: {names}): holding 0 V")
        if len(pubs) != 1:
            if not pubs:
                return Verdict(False, f"no publisher on {self.topic}")
            return Verdict(False, f"{len(pubs)} publishers on {self.topic} ({names}): holding 0 V")
        p = pubs[0]
        if p.node == UNKNOWN:
            return Verdict(False, f"the publisher on {self.topic} is not named yet: holding 0 V")
        if p.node != self.commander or _ns(p.namespace) != _ns(self.namespace):
            return Verdict(False, f"the publisher on {self.topic} is {_ns(p.namespace)}{p.node}, "
                                  f"not {_ns(self.namespace)}{self.commander}: holding 0 V")
        if self.matched == 0:
            return Verdict(False, f"no writer matched on {self.topic}")
        return Verdict(True)

    @property
    def ok(self) -> bool:
        return self.verdict.ok


def _ns(ns: str) -> str:
    ns = ns or "/"
    return ns if ns.endswith("/") else ns + "/"


def answer_window(hold_limit: float, rate: float) -> int:
    """The states a command may answer: those of the plant's longest hold of a command, plus two.

    Parameters
    ----------
    hold_limit : float
        The envelope's ``min(max_command_age, command_timeout)`` (s): an answer to an older state is older
        than any command the plant holds.
    rate : float
        States per second (Hz).

    Returns
    -------
    int
        ``ceil(hold_limit * rate) + 2`` states (17 with the shipped 30 ms at 500 Hz).
    """
    return int(math.ceil(hold_limit * rate - 1e-9)) + 2


class AnswerCheck:
    """Whether a command answers one of the plant's last ``window`` states; see the module docstring.

    Exactly 0 V is always taken (the safe value: what the supervisor sends
    idle or in fault, and what a refusal applies anyway); a non-finite value is
    left to the envelope, which rejects it whoever sent it. Thread-safe for
    one writer of :meth:`published` and readers of :meth:`answers` (a list
    ring: the plant_bridge's reader thread publishes while the executor
    judges).

    Parameters
    ----------
    window : int
        States remembered (:func:`answer_window`), >= 1.
    """

    def __init__(self, window: int) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1 state, got {window!r}")
        self.window = int(window)
        self._tags: list[int | None] = [None] * self.window
        self._i = 0
        self.refused = 0   #: commands refused: they carry none of the recent states' tags

    def published(self, stamp_ns: int) -> None:
        """The plant published a state stamped ``stamp_ns`` (integer ns)."""
        self._tags[self._i % self.window] = stamp_tag(stamp_ns)
        self._i += 1

    def answers(self, u: float) -> bool:
        """Whether the command ``u`` (V) may be taken: 0 V, non-finite, or tagged with a recent state.

        A refusal is counted (:attr:`refused`).
        """
        u = float(u)
        if u == 0.0 or not math.isfinite(u) or value_tag(u) in self._tags:   # (a None slot equals no tag)
            return True
        self.refused += 1
        return False
