"""The shell common to the controller nodes: answer every state with the law's voltage."""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from msg_adapters.joint_state import try_msg_to_state
from msg_adapters.qos import CONTROL_QOS
from msg_adapters.scalar import float_to_msg
from sip_control.nodes.tunable import Tunable

__all__ = ["ControllerNode"]


class ControllerNode(Node):
    """A node that publishes, for every ``/sip/joint_states``, its law's voltage on one topic.

    Subclasses declare their parameters, then call :meth:`serve` with the
    live-tunable law. A broken state message is dropped and counted.
    """

    def serve(self, law: Tunable[Any], topic: str) -> None:
        """Start answering states with ``law.current(X)`` (V) on ``topic``."""
        self.law = law
        self.dropped = 0
        self.answered = 0
        self.pub = self.create_publisher(Float64, topic, CONTROL_QOS)
        self.create_subscription(JointState, "/sip/joint_states", self.on_state, CONTROL_QOS)
        self.get_logger().info(f"{self.get_name()} ready: {law.current!r}")

    def on_state(self, msg: JointState) -> None:
        decoded = try_msg_to_state(msg)
        if decoded is None:
            self.dropped += 1
            return
        self.pub.publish(float_to_msg(self.law.current(decoded[1])))
        self.answered += 1
