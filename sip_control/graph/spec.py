"""The node graph as data: which nodes run, with which parameters and environment.

A pure function of the options (no rclpy, no processes): :func:`graph_spec`
gives every node's executable, parameters and environment. ``sip launch``
turns it into command lines (:func:`commands`), the experiments and the fault
suite start it through :mod:`sip_control.graph.process`, and
``launch/sip.launch.py`` builds its ``Node`` actions from the same spec, so
that the graph is defined once.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from msg_adapters.network import ENV_DEFAULTS, apply_env_defaults
from sip_control.defaults import RT_PRIORITY
from sip_plant.nodes import NODE_ENV, apply_node_env

__all__ = [
    "NODES", "OPTIONAL", "LOOP", "ENV_DEFAULTS", "NODE_ENV", "GraphOptions", "NodeSpec", "available", "graph_env",
    "graph_spec", "check_options", "ros_args", "param_text", "commands",
]

#: node name -> module with a main(); optional nodes are started when importable.
NODES = {
    "plant_sim": "sip_plant.nodes.plant_sim",
    "plant_bridge": "sip_plant.nodes.plant_bridge",
    "stabilizer": "sip_control.nodes.stabilizer",
    "swingup": "sip_control.nodes.swingup",
    "supervisor": "sip_control.nodes.supervisor",
    "recorder": "sip_control.nodes.recorder",
    "foxglove_bridge": "sip_control.nodes.foxglove_bridge",
}
OPTIONAL = ("swingup", "recorder", "foxglove_bridge")
#: The nodes of the control loop: those that ``--rt-priority`` schedules ahead of other work.
LOOP = ("plant_sim", "plant_bridge", "stabilizer", "swingup", "supervisor")
#: Defaults of the environment where a variable is unset or empty (:mod:`msg_adapters.network`).
def graph_env(clock: str = "realtime", base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The nodes' environment: this process's, with :data:`ENV_DEFAULTS` and :data:`NODE_ENV` for absent variables.

    In lockstep the nodes spin on rclpy's Python executor (``SIP_EXECUTOR=single``, unless
    set): lockstep needs every message, not speed, and the Python executor is the one
    lockstep was first validated on (test_graph_lockstep's equality with ``simulate``).
    (Lockstep runs that lost a first answer were first blamed on the events executor;
    the cause was a publisher not yet matched, see
    :class:`sip_control.nodes.controller.ControllerNode`.)
    """
    env = dict(os.environ if base is None else base)
    apply_env_defaults(env)
    apply_node_env(env)
    if clock == "lockstep":
        env.setdefault("SIP_EXECUTOR", "single")
    return env


@dataclass
class GraphOptions:
    """What ``sip launch`` starts; see :func:`add_arguments` for the meaning."""

    params: str | None = None
    clock: str = "realtime"
    rate: float = 500.0
    duration: float = 0.0
    initial_state: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    record: bool | None = None
    bag: str | None = None
    storage: str = "mcap"
    method: str | None = None
    autostart: bool = True
    stats_file: str | None = None
    log_dir: str | None = None
    plant: str = "sim"
    port: str | None = None
    rt_priority: int = RT_PRIORITY
    foxglove: bool = False
    foxglove_port: int = 8765
    extra: dict[str, list[str]] = field(default_factory=dict)




def check_options(o: GraphOptions) -> None:
    """Refuse options that cannot make a run, before anything starts.

    Raises
    ------
    ValueError
        Naming the option and why.
    """
    from sip_control.defaults import INITIAL_STATE_BOUNDS, METHODS

    if not (math.isfinite(o.duration) and o.duration >= 0):
        raise ValueError(f"--duration must be >= 0 s (0 = until Ctrl-C), got {o.duration}")
    if not (math.isfinite(o.rate) and 0 < o.rate <= 5000):
        raise ValueError(f"--rate must be in (0, 5000] Hz, got {o.rate}")
    if o.clock not in ("realtime", "lockstep"):
        raise ValueError(f"--clock must be realtime or lockstep, got {o.clock!r}")
    if len(o.initial_state) != 4 or not all(math.isfinite(v) for v in o.initial_state):
        raise ValueError(f"--initial-state takes 4 finite values (m, rad, m/s, rad/s), got {o.initial_state}")
    for v, bound, what in zip(o.initial_state, INITIAL_STATE_BOUNDS, ("x", "alpha", "xdot", "alphadot"),
                              strict=True):
        if bound is not None and abs(v) > bound:
            raise ValueError(f"--initial-state: |{what}| = {abs(v):g} is beyond {bound:g} (SI units: m, rad, m/s, "
                             "rad/s)")
    if o.method is not None and o.method not in METHODS:
        raise ValueError(f"--stabilizer must be one of {', '.join(METHODS)}, got {o.method!r}")
    if o.storage not in ("mcap", "sqlite3"):
        raise ValueError(f"--storage must be mcap or sqlite3, got {o.storage!r}")
    if o.bag and Path(o.bag).exists():
        raise ValueError(f"--bag {o.bag} exists already; give a new directory")
    if o.stats_file and not Path(o.stats_file).absolute().parent.is_dir():
        raise ValueError(f"--stats: no directory for {o.stats_file}")
    if not 0 <= o.foxglove_port <= 65535:
        raise ValueError(f"--foxglove-port must be in 0..65535, got {o.foxglove_port}")
    if not 0 <= o.rt_priority <= 99:
        raise ValueError(f"--rt-priority must be 0 (off) or 1..99, got {o.rt_priority}")


def available(name: str) -> bool:
    """Whether the node's module can be imported here."""
    try:
        return importlib.util.find_spec(NODES[name]) is not None
    except ModuleNotFoundError:
        return False


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    Attributes
    ----------
    name : str
        Node name, also the executable's name (``setup.py`` entry points).
    module : str
        The Python module with its ``main()``.
    params_file : str
        The ROS 2 params file every node reads.
    parameters : dict
        Parameters set by the launch options, beating the params file.
    """

    name: str
    module: str
    params_file: str
    parameters: dict[str, Any] = field(default_factory=dict)


def param_text(value: object) -> str:
    """A parameter value as ``-p name:=TEXT`` takes it (YAML, as ``ros2 run`` parses it)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, str) for v in value):
            return "[" + ",".join(f"'{v}'" for v in value) + "]"
        return "[" + ",".join(repr(float(v)) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def ros_args(parameters: Mapping[str, Any], node: str | None = None) -> list[str]:
    """``-p name:=value`` for each parameter: the one serializer of node parameters.

    With ``node``, every name is qualified (``-p node:name:=value``): a value
    in a node's own section of the params file beats a plain ``-p``, one
    qualified with the node's name beats both, so that the options always hold.
    """
    prefix = f"{node}:" if node else ""
    out: list[str] = []
    for k, v in parameters.items():
        out += ["-p", f"{prefix}{k}:={param_text(v)}"]
    return out


def graph_spec(o: GraphOptions) -> dict[str, NodeSpec]:
    """Every node to start, in start order, with its parameters.

    Parameters
    ----------
    o : GraphOptions

    Returns
    -------
    dict
        ``{node: NodeSpec}``.

    Raises
    ------
    ValueError
        A missing or broken params file, or options that do not go together.
    """
    from sip_plant.params import config_path, load_limits, load_params

    check_options(o)
    params = str(Path(o.params) if o.params else config_path())
    if not Path(params).is_file():
        raise ValueError(f"--params: {params} not found")
    load_params(params)  # a broken file is reported here, before any node starts
    load_limits(params)
    nodes = [n for n in NODES if n not in OPTIONAL or available(n)]
    if o.plant == "bridge" and (not o.port or o.clock == "lockstep"):
        raise ValueError("--plant bridge needs --port and runs in real time only")
    nodes.remove("plant_sim" if o.plant == "bridge" else "plant_bridge")
    record = available("recorder") if o.record is None else o.record
    if record and not available("recorder"):
        raise ValueError("--record: the recorder node is not installed")
    if not record and "recorder" in nodes:
        nodes.remove("recorder")
    if o.foxglove and not (available("foxglove_bridge") and importlib.util.find_spec("foxglove")):
        raise ValueError("--foxglove: the foxglove_bridge node needs foxglove-sdk (pip install foxglove-sdk)")
    if not o.foxglove and "foxglove_bridge" in nodes:
        nodes.remove("foxglove_bridge")
    lockstep = o.clock == "lockstep"
    # the recorder and the Foxglove bridge listen to every topic: the plant and the controllers wait for them too
    relays = sum(1 for n in nodes if n in ("recorder", "foxglove_bridge"))
    listeners = sum(1 for n in nodes if n in ("stabilizer", "swingup", "supervisor", "recorder", "foxglove_bridge"))
    start_topics = [f"{t}={k}" for t, k in _wait_for(nodes).items()]
    # the nodes the plant's start gate waits for by name (sip_plant.startgate), the commander apart
    start_nodes = [n for n in nodes if n in ("stabilizer", "swingup", "recorder")]
    out = {}
    for n in nodes:
        p: dict[str, Any] = {}
        if n == "plant_sim":
            p.update(clock=o.clock, rate=float(o.rate), duration=float(o.duration),
                     initial_state=[float(v) for v in o.initial_state], start_subscribers=listeners,
                     start_settle=2.0 if lockstep else 0.5, lockstep_timeout=30.0, start_topics=start_topics)
            p.update(commander="supervisor", start_nodes=start_nodes)
            if o.stats_file:
                p["stats_file"] = o.stats_file
        elif n == "plant_bridge":
            p.update(port=o.port, rate=float(o.rate), duration=float(o.duration), start_subscribers=listeners,
                     start_settle=0.5, start_topics=start_topics)
            p.update(commander="supervisor", start_nodes=start_nodes)
        elif n != "recorder":  # the recorder stamps with receive times and polls on wall time
            p["use_sim_time"] = lockstep
        if n in ("stabilizer", "swingup", "supervisor"):  # their command reaches every listener before they start
            p["min_subscribers"] = 1 + relays
        if n == "stabilizer" and o.method:
            p["method"] = o.method
        if n == "supervisor":
            p.update(autostart=o.autostart, swing_up="swingup" in nodes, require_recorder="recorder" in nodes)
            if lockstep:  # answers take as long as the controllers' wall time; real time: the node's own
                p["controller_timeout"] = 10.0
        if n == "foxglove_bridge":
            p["port"] = o.foxglove_port
        if n == "recorder":
            p["storage"] = o.storage
            if o.bag:
                p["output"] = o.bag
        out[n] = NodeSpec(n, NODES[n], params, p)
    return out


def commands(o: GraphOptions) -> dict[str, list[str]]:
    """The command line of every node of :func:`graph_spec`, in start order.

    ``python -m <module> --ros-args --params-file FILE -p node:name:=value ...``,
    then the node's raw arguments of ``o.extra`` (qualified the same way).
    """
    out = {}
    for n, spec in graph_spec(o).items():
        argv = [sys.executable, "-m", spec.module, "--ros-args", "--params-file", spec.params_file]
        out[n] = argv + ros_args(spec.parameters, n) + _qualify(o.extra.get(n, []), n)
    return out


def _qualify(argv: list[str], node: str) -> list[str]:
    """``-p name:=v`` -> ``-p node:name:=v`` (see :func:`ros_args`)."""
    out = list(argv)
    for i in range(1, len(out)):
        if out[i - 1] == "-p" and not out[i].startswith(f"{node}:"):
            out[i] = f"{node}:{out[i]}"
    return out


def _wait_for(nodes: list[str]) -> dict[str, int]:
    """Subscribers each topic must have before the plant starts (who listens to what)."""
    rec = sum(1 for n in ("recorder", "foxglove_bridge") if n in nodes)
    out = {"/sip/voltage": 1 + rec, "/sip/stabilizer/voltage": 1 + rec}
    if "swingup" in nodes:
        out["/sip/swingup/voltage"] = 1 + rec
    if rec:
        out["/sip/applied_voltage"] = rec
        out["/sip/mode"] = rec
    return out


