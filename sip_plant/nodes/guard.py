"""The ROS side of the plant's safety policies, shared by ``plant_sim`` and ``plant_bridge``.

The policies are pure (:mod:`sip_plant.envelope`, :mod:`sip_plant.startgate`,
:mod:`sip_plant.commander`); this module declares their parameters read-only
and reads the graph for them. See ``docs/safety.md``.
"""

from __future__ import annotations

from dataclasses import fields

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from sip_plant.envelope import TIMEOUT, Envelope
from sip_plant.params import EnvelopeParams, Limits, config_path, envelope_from_mapping, load_config
from sip_plant.startgate import Endpoint, Graph, StartGate

__all__ = ["declare_safety", "endpoints", "graph_snapshot"]


def _envelope_params(node: Node) -> EnvelopeParams:
    values = {}
    for f in fields(EnvelopeParams):
        name = f"envelope.{f.name}"
        desc = ParameterDescriptor(description=f"{name}: the plant's safety envelope (config/sip.yaml), "
                                               "read-only at run time", read_only=True)
        node.declare_parameter(name, Parameter.Type.DOUBLE, desc)
        try:
            values[f.name] = node.get_parameter(name).value
        except ParameterUninitializedException:
            pass
    if not values:
        values = load_config(config_path()).get("envelope") or {}
        node.get_logger().info("no envelope.* parameters given: read them from the config file")
    return envelope_from_mapping(values, strict=True)


def declare_safety(node: Node, limits: Limits, start_subscribers: int, start_topics: dict[str, int],
                   timeout: float | None = None) -> tuple[Envelope, StartGate, str]:
    """Declare the envelope's parameters (all read-only) and ``commander``, ``exclusive_states`` (set on the
    node as an attribute, for :class:`~sip_plant.nodes.plant_guard.CommanderWatch`), ``start_nodes``.

    ``timeout``: None declares ``command_timeout`` (read-only, default :data:`~sip_plant.envelope.TIMEOUT`,
    plant_sim's watchdog); a value is the watchdog time of a device that
    enforces it itself (plant_bridge: the board's ``watchdog_ms``), and no
    parameter is declared for it.

    Returns
    -------
    Envelope, StartGate, str
        The envelope, the start gate and the commander's node name.

    Raises
    ------
    sip_plant.params.ParameterError
        An envelope value missing, non-physical, or outside ``limits``.
    """
    d = ParameterDescriptor
    env = _envelope_params(node)
    env.check_against(limits)
    if timeout is None:
        timeout = node.declare_parameter("command_timeout", TIMEOUT, d(
            description="watchdog: 0 V, latched, when no command came for this long (wall s); read-only",
            read_only=True, floating_point_range=[FloatingPointRange(from_value=0.001, to_value=60.0)])).value
    commander = node.declare_parameter("commander", "", d(
        description="the only node whose commands on /sip/voltage are applied; empty: the one publisher "
                    "of /sip/voltage when the plant starts", read_only=True)).value
    node.exclusive_states = node.declare_parameter("exclusive_states", True, d(
        description="hold 0 V while another node publishes /sip/joint_states (states that would steer the "
                    "controllers); read-only", read_only=True)).value
    nodes = node.declare_parameter("start_nodes", [""], d(
        description="nodes (by name) to wait for before the first state; empty: from start_topics",
        read_only=True)).value
    envelope = Envelope(limits.voltage, env.soft_limit, env.brake_voltage, timeout, env.max_command_age,
                        env.max_command)
    gate = StartGate(start_subscribers, start_topics, commander, [n for n in nodes if n])
    return envelope, gate, commander


def endpoints(infos) -> list[Endpoint]:
    """``TopicEndpointInfo`` list -> :class:`Endpoint` list."""
    return [Endpoint(i.node_name, i.node_namespace, tuple(i.endpoint_gid)) for i in infos]


def graph_snapshot(node: Node, topics) -> Graph:
    """The publishers and subscriptions of ``topics`` as the node's graph cache shows them."""
    g = Graph()
    for t in topics:
        g.publishers[t] = endpoints(node.get_publishers_info_by_topic(t))
        g.subscribers[t] = endpoints(node.get_subscriptions_info_by_topic(t))
    return g
