"""The supervisor node's pairing in one process: every command answers the state it follows.

``SupervisorNode`` is built in this process (rclpy, own domain, not spun) and
its callbacks are called directly: states, controller answers (before or
after their state), late, future, duplicate and out-of-order states, stop
and start, catch, release and homing. After every command the supervisor
publishes, the test checks that it is the answer to the last state it
accepted (the law at that state, clamped; 0 V in idle; the homing loop).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from msg_adapters.answer import state_tag, tag_answer
from msg_adapters.joint_state import state_to_msg
from sip_control.state_gate import ACCEPTED, TAG_WINDOW, counting_gate

LIMIT = 10.0


def stab(X) -> float:
    return float(40.0 * X[1] - 5.0 * X[0] + 0.3 * X[3] + 0.01)


def swing(X) -> float:
    return float(-3.0 * X[3] + 0.02)


class Harness:
    def __init__(self, node) -> None:
        self.node = node
        self.sent: list[float] = []
        node.pub_u = type("Pub", (), {"publish": lambda _s, m: self.sent.append(m.data)})()
        # each controller's writer heard by the node's reader (as on a graph the plant's start gate let start)
        self.writers = {"stabilizer": 1, "swingup": 1}
        node.sub_ctl = {c: type("Sub", (), {"get_publisher_count": lambda _s, c=c: self.writers[c]})()
                        for c in node.sub_ctl}
        # the states here follow each other within microseconds: a fixed deadline, not one from their period
        node.answer_deadline = 0.5
        self.seen = 0
        self.checked = 0
        # the controllers, modelled: each answers the states its counting rule counts (as ControllerNode)
        self.gates = {"stabilizer": counting_gate(), "swingup": counting_gate()}

    def trigger(self, name: str) -> bool:
        op = getattr(self.node, "ops", {}).get(name) or getattr(self.node.sup, name)
        return self.node.on_trigger(op, Trigger.Response()).success

    def state(self, X, stamp: float | None = None) -> None:
        self.node.on_state(state_to_msg(np.asarray(X, float), time.time() if stamp is None else stamp))

    def answer(self, name: str, value: float, stamp: float, tagged: bool = True) -> None:
        """A controller's answer to the state stamped ``stamp``, tagged as ControllerNode tags it
        (``tagged`` False: tagged with another state, as any other publisher's value would be)."""
        tag = tag_of(stamp)
        self.node.on_voltage(name, Float64(data=tag_answer(value, tag if tagged else tag ^ 1)))

    def expect(self, value: float | None) -> None:
        """The commands since the last call: exactly one, equal to ``value`` (None: none at all)."""
        new = self.sent[self.seen:]
        self.seen = len(self.sent)
        if value is None:
            assert new == [], f"no command expected, got {new}"
            return
        assert len(new) == 1, f"one command expected ({value}), got {new}"
        assert new[0] == pytest.approx(min(max(value, -LIMIT), LIMIT), abs=1e-9), (new[0], value)
        self.checked += 1

    def sample(self, X, before: bool = False, stamp: float | None = None, swingup: bool = False,
               wrong: float | None = None) -> None:
        """A state and the controllers' answers to it (``before``: the answers arrive first).

        A controller answers only a state its counting rule counts; ``wrong``: the value it answers
        with instead of the law (to see that such an answer never reaches the motor).
        """
        stamp = time.time() if stamp is None else stamp
        laws = [("stabilizer", stab)] + ([("swingup", swing)] if swingup else [])
        answers = [(name, f(X) if wrong is None else wrong) for name, f in laws
                   if self.gates[name].check(stamp, time.time()) == ACCEPTED]
        if before:
            for name, u in answers:
                self.answer(name, u, stamp)
        self.state(X, stamp)
        if not before:
            for name, u in answers:
                self.answer(name, u, stamp)


def tag_of(stamp: float) -> int:
    """The tag of a state stamped ``stamp`` (s)."""
    return state_tag(state_to_msg(np.zeros(4), stamp))


@pytest.fixture
def harness(ros_env):
    from sip_control.nodes.supervisor import SupervisorNode

    rclpy.init()
    try:
        node = SupervisorNode()
        try:
            yield Harness(node)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()


def X(k: int, alpha: float = 0.02) -> list[float]:
    return [0.001 * k, alpha + 0.001 * math.sin(k), 0.0, 0.05 * math.cos(k)]


def test_each_command_answers_the_state_it_follows(harness):
    h = harness
    h.sample(X(1))
    h.expect(0.0)                               # idle
    assert h.trigger("start")
    h.sample(X(2))
    h.expect(stab(X(2)))                        # the first command after start: this state's answer
    h.sample(X(3), before=True)
    h.expect(stab(X(3)))
    # a late state (older than the last): neither counts it
    h.sample(X(99), stamp=time.time() - 1.0, wrong=-99.0)
    h.expect(None)
    h.sample(X(4))
    h.expect(stab(X(4)))
    h.sample(X(5), before=True)
    h.expect(stab(X(5)))
    # a state stamped an hour ahead: dropped, and the plant's states go on being accepted
    h.sample(X(98), stamp=time.time() + 3600.0, wrong=77.0)
    h.expect(None)
    t6 = time.time()
    h.sample(X(6), stamp=t6)
    h.expect(stab(X(6)))
    # a duplicate and an out-of-order state, answers before and after
    h.sample(X(97), stamp=t6, before=True, wrong=55.0)
    h.expect(None)
    h.sample(X(96), stamp=t6 - 0.05, wrong=44.0)
    h.expect(None)
    assert h.node.gate.counts == {"duplicate": 1, "out_of_order": 2, "future": 1, "late": 0}
    h.sample(X(7))
    h.expect(stab(X(7)))
    # stop and start again (the fault suite's resume)
    assert h.trigger("stop")
    h.sample(X(8))
    h.expect(0.0)
    h.sample(X(9), before=True)
    h.expect(0.0)
    assert h.trigger("start")
    h.sample(X(10))
    h.expect(stab(X(10)))
    h.sample(X(11))
    h.expect(stab(X(11)))
    assert h.checked == 11


def test_a_start_waits_until_the_controllers_writer_is_heard(harness):
    """A supervisor restarted in a running loop may count states before its reader hears a controller's
    writer (discovery): a start then would fault on that controller's silence. It is deferred until the
    writer is heard, and carried out at the first state after (the stabilizer's answer to it forwarded)."""
    h = harness
    h.writers["stabilizer"] = 0
    h.sample(X(1))
    h.expect(0.0)
    assert h.trigger("start")                    # accepted, deferred
    h.sample(X(2))
    h.expect(0.0)
    assert h.node.sup.mode == "idle" and h.node.start_deadline is not None
    h.writers["stabilizer"] = 1
    h.sample(X(3))
    h.expect(stab(X(3)))
    assert h.node.sup.mode == "balance"


def test_catch_release_and_homing_answer_their_state(harness):
    h = harness
    h.node.set_parameters([Parameter("swing_up", value=True)])
    h.sample(X(1, alpha=1.0), swingup=True)
    h.expect(0.0)
    assert h.trigger("start")
    assert h.node.sup.mode == "swing_up"
    h.sample(X(2, alpha=1.0), swingup=True)
    h.expect(swing(X(2, alpha=1.0)))
    h.sample(X(3, alpha=1.0), swingup=True, before=True)
    h.expect(swing(X(3, alpha=1.0)))
    h.sample(X(4, alpha=0.1), swingup=True)     # catch: the stabilizer's answer to this state
    assert h.node.sup.mode == "balance"
    h.expect(stab(X(4, alpha=0.1)))
    h.sample(X(5, alpha=0.1), swingup=True)
    h.expect(stab(X(5, alpha=0.1)))
    h.sample(X(6, alpha=0.7), swingup=True)     # release: the swing-up's answer to this state
    assert h.node.sup.mode == "swing_up"
    h.expect(swing(X(6, alpha=0.7)))
    assert h.trigger("stop")
    h.sample(X(7, alpha=3.0), swingup=True)
    h.expect(0.0)
    assert h.trigger("home")
    Xh = [0.2, 3.0, 0.01, 0.0]
    h.sample(Xh, swingup=True)
    h.expect(max(-2.0, min(2.0, -20.0 * 0.2 - 2.0 * 0.01)))


def test_an_answer_after_the_deadline_is_not_published(harness):
    """Real time, ``answer_deadline`` set: an answer at hand later than that after its state is not sent."""
    h = harness
    h.node.answer_deadline = 0.02
    # the states below are 50 ms old: past the deadline, not yet past the state timeout (not dropped as late)
    h.node.cfg.current = h.node.sup.config = replace(h.node.cfg.current, state_timeout=0.2)
    t = time.time()
    for k in range(1, 3):
        h.sample(X(k), stamp=t - 0.05 + 0.002 * k)   # about 50 ms old on arrival
    assert h.sent == [] and h.node.expired == 2
    assert h.trigger("start")
    h.sample(X(3), stamp=time.time())           # answered within microseconds
    h.expect(stab(X(3)))
    stamp = time.time()
    h.state(X(4), stamp=stamp)
    assert h.gates["stabilizer"].check(stamp, stamp) == ACCEPTED
    time.sleep(0.05)
    h.answer("stabilizer", stab(X(4)), stamp)   # 50 ms after its state: expired
    h.expect(None)
    assert h.node.expired == 3
    h.sample(X(5), stamp=time.time())
    h.expect(stab(X(5)))


@pytest.mark.parametrize("rogue_first", [True, False])
def test_an_answer_from_another_publisher_never_reaches_the_motor(harness, rogue_first):
    """A value on the stabilizer's topic not tagged with its state (another process's: it cannot know the
    tag) is never forwarded, whichever place in the stream it takes. Where its place is a counted state it
    carries none of the counted states' tags: set aside, then dropped and counted (``unplaced``), and the real
    answer keeps its place (the writer count, not this, faults on a second publisher). Ahead of the states
    (taken for the next state's answer until that state comes): the answer at hand does not carry its state's
    tag, 0 V and a fault."""
    h = harness
    h.sample(X(1))
    h.expect(0.0)
    assert h.trigger("start")
    h.sample(X(2))
    h.expect(stab(X(2)))
    t3 = time.time()
    if rogue_first:                                # in the place of the stabilizer's answer to state 3
        h.state(X(3), t3)
        h.answer("stabilizer", 7.77, t3, tagged=False)
        h.answer("stabilizer", stab(X(3)), t3)
        h.expect(stab(X(3)))
        assert h.node.sup.mode == "balance"
        for k in range(4, 5 + TAG_WINDOW):
            h.sample(X(k))
            h.expect(stab(X(k)))                   # and every later answer in its place
        assert h.node.pairing.unplaced["stabilizer"] == 1   # dropped once no state in TAG_WINDOW carried its tag
    else:                                          # after the real answer: taken as the answer to state 4
        h.sample(X(3), stamp=t3)
        h.expect(stab(X(3)))
        h.answer("stabilizer", 7.77, t3, tagged=False)
        h.sample(X(4))
        h.expect(0.0)
        assert h.node.sup.mode == "fault" and "not tagged with its state" in h.node.sup.reason
    assert 7.77 not in [round(v, 6) for v in h.sent]
