"""The plant's topics: what a plant node publishes and subscribes, simulated or bridged.

One function for both plant nodes, so that the controllers cannot tell
which plant they drive (:mod:`msg_adapters.topics`): ``/sip/joint_states``,
``/sip/applied_voltage`` and ``/diagnostics`` out, ``/sip/voltage`` and
``/sip/disturbance`` in.

Every state published is remembered by the plant's
:class:`~sip_plant.commander.AnswerCheck` (its stamp's answer tag), so that
a command is taken only if it answers one of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from msg_adapters import topics as T
from msg_adapters.joint_state import stamp_to_ns
from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS
from sip_plant.commander import AnswerCheck

__all__ = ["PlantPublishers", "StatePublisher", "plant_topics"]


class StatePublisher:
    """The ``/sip/joint_states`` publisher: each state's stamp given to the :class:`AnswerCheck` as it goes out."""

    def __init__(self, pub: Any, answers: AnswerCheck) -> None:
        self.pub, self.answers = pub, answers

    def publish(self, msg: JointState) -> None:
        self.answers.published(stamp_to_ns(msg.header.stamp))
        self.pub.publish(msg)


@dataclass(frozen=True)
class PlantPublishers:
    """The plant node's publishers."""

    state: Any    #: ``/sip/joint_states`` (sensor_msgs/JointState)
    applied: Any  #: ``/sip/applied_voltage`` (std_msgs/Float64, V)
    diag: Any     #: ``/diagnostics`` (diagnostic_msgs/DiagnosticArray)
    voltage_sub: Any = None  #: the ``/sip/voltage`` subscription (its matched writers: ``get_publisher_count``)


def plant_topics(node: Node, on_voltage: Callable[[Float64], None],
                 on_disturbance: Callable[[Float64], None], answers: AnswerCheck,
                 on_matched: Callable[[int], None] | None = None) -> PlantPublishers:
    """Create the plant's publishers and its two subscriptions on ``node``.

    Parameters
    ----------
    node : rclpy.node.Node
    on_voltage : callable
        Called with each ``/sip/voltage`` message (the motor command, V).
    on_disturbance : callable
        Called with each ``/sip/disturbance`` message (a pulse).
    answers : AnswerCheck
        Given every published state (see the module docstring).
    on_matched : callable, optional
        Called with the number of writers matched with the ``/sip/voltage``
        subscription each time it changes (its ``matched`` event, which comes
        before the first message of a new writer; :mod:`sip_plant.commander`).

    Returns
    -------
    PlantPublishers
    """
    events = None
    if on_matched is not None:
        events = SubscriptionEventCallbacks(matched=lambda info: on_matched(info.current_count))
    sub = node.create_subscription(Float64, T.VOLTAGE, on_voltage, CONTROL_QOS, event_callbacks=events)
    node.create_subscription(Float64, T.DISTURBANCE, on_disturbance, CONTROL_QOS)
    return PlantPublishers(
        state=StatePublisher(node.create_publisher(JointState, T.STATE, CONTROL_QOS), answers),
        applied=node.create_publisher(Float64, T.APPLIED_VOLTAGE, CONTROL_QOS),
        diag=node.create_publisher(DiagnosticArray, T.DIAGNOSTICS, DIAGNOSTICS_QOS),
        voltage_sub=sub,
    )
