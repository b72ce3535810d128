"""The ``foxglove_bridge`` node: the running graph live in Foxglove, over its WebSocket protocol.

Starts a Foxglove WebSocket server (``foxglove-sdk``, subprotocol
``foxglove.websocket.v1``) and relays every ``/sip/*`` topic of
:data:`msg_adapters.topics.TOPICS` and ``/diagnostics`` as a channel of the
same name, JSON-encoded with the JSON schemas of
:mod:`msg_adapters.foxglove_json` (``/sip/joint_states`` as ``{stamp, x,
alpha, xdot, alphadot, force}``, the voltages and ``/sip/mode`` as
``{data}``). Messages are taken serialized and decoded only while a client is
subscribed to their channel; the log time of each is its receive time (ns,
system clock). The control topics are subscribed best effort
(``msg_adapters.ros.qos.WATCH_QOS``): a viewer that falls behind loses
samples of its own and never makes the loop's writers resend. The last
``/sip/mode`` is sent again when a client subscribes (the mode is latched in
ROS too).

Parameters (Foxglove's Parameters panel): the parameters of the nodes of
``parameter_nodes`` that are running, named ``/node.name``, read and set
through the nodes' own parameter services (what ``ros2 param`` calls). A
change the node refuses is reported to the client as an error status with
the node's reason, and the client gets the value the node kept. Changes
made elsewhere reach subscribed clients through ``/parameter_events``.

Services: the supervisor's ``/sip/supervisor/{start,stop,reset,home}``
(``std_srvs/srv/Trigger``, JSON request ``{}``, response ``{success,
message}``).

ROS parameters of the node (read-only):

- ``port`` (int, default 8765; 0 picks a free one, logged) and ``host``
  (default ``127.0.0.1``: this machine only);
- ``max_rate`` (double, Hz, default 100): at most this many messages per
  second per control topic (the states and voltages come at 500 Hz); 0 = all;
- ``parameter_nodes`` (string[]): the nodes whose parameters are shown;
- ``timeout`` (double, s, default 5): for a node's parameter or Trigger service to answer.

The node talks to the other nodes' services through a hidden node of its
own context (:class:`msg_adapters.ros.client.GraphClient`), used by the
server's threads one at a time, so that the node's own executor only relays
topics.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import foxglove
from foxglove import Channel, Parameter, ParameterType, Schema, StatusLevel
from foxglove.websocket import Capability, ServerListener
from rcl_interfaces.msg import ParameterDescriptor, ParameterEvent
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from msg_adapters import foxglove_json as FJ
from msg_adapters import topics as T
from msg_adapters.ros.client import GraphClient, NoAnswer, NotFound, python_value
from msg_adapters.ros.qos import DIAGNOSTICS_QOS, LATCHED_QOS, WATCH_QOS
from msg_adapters.ros.runtime import spin_node
from sip_control.nodes.recorder import message_class

__all__ = ["FoxgloveBridgeNode", "RELAYED", "main"]

#: The topics relayed: every topic of the contract but /clock.
RELAYED = tuple(n for n in T.TOPICS if n != T.CLOCK)
PARAMETER_NODES = ["stabilizer", "swingup", "supervisor", "plant_sim", "plant_bridge", "recorder"]
TRIGGERS = ("start", "stop", "reset", "home")
_QOS = {"control": WATCH_QOS, "latched": LATCHED_QOS, "diagnostics": DIAGNOSTICS_QOS}
_HINTS = {"float64": ParameterType.Float64, "float64_array": ParameterType.Float64Array,
          "byte_array": ParameterType.ByteArray}


def _parameter(full: str, kind: str, value: Any) -> Parameter:
    v, hint = FJ.foxglove_value(kind, value)
    return Parameter(full, value=v, type=_HINTS.get(hint)) if v is not None else Parameter(full)


class _Remote:
    """The other nodes' parameter and Trigger services, through a hidden node, one caller at a time."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.lock = threading.Lock()
        self.gc = GraphClient("foxglove")
        self.clients: dict[str, AsyncParameterClient] = {}

    def close(self) -> None:
        with self.lock:
            self.gc.close()

    def _wait(self, future: Any, what: str) -> Any:
        if not self.gc.spin_until(future.done, self.timeout):
            raise NoAnswer(f"{what} did not answer within {self.timeout:g} s")
        return future.result()

    def _client(self, node: str) -> AsyncParameterClient:
        pc = self.clients.get(node)
        if pc is None:
            pc = self.clients[node] = AsyncParameterClient(self.gc.node, node)
        if not self.gc.spin_until(pc.services_are_ready, self.timeout):
            raise NotFound(f"node /{node} has no parameter services (waited {self.timeout:g} s)")
        return pc

    def running(self, nodes: list[str]) -> list[str]:
        with self.lock:
            self.gc.spin_for(0.05)
            present = set(self.gc.node_names(hidden=True))
            return [n for n in nodes if f"/{n}" in present]

    def list(self, node: str) -> list[str]:
        with self.lock:
            return sorted(self._wait(self._client(node).list_parameters([]), f"/{node}").result.names)

    def get(self, node: str, names: list[str]) -> list[tuple[str, Any]]:
        """``(kind, value)`` of each name; ``("not set", None)`` for one the node cannot give."""
        with self.lock:
            values = self._wait(self._client(node).get_parameters(names), f"/{node}").values
            if len(values) == len(names):
                return [python_value(v) for v in values]
        # rclpy answers nothing at all when one name has no value (a parameter declared with a type only)
        out = []
        for name in names:
            got = self.get(node, [name]) if len(names) > 1 else []
            out.append(got[0] if got else ("not set", None))
        return out

    def set(self, node: str, name: str, kind: str, value: Any) -> tuple[bool, str]:
        from rcl_interfaces.msg import Parameter as ParameterMsg

        from msg_adapters.ros.client import parameter_value

        with self.lock:
            msg = ParameterMsg(name=name, value=parameter_value(kind, value))
            r = self._wait(self._client(node).set_parameters([msg]), f"/{node}").results[0]
            return r.successful, r.reason

    def trigger(self, service: str) -> Trigger.Response:
        with self.lock:
            return self.gc.call(Trigger, service, Trigger.Request(), self.timeout)


class _Listener(ServerListener):
    """The server's callbacks (on its threads): parameters and subscriptions."""

    def __init__(self, bridge: FoxgloveBridgeNode) -> None:
        self.bridge = bridge

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.bridge.resend_latched(channel.topic)

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list:
        return self.bridge.get_parameters(param_names)

    def on_set_parameters(self, client: Any, parameters: list, request_id: str | None = None) -> list:
        return self.bridge.set_parameters(parameters)


class FoxgloveBridgeNode(Node):
    """The Foxglove server and the relay of the graph's topics (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("foxglove_bridge")

        def param(name: str, default: Any, what: str) -> Any:
            return self.declare_parameter(name, default, ParameterDescriptor(description=what, read_only=True)).value

        port = int(param("port", 8765, "the WebSocket server's port (0: a free one)"))
        host = str(param("host", "127.0.0.1", "the address to listen on (0.0.0.0: every interface)"))
        max_rate = float(param("max_rate", 100.0, "at most this many messages per second per control topic; 0 = all"))
        self.parameter_nodes = list(param("parameter_nodes", PARAMETER_NODES, "the nodes whose parameters are shown"))
        timeout = float(param("timeout", 5.0, "how long a node's parameter or Trigger service may take (s)"))
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be in 0..65535, got {port}")
        if not max_rate >= 0:
            raise ValueError(f"max_rate must be >= 0 Hz, got {max_rate}")
        self.period = 1.0 / max_rate if max_rate > 0 else 0.0
        self.remote = _Remote(timeout)
        self.channels: dict[str, Channel] = {}
        self.last: dict[str, dict] = {}
        self.sent: dict[str, float] = {}
        self.relayed = 0
        for name in RELAYED:
            topic = T.TOPICS[name]
            self.channels[name] = Channel(name, schema=FJ.SCHEMAS[topic.type])
            self.create_subscription(message_class(topic.type), name,
                                     lambda data, n=name: self.on_message(n, data), _QOS[topic.qos], raw=True)
        self.create_subscription(ParameterEvent, T.PARAMETER_EVENTS, self.on_parameter_event, 100)
        services = [self._service(op) for op in TRIGGERS]
        try:
            self.server = foxglove.start_server(
                name="sip_control", host=host, port=port, server_listener=_Listener(self),
                capabilities=[Capability.Parameters, Capability.Services], supported_encodings=["json"],
                services=services)
        except Exception as e:  # the port taken, an address not of this machine
            self.remote.close()
            raise ValueError(f"foxglove server on {host}:{port}: {e}") from None
        self.get_logger().info(f"foxglove server on ws://{host}:{self.server.port} ({len(self.channels)} channels)")

    # -- topics ---------------------------------------------------------------------------------

    def on_message(self, name: str, data: bytes) -> None:
        topic = T.TOPICS[name]
        channel = self.channels[name]
        latched = topic.qos == "latched"
        if not latched and not channel.has_sinks():
            return
        now = time.time()
        if self.period and topic.qos == "control" and now - self.sent.get(name, -1e9) < self.period:
            return
        try:
            obj = FJ.to_json(topic.type, deserialize_message(data, message_class(topic.type)))
        except ValueError:  # a JointState without the project's layout: not relayed
            return
        self.sent[name] = now
        if latched:
            self.last[name] = obj
        channel.log(obj, log_time=time.time_ns())
        self.relayed += 1

    def resend_latched(self, name: str) -> None:
        obj = self.last.get(name)
        if obj is not None:
            self.channels[name].log(obj, log_time=time.time_ns())

    # -- parameters -----------------------------------------------------------------------------

    def get_parameters(self, full_names: list[str]) -> list[Parameter]:
        """The parameters named (all of the running nodes of ``parameter_nodes`` for none)."""
        wanted: dict[str, list[str]] = {}
        if full_names:
            for full in full_names:
                try:
                    node, name = FJ.split_parameter_name(full)
                except ValueError:
                    continue
                if node in self.parameter_nodes:
                    wanted.setdefault(node, []).append(name)
        out = []
        for node in (list(wanted) if full_names else self.remote.running(self.parameter_nodes)):
            try:
                names = wanted.get(node) or [n for n in self.remote.list(node) if not n.startswith("qos_overrides.")]
                for name, (kind, value) in zip(names, self.remote.get(node, names), strict=True):
                    if kind != "not set":
                        out.append(_parameter(FJ.parameter_name(node, name), kind, value))
            except (NotFound, NoAnswer) as e:
                self.status(str(e), StatusLevel.Warning)
        return out

    def set_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Set each on its node; the values the nodes hold afterwards (a refusal as an error status)."""
        out = []
        for p in parameters:
            try:
                node, name = FJ.split_parameter_name(p.name)
                if node not in self.parameter_nodes:
                    raise ValueError(f"{p.name}: not a parameter of {', '.join(self.parameter_nodes)}")
                [(kind, _)] = self.remote.get(node, [name])
                if kind == "not set":
                    raise ValueError(f"{p.name}: no such parameter")
                ok, reason = self.remote.set(node, name, kind, FJ.ros_value(kind, p.get_value()))
                if not ok:
                    self.status(f"{p.name} = {p.get_value()!r} refused by /{node}: {reason}", StatusLevel.Error,
                                f"set {p.name}")
                [(kind, value)] = self.remote.get(node, [name])
                out.append(_parameter(p.name, kind, value))
                if ok:
                    self.get_logger().info(f"{p.name} set to {value!r}")
            except (ValueError, NotFound, NoAnswer) as e:
                self.status(f"{p.name}: {e}", StatusLevel.Error, f"set {p.name}")
        return out

    def on_parameter_event(self, msg: ParameterEvent) -> None:
        node = msg.node.lstrip("/")
        if node not in self.parameter_nodes or not hasattr(self, "server"):
            return
        params = [_parameter(FJ.parameter_name(node, p.name), *python_value(p.value))
                  for p in (*msg.new_parameters, *msg.changed_parameters)]
        if params:
            self.server.publish_parameter_values(params)

    # -- services -------------------------------------------------------------------------------

    def _service(self, op: str) -> foxglove.Service:
        def schema(obj: dict) -> foxglove.MessageSchema:
            return foxglove.MessageSchema(encoding="json", schema=Schema(
                name=obj["title"], encoding="jsonschema", data=json.dumps(obj).encode()))

        name = f"/sip/supervisor/{op}"

        def handler(request: Any) -> bytes:
            try:
                r = self.remote.trigger(name)
            except (NotFound, NoAnswer) as e:
                raise RuntimeError(str(e)) from None
            return json.dumps({"success": bool(r.success), "message": r.message}).encode()

        return foxglove.Service(name, handler=handler, schema=foxglove.ServiceSchema(
            "std_srvs/srv/Trigger", request=schema(FJ.TRIGGER_REQUEST), response=schema(FJ.TRIGGER_RESPONSE)))

    # -- the rest -------------------------------------------------------------------------------

    def status(self, message: str, level: Any, id: str | None = None) -> None:
        self.get_logger().warning(message)
        self.server.publish_status(message, level, id)

    def close(self) -> None:
        """Stop the server and the hidden node (``spin_node`` calls it at the end)."""
        server = getattr(self, "server", None)
        if server is not None:
            server.stop()
        self.remote.close()
        self.get_logger().info(f"foxglove server stopped; {self.relayed} messages relayed")


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``foxglove_bridge`` executable."""
    return spin_node(FoxgloveBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
