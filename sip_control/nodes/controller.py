"""The shell common to the controller nodes: answer every state with the law's voltage."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from msg_adapters import topics as T
from msg_adapters.answer import state_tag, tag_answer
from msg_adapters.joint_state import try_msg_to_state
from msg_adapters.ros.qos import CONTROL_QOS
from msg_adapters.scalar import float_to_msg
from sip_control.nodes.tunable import Tunable
from sip_control.state_gate import ACCEPTED, counting_gate

__all__ = ["ControllerNode", "decode_counted", "subscribe_when_matched"]


def decode_counted(msg: JointState) -> tuple[float, np.ndarray] | None:
    """``(stamp, X)`` of a state that decodes structurally, None for one that does not.

    The first half of the counting rule that the controllers and the
    supervisor apply alike (:mod:`sip_control.state_gate`): joint names and
    array lengths right; NaN and inf pass (the controllers answer them with
    NaN, the supervisor faults on them). The second half is
    :func:`sip_control.state_gate.counting_gate` on the stamp.
    """
    return try_msg_to_state(msg, allow_nonfinite=True)


def subscribe_when_matched(node: Node, pub: Any, subscribe: Callable[[], Any], ready: str) -> None:
    """Log ``ready``; call ``subscribe()`` once ``pub`` is matched with ``min_subscribers`` subscriptions.

    Declares the parameter ``min_subscribers`` (default 1). Checked every
    20 ms on the steady clock (in lockstep the ROS clock stands still until
    the plant starts).
    """
    n = node.declare_parameter("min_subscribers", 1, ParameterDescriptor(
        description="subscribe to the states once this many subscriptions match this node's command "
                    "publisher (supervisor, recorder)", read_only=True)).value

    def check() -> None:
        if pub.get_subscription_count() >= n:
            timer.cancel()
            subscribe()
            node.get_logger().info(f"states subscribed: {pub.topic_name} matched with "
                                   f"{pub.get_subscription_count()} subscription(s)")

    node.get_logger().info(ready)
    timer = node.create_timer(0.02, check, clock=Clock(clock_type=ClockType.STEADY_TIME))


class ControllerNode(Node):
    """A node that publishes, for every ``/sip/joint_states``, its law's voltage on one topic.

    Subclasses declare their parameters, then call :meth:`serve` with the
    live-tunable law. Every state that counts (:func:`decode_counted`, then
    :func:`sip_control.state_gate.counting_gate`: stamp strictly after the
    last counted one and not beyond ``FUTURE_TOLERANCE`` ahead of the clock)
    is answered exactly once, in order: the supervisor counts by the same
    rule, pairs its k-th answer with the k-th counted state, and applies its
    own further checks only then. A state with NaN or inf is answered with
    NaN; any other state is dropped, counted, and not answered.

    The node subscribes to the states only once its own publisher is matched
    with ``min_subscribers`` subscriptions (the supervisor, and the recorder
    when there is one; :func:`subscribe_when_matched`): the plant starts when
    it sees the controllers' subscriptions, and by then their answers reach
    the supervisor. Without it the first answer of a run was now and then
    lost (the supervisor's reader not yet matched), which stalls lockstep.

    Each answer carries a tag of its state's stamp in its lowest bits
    (:mod:`msg_adapters.answer`): the supervisor forwards only an answer
    tagged with the state it pairs it with.
    """

    def serve(self, law: Tunable[Any], topic: str) -> None:
        """Start answering states with ``law.current(X)`` (V) on ``topic``."""
        self.law = law
        self.dropped = 0
        self.answered = 0
        self.gate = counting_gate()
        self.pub = self.create_publisher(Float64, topic, CONTROL_QOS)
        subscribe_when_matched(self, self.pub, lambda: self.create_subscription(
            JointState, T.STATE, self.on_state, CONTROL_QOS),
            f"{self.get_name()} ready: {law.current!r}")

    def on_state(self, msg: JointState) -> None:
        decoded = decode_counted(msg)
        if decoded is None:
            self.dropped += 1
            return
        stamp, X = decoded
        if self.gate.check(stamp, self.get_clock().now().nanoseconds * 1e-9) != ACCEPTED:
            self.dropped += 1   # the supervisor does not count it either
            return
        u = self.law.current(X) if np.all(np.isfinite(X)) else math.nan
        self.pub.publish(float_to_msg(tag_answer(u, state_tag(msg))))   # the answer says which state
        self.answered += 1
