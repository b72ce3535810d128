"""The ``supervisor`` node: the only node that commands the plant.

Wires :class:`sip_control.supervisor.Supervisor` to the topics.

Topics and services
-------------------
subscribes ``/sip/joint_states``, ``/sip/swingup/voltage``,
``/sip/stabilizer/voltage``; publishes ``/sip/voltage`` (V, clamped, with its state's tag unless 0 V),
``/sip/mode`` (std_msgs/String, reliable, transient local: a late subscriber
gets the current mode), ``/diagnostics`` (``sip/supervisor``); services
(std_srvs/Trigger) ``/sip/supervisor/start``, ``/sip/supervisor/stop``,
``/sip/supervisor/reset``, ``/sip/supervisor/home`` (drive the cart back to
the centre of the track, e.g. after a soft-limit fault; see ``homing`` in
:mod:`sip_control.supervisor`).

Pairing: which answer belongs to which state
--------------------------------------------
The k-th answer of a controller answers the k-th state counted by the rule
all of them share (:func:`~sip_control.state_gate.counting_gate`,
:class:`~sip_control.state_gate.Pairing`); it must carry that state's tag
(:mod:`msg_adapters.answer`): placed by it, or dropped and counted
(``unplaced``) when it carries no counted state's tag; the active
controller's answer at hand without it is a fault. State k is answered
once the answers k it needs are at hand (``balance``: the stabilizer's;
``swing_up``: the swing-up's and, inside the catch region, the
stabilizer's; else none). In real time a newer state gives up an older one
still waiting (``skipped``), a counted state older than ``state_timeout`` is
dropped (``late``), an answer at hand later than ``answer_deadline`` (> 0)
after its state's stamp is not sent (``expired``); in lockstep every state
is answered, in order. Where the
counts can part: :mod:`sip_control.state_gate`, docs/nodes.md "Pairing".

If the controller(s) awaited do not answer a state within
``controller_timeout`` (wall seconds), the supervisor faults and answers 0 V
(in ``fault`` at once). A timer (wall clock, 100 Hz) also checks for a stale
state (``state_timeout``, on the node's clock, so never in lockstep while the
plant waits). When the plant reports on ``/diagnostics`` that its run is over
(``sip/plant_sim`` or ``sip/plant_bridge``, message ``finished``), the
supervisor goes to ``idle`` instead of faulting on the silence that follows.

Bad states and a second commander
---------------------------------
A JointState that cannot be decoded is dropped and counted (``dropped``);
late, future, duplicate and out-of-order states as above; NaN or inf is a
fault. Another writer of ``/sip/joint_states`` matched with the
supervisor's reader (asked at every state, on the matched event and every
10 ms) or in the graph is a fault before its first state is answered
(``exclusive_states``, read-only, true by default). Another writer of
``/sip/voltage`` (seen by a reader of its own, likewise) is a fault; the
plant holds 0 V while there are two. A second writer on a controller's
topic unpairs that controller (its answers are not tagged).

The recorder
------------
With ``require_recorder`` (read-only; ``sip launch --record`` sets it), a
recorder seen (a node ``recorder`` subscribed to ``/sip/mode``) and gone
stops a running supervisor (0 V, ``idle``): a safe stop, not a teardown.

Diagnostics ``fault_at``, ``zero_at``: wall-clock times (s) of the last fault and of the first 0 V sent in it.

Parameters: the thresholds of :class:`~sip_control.supervisor.SupervisorConfig` (``voltage_limit`` defaults
to ``limits.voltage``, ``soft_limit`` to ``limits.track - 0.05``), live; ``controller_timeout`` (s);
``answer_deadline`` (s, 0 = none, read-only); ``autostart`` (start at the first accepted state, once the
controllers are heard and paired); ``min_subscribers`` (states subscribed once ``/sip/voltage`` has as many
subscriptions: the plant, and the recorder when there is one).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from msg_adapters import topics as T
from msg_adapters.answer import carries, state_tag, tag_answer
from msg_adapters.diagnostics import ERROR, OK, diagnostic_array
from msg_adapters.ros.params import declare_model
from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS, LATCHED_QOS
from msg_adapters.ros.runtime import spin_node
from msg_adapters.scalar import float_to_msg, mode_to_msg
from sip_control.catch import node_catch_region
from sip_control.defaults import TIMEOUT
from sip_control.nodes.controller import decode_counted, subscribe_when_matched
from sip_control.nodes.tunable import LiveNumber, Tunable
from sip_control.state_gate import ACCEPTED, Pairing, counting_gate
from sip_control.supervisor import (
    BALANCE,
    CONFIG_DESCRIPTIONS,
    FAULT,
    MOVING,
    SWING_UP,
    Supervisor,
    SupervisorConfig,
    only_tightened,
)

__all__ = ["SupervisorNode", "main"]

CONTROLLERS = ("swingup", "stabilizer")
#: How long a ``start`` waits for a controller being re-paired (s, wall clock): longer than the participant
#: lease of config/fastdds.xml (3 s), after which a killed controller's writer no longer counts.
START_WAIT = 5.0
#: The plants' diagnostic statuses (simulated, bridge), and their message at the end of a run of set duration.
PLANT_STATUSES = ("sip/plant_sim", "sip/plant_bridge")
PLANT_FINISHED = "finished"


class SupervisorNode(Node):
    """The supervisor; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("supervisor")
        p, limits = declare_model(self)
        defaults = SupervisorConfig(voltage_limit=limits.voltage, soft_limit=limits.track - 0.05, swing_up=False)
        for name, text in CONFIG_DESCRIPTIONS.items():
            self.declare_parameter(name, getattr(defaults, name), ParameterDescriptor(description=text))
        self.controller_timeout = LiveNumber(self, "controller_timeout", TIMEOUT, "fault when the active controller "
                                             "does not answer a state within this (wall s)", only_lower=True)
        self.answer_deadline = self.declare_parameter("answer_deadline", 0.0, ParameterDescriptor(
            description="real time: answer a state only within this after its stamp (s); 0: no deadline",
            read_only=True)).value
        self.autostart = self.declare_parameter("autostart", False, ParameterDescriptor(
            description="start at the first state received", read_only=True)).value
        self.require_recorder = self.declare_parameter("require_recorder", False, ParameterDescriptor(
            description="stop (0 V, idle) when the recorder, once seen, is gone", read_only=True)).value
        self.exclusive_states = self.declare_parameter("exclusive_states", True, ParameterDescriptor(
            description="fault when another node publishes /sip/joint_states", read_only=True)).value
        self.recorder_seen, self._recorder_check = False, 0.0
        self.intruded = False       # another state publisher was seen: the counts may have parted
        self.lockstep = self.get_parameter("use_sim_time").value
        start = SupervisorConfig.from_mapping({n: self.get_parameter(n).value for n in CONFIG_DESCRIPTIONS})
        self.cfg = Tunable(self, tuple(CONFIG_DESCRIPTIONS),
                           lambda v: only_tightened(SupervisorConfig.from_mapping(v), start))
        self.sup = Supervisor(self.cfg.current, node_catch_region(p, limits, defaults, self.get_logger()))
        self.gate = counting_gate()   # the controllers' counting rule (sip_control.state_gate)
        self.late = 0
        self.pairing = Pairing(CONTROLLERS, tagged=True)

        self.n_states = 0           # states accepted
        self.queue: list[tuple[int, np.ndarray, float, int]] = []  # (number, state, stamp, tag) to answer
        self.started = False        # autostart done
        self.start_deadline: float | None = None  # a start waits for a controller's re-pairing until then
        self.unanswered_since: float | None = None  # monotonic time of the first state not answered since
        self.expired = 0            # answers at hand only after the deadline (real time): not published
        self.answered = 0
        self.dropped = 0            # undecodable
        self.skipped = 0            # accepted, but a newer state came before the answer (real time)
        self.last_mode = None
        self.safe_at: dict[str, float] = {}  # fault_at, zero_at: wall-clock times of the last safe state
        self.controller_gids: dict[str, frozenset[bytes] | None] = dict.fromkeys(CONTROLLERS, None)

        self.pub_u = self.create_publisher(Float64, T.VOLTAGE, CONTROL_QOS)
        self.pub_mode = self.create_publisher(String, T.MODE, LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)
        self.sub_ctl = {c: self.create_subscription(Float64, f"/sip/{c}/voltage",
                                                    lambda m, c=c: self.on_voltage(c, m), CONTROL_QOS)
                        for c in CONTROLLERS}
        self.ops = {"start": self.start, "stop": self.stop, "reset": self.reset, "home": self.sup.home}
        for name, op in self.ops.items():
            self.create_service(Trigger, f"/sip/supervisor/{name}", lambda req, res, op=op: self.on_trigger(op, res))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.01, self.watch, clock=steady)
        self.create_timer(1.0, self.publish_diagnostics, clock=steady)
        self.publish_mode()
        # the states only once /sip/voltage reaches the plant (and the recorder): see ControllerNode
        self.sub_cmd = self.sub_state = None
        subscribe_when_matched(self, self.pub_u, self.subscribe,
                               f"supervisor ready ({'lockstep' if self.lockstep else 'real time'})")

    def subscribe(self) -> None:
        """Once /sip/voltage reaches the plant: the states, and /sip/voltage itself (its writers: known to the
        DDS layer at once, ahead of the graph; its messages are not used). Answers received before this answer
        states never counted here (a supervisor restarted in a running loop): their controllers are re-based
        on the first states (:meth:`Pairing.lose`; a start waits for it). At a launch there are none."""
        for c in [c for c in CONTROLLERS if self.pairing.received[c]] if not self.lockstep else []:
            self.pairing.lose(c)
        state_events = SubscriptionEventCallbacks(matched=lambda info: self.check_state_writers(info.current_count))
        self.sub_state = self.create_subscription(JointState, T.STATE, self.on_state, CONTROL_QOS,
                                                  event_callbacks=state_events)
        events = SubscriptionEventCallbacks(matched=lambda info: self.check_commanders(info.current_count))
        self.sub_cmd = self.create_subscription(Float64, T.VOLTAGE, lambda _m: None, CONTROL_QOS,
                                                event_callbacks=events)

    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_state(self, msg: JointState) -> None:
        # the writers matched now, asked of the reader for this very message: a second one is another
        # process publishing states (a fault; the message is still counted, as the controllers count it)
        if self.exclusive_states and self.sub_state is not None and self.sub_state.get_publisher_count() > 1:
            self.check_state_writers()
        decoded = decode_counted(msg)
        if decoded is None:   # not counted by the controllers either
            self.dropped += 1
            return
        stamp, X = decoded
        now = self.now()
        if self.gate.check(stamp, now) != ACCEPTED:
            return            # not counted by the controllers either: not answered by them
        k = self.pairing.on_state(tag := state_tag(msg))
        if not self.lockstep and now - stamp > self.sup.config.state_timeout:
            self.late += 1    # counted and answered by the controllers: those answers are discarded
            return
        self.n_states += 1
        if self.unanswered_since is None:
            self.unanswered_since = time.monotonic()
        if not self.lockstep:
            # real time: a command must answer the state it follows, so an older state still waiting
            # for its answer is given up (the plant holds the previous command)
            for old, *_ in self.queue:
                self.pairing.release(old)
                self.skipped += 1
            self.queue.clear()
        self.pairing.want(k)
        if self.start_deadline is not None:
            self.deferred_start()
        self.queue.append((k, X, stamp, tag))
        if len(self.queue) == 1:
            self.begin()
        self.try_answer()

    def begin(self) -> None:
        """The first state of the queue goes to the core (faults, release, autostart)."""
        X = self.queue[0][1]
        self.sup.config = self.cfg.current
        self.sup.observe(self.now(), X)
        if self.autostart and not self.started:
            self.started = True
            ok, text = self.start()
            self.get_logger().info(f"autostart: {text}")
            self.publish_mode()

    def deadline(self) -> float | None:
        """Real time: how long after its stamp a state may still be answered (s); None: no limit."""
        return self.answer_deadline if self.answer_deadline > 0 and not self.lockstep else None

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """The plant (simulated or bridge) reports the end of its run: stop (idle) rather than fault on silence."""
        for s in msg.status:
            if s.name in PLANT_STATUSES and s.message == PLANT_FINISHED and self.sup.mode != FAULT:
                ok, text = self.sup.stop()
                if ok and text == "stopped":
                    self.get_logger().info("the plant finished its run: idle")
                    self.publish_mode()

    def on_voltage(self, name: str, msg: Float64) -> None:
        # a second writer matched (another process on the topic) makes the count meaningless
        n = self.sub_ctl[name].get_publisher_count()
        if n > 1:
            self.lose(name, f"{n} publishers on its topic")
            if name == self.sup.active and self.sup.mode != FAULT:
                self.sup.fault(f"{n} publishers on /sip/{name}/voltage: its answers cannot be trusted")
                self.publish_mode()
            return
        # NaN or inf passes on: the core faults on it
        if self.pairing.on_answer(name, float(msg.data)) is not None and self.queue:
            self.try_answer()

    def needed(self, X: np.ndarray) -> tuple[str, ...]:
        """The controllers whose answers to the state ``X`` must be at hand before answering it."""
        if self.lockstep:
            # every running controller: the loop goes at the pace of the slowest, so none falls
            # behind while it is inactive
            return () if self.sup.mode == FAULT else self.expected()
        if self.sup.mode == BALANCE:
            return ("stabilizer",)
        if self.sup.mode == SWING_UP:
            # inside the catch region the stabilizer's answer decides the catch and is the command after it
            return ("swingup", "stabilizer") if self.sup.in_catch_region(X) else ("swingup",)
        return ()

    def try_answer(self) -> None:
        while self.queue:
            k, X, stamp, _ = self.queue[0]
            if any(self.pairing.answer(c, k) is None for c in self.needed(X)):
                return
            limit = self.deadline()
            if limit is not None and self.now() - stamp > limit:
                # the plant has (or is about to have) the next state: a command now would be applied to it
                self.queue.pop(0)
                self.pairing.release(k)
                self.expired += 1
                continue
            self.answer()

    def expected(self) -> tuple[str, ...]:
        """The controllers that answer every state (the swing-up only when configured)."""
        return CONTROLLERS if self.sup.config.swing_up else ("stabilizer",)

    def answer(self) -> None:
        """Answer the first state of the queue with the controllers' answers to it (None: not at hand)."""
        k, X, _, tag = self.queue.pop(0)
        self.unanswered_since = time.monotonic() if self.queue else None
        got = {c: self.pairing.answer(c, k) for c in CONTROLLERS}
        for c in [c for c, v in got.items() if v is not None and not carries(v, tag)]:
            got[c] = None   # not tagged with this state (msg_adapters.answer): another process's, or out of step
            self.lose(c, "an answer not tagged with its state", fault=True)
        u, mode, _ = self.sup.command(got["swingup"], got["stabilizer"])
        if np.all(np.isfinite(X)):
            for c, v in got.items():
                if v is not None and not math.isfinite(v):
                    # a controller answers a finite state with NaN or inf only when broken, or when the
                    # answer is another publisher's: its count can no longer be trusted (re-based)
                    self.lose(c, f"answered a finite state with {v}")
        self.pairing.release(k)
        self.pub_u.publish(float_to_msg(tag_answer(u, tag, self.sup.config.voltage_limit) if u else u))  # tagged
        self.answered += 1
        if mode != self.last_mode:
            self.publish_mode()
        if mode == FAULT and u == 0.0 and "zero_at" not in self.safe_at:
            self.safe_at["zero_at"] = time.time()
            self.publish_diagnostics()
        if self.queue:
            self.begin()

    def matched_writers(self, sub, topic: str, matched: int = 0) -> int:
        """The writers of ``topic``: the most of those matched with our reader ``sub`` (known to the DDS layer
        at once), ``matched`` (from its matched event) and those in the graph (which lags)."""
        if sub is not None:
            matched = max(matched, sub.get_publisher_count())
        return max(matched, self.count_publishers(topic))

    def check_commanders(self, matched: int = 0) -> None:
        """More than one writer of /sip/voltage (matched, or in the graph): another node commands the plant."""
        n = self.matched_writers(self.sub_cmd, T.VOLTAGE, matched)
        if n > 1 and self.sup.mode != FAULT:
            self.sup.fault(f"{n} publishers on /sip/voltage: another node commands the plant")
            self.publish_mode()

    def check_state_writers(self, matched: int = 0) -> None:
        """More than one writer of /sip/joint_states (matched, or in the graph): another node publishes states."""
        if not self.exclusive_states:
            return
        n = self.matched_writers(self.sub_state, T.STATE, matched)
        if n > 1:
            self.intruded = True
            if self.sup.mode != FAULT:
                self.sup.fault(f"{n} publishers on {T.STATE}: another node publishes states")
                self.publish_mode()

    def watch(self) -> None:
        self.check_commanders()
        self.check_state_writers()
        self.watch_controllers()
        if self.require_recorder:
            self.watch_recorder()
        since = self.unanswered_since
        if since is not None and time.monotonic() - since > self.controller_timeout.value:
            if self.queue:
                k, X, *_ = self.queue[0]
                late = [c for c in self.needed(X) if self.pairing.answer(c, k) is None]
                self.sup.fault(f"no command from {', '.join(late)} within {self.controller_timeout.value} s")
                for c in late:
                    # too slow, dead, or its count is offset (it missed states): re-based before use
                    self.lose(c, f"no answer within {self.controller_timeout.value} s")
                self.answer()
                self.try_answer()
            else:
                self.sup.fault(f"no answer in time (within the deadline after its state) for "
                               f"{self.controller_timeout.value} s")
                self.unanswered_since = None
            self.publish_mode()
        if self.sup.check_stale(self.now()):
            self.publish_mode()

    def watch_recorder(self) -> None:
        """A recorder seen (subscribed to /sip/mode) and gone: a running supervisor stops (0 V, idle)."""
        now = time.monotonic()
        if now < self._recorder_check:
            return
        self._recorder_check = now + 0.2
        if any(i.node_name == "recorder" for i in self.get_subscriptions_info_by_topic(T.MODE)):
            self.recorder_seen = True
        elif self.recorder_seen:
            self.recorder_seen = False
            if self.sup.mode in MOVING:
                self.sup.stop()
                self.get_logger().error("the recorder is gone: the run is no longer recorded; stopped (0 V)")
                self.publish_mode()

    def watch_controllers(self) -> None:
        """A controller's publisher changed (it was restarted): its count no longer matches; re-base it."""
        for c in CONTROLLERS:
            gids = frozenset(bytes(i.endpoint_gid) for i in self.get_publishers_info_by_topic(f"/sip/{c}/voltage"))
            before = self.controller_gids[c]
            self.controller_gids[c] = gids
            if gids - (before or frozenset()) and self.pairing.received[c]:   # a count that may now be offset
                self.lose(c, "a new publisher on its topic")
            if self.pairing.lost[c] and c == self.sup.active:
                self.sup.fault(f"{c} restarted or out of step: its answers cannot be paired with the states")
                self.publish_mode()

    def lose(self, c: str, why: str, fault: bool = False) -> None:
        """Stop using the answers of ``c`` until re-based (:meth:`Pairing.lose`); ``fault``: a fault if active."""
        if not self.pairing.lost[c]:
            self.get_logger().warning(f"{c}: {why}: its answers are not used until they are re-paired")
        self.pairing.lose(c)
        if fault and c == self.sup.active and self.sup.mode != FAULT:
            self.sup.fault(f"/sip/{c}/voltage: {why}: another publisher, or out of step; not applied")
            self.publish_mode()

    def start(self) -> tuple[bool, str]:
        """``start``; while a controller it may hand to is not paired (:meth:`unpaired`), deferred until the first
        state after it is, within ``START_WAIT`` s (the core may still refuse it then: logged, the mode stays)."""
        lost = self.unpaired()
        if not lost or self.sup.mode in (SWING_UP, BALANCE, FAULT):
            return self.sup.start()
        if self.sup.X is None:
            return self.sup.start()   # the core's own refusal
        self.start_deadline = time.monotonic() + START_WAIT
        return True, f"start once {', '.join(lost)} is paired with the states again (within {START_WAIT} s)"

    def unpaired(self) -> list[str]:
        """The expected controllers not paired, not heard yet, or whose answers lag the states (a restart)."""
        return [c for c in self.expected() if self.pairing.lost[c] or not self.pairing.current(c)
                or self.sub_ctl[c].get_publisher_count() < 1]

    def deferred_start(self) -> None:
        if time.monotonic() > self.start_deadline:
            self.start_deadline = None
            self.get_logger().warning("deferred start dropped: a controller was not paired again in time")
        elif not self.unpaired():
            self.start_deadline = None
            ok, text = self.sup.start()
            self.get_logger().info(f"deferred start: {text}")
            self.publish_mode()

    def stop(self) -> tuple[bool, str]:
        """``stop`` (a deferred start is cancelled too)."""
        self.start_deadline = None
        return self.sup.stop()

    def reset(self) -> tuple[bool, str]:
        """``reset``: the core back to idle, a deferred start cancelled.

        The last counted stamp stays (at most ``FUTURE_TOLERANCE`` ahead of the clock; forgetting it here and
        not in the controllers would part the counts). After another state publisher was seen, every
        controller is re-based (:meth:`~sip_control.state_gate.Pairing.lose`: a rogue state may have been
        counted by one node and not another): the next ``start`` waits for their next tagged answers.
        """
        self.start_deadline = None
        ok, text = self.sup.reset()
        if ok and self.intruded:
            self.intruded = False
            for c in CONTROLLERS:
                self.pairing.lose(c)   # re-based over the next states, silently: a start waits for it
        return ok, text

    def on_trigger(self, op, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = op()
        self.get_logger().info(f"{op.__name__}: {response.message}")
        self.publish_mode()
        if self.queue:
            self.try_answer()
        return response

    def publish_mode(self) -> None:
        if self.sup.mode == FAULT and self.last_mode != FAULT:
            self.safe_at = {"fault_at": time.time()}
        self.last_mode = self.sup.mode
        self.pub_mode.publish(mode_to_msg(self.sup.mode))
        if self.sup.mode == FAULT:
            self.get_logger().error(f"fault: {self.sup.reason}")
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        values = {"mode": self.sup.mode, "reason": self.sup.reason, "states": self.n_states,
                  "answered": self.answered, "dropped": self.dropped, "skipped": self.skipped,
                  "expired": self.expired,
                  **self.gate.counts, "late": self.late,
                  "faults": sum(1 for t in self.sup.transitions if t[2] == FAULT),
                  **{k: f"{v:.6f}" for k, v in self.safe_at.items()}}
        values.update({f"{c}_commands": n for c, n in self.pairing.received.items()})
        values.update({f"{c}_resyncs": n for c, n in self.pairing.resyncs.items()})
        values.update({f"{c}_discarded": n for c, n in self.pairing.discarded.items()})
        values.update({f"{c}_unplaced": n for c, n in self.pairing.unplaced.items()})  # of no state counted here
        level = ERROR if self.sup.mode == FAULT else OK
        t = self.now()
        self.pub_diag.publish(diagnostic_array(t if math.isfinite(t) else 0.0, "sip/supervisor", level,
                                               f"{self.sup.mode}: {self.sup.reason}", values))


def main(args: list[str] | None = None) -> None:
    """Run the supervisor until Ctrl-C or shutdown."""
    sys.exit(spin_node(SupervisorNode, args))


if __name__ == "__main__":
    main()
