"""Start the node graph as separate processes: ``sip launch``.

Runs ``plant_sim`` (or, with ``--plant bridge --port PATH``, ``plant_bridge``
on the cart's board or on ``sip emulate``), ``stabilizer`` and ``supervisor``
(and ``swingup`` and ``recorder`` when they are installed) with one parameter
file (default: ``config/sip.yaml``), each as ``python -m <module> --ros-args ...`` in its
own session. Ctrl-C (SIGINT) or SIGTERM to ``sip launch`` is forwarded: the
plant, the controllers and the supervisor are stopped first, the recorder
last so that the bag holds everything, each with SIGINT, then SIGTERM and
SIGKILL if it does not exit. The graph also stops when the plant finishes
its ``--duration`` or when any node exits.

On a ROS 2 install ``launch/sip.launch.py`` starts the same graph.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HELP = "run plant, stabilizer, supervisor (and recorder, swing-up) as separate ROS 2 processes"

#: node name -> module with a main(); optional nodes are started when importable.
NODES = {
    "plant_sim": "sip_plant.nodes.plant_sim",
    "plant_bridge": "sip_plant.nodes.plant_bridge",
    "stabilizer": "sip_control.nodes.stabilizer",
    "swingup": "sip_control.nodes.swingup",
    "supervisor": "sip_control.nodes.supervisor",
    "recorder": "sip_control.nodes.recorder",
}
OPTIONAL = ("swingup", "recorder")
#: The nodes of the control loop: those that ``--rt-priority`` schedules ahead of other work.
LOOP = ("plant_sim", "plant_bridge", "stabilizer", "swingup", "supervisor")
#: Defaults of the environment when absent: traffic stays on this machine, on its own domain.
#: Set them to open the graph to a lab network (docs/faults.md). Fast DDS on UDP loopback only,
#: not its shared-memory transport, whose ports every node killed with SIGKILL leaves behind in
#: /dev/shm for its peers to health-check (docs/nodes.md, "Network"; as fast here).
ENV_DEFAULTS = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "42",
                "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def graph_env(clock: str = "realtime") -> dict[str, str]:
    """The nodes' environment: this process's, with :data:`ENV_DEFAULTS` for absent variables.

    In lockstep the nodes spin on rclpy's Python executor (``SIP_EXECUTOR=single``, unless
    set): lockstep needs every message, not speed, and the Python executor is the one
    lockstep was first validated on (test_graph_lockstep's equality with ``simulate``).
    (Lockstep runs that lost a first answer were first blamed on the events executor;
    the cause was a publisher not yet matched, see
    :class:`sip_control.nodes.controller.ControllerNode`.)
    """
    env = {**ENV_DEFAULTS, **os.environ}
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
    rt_priority: int = 0
    extra: dict[str, list[str]] = field(default_factory=dict)


def available(name: str) -> bool:
    """Whether the node's module can be imported here."""
    try:
        return importlib.util.find_spec(NODES[name]) is not None
    except ModuleNotFoundError:
        return False


def _p(name: str, value: object) -> list[str]:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, (list, tuple)):
        text = "[" + ",".join(repr(float(v)) for v in value) + "]"
    else:
        text = str(value)
    return ["-p", f"{name}:={text}"]


def commands(o: GraphOptions) -> dict[str, list[str]]:
    """The command line of every node to start, in start order.

    Parameters
    ----------
    o : GraphOptions

    Returns
    -------
    dict
        ``{node: argv}``.
    """
    from sip_plant.params import config_path, load_limits, load_params

    params = str(Path(o.params) if o.params else config_path())
    if not Path(params).is_file():
        raise ValueError(f"params file {params} not found")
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
    lockstep = o.clock == "lockstep"
    listeners = sum(1 for n in nodes if n in ("stabilizer", "swingup", "supervisor", "recorder"))
    out = {}
    for n in nodes:
        argv = [sys.executable, "-m", NODES[n], "--ros-args", "--params-file", params]
        if n == "plant_sim":
            argv += _p("clock", o.clock) + _p("rate", float(o.rate)) + _p("duration", float(o.duration))
            argv += _p("initial_state", o.initial_state) + _p("start_subscribers", listeners)
            argv += _p("start_settle", 2.0 if lockstep else 0.5) + _p("lockstep_timeout", 30.0)
            argv += ["-p", "start_topics:=[" + ",".join(f"'{t}={k}'" for t, k in _wait_for(nodes).items()) + "]"]
            if o.stats_file:
                argv += _p("stats_file", o.stats_file)
        elif n == "plant_bridge":
            argv += _p("port", o.port) + _p("rate", float(o.rate)) + _p("duration", float(o.duration))
            argv += _p("start_subscribers", listeners) + _p("start_settle", 0.5)
            argv += ["-p", "start_topics:=[" + ",".join(f"'{t}={k}'" for t, k in _wait_for(nodes).items()) + "]"]
        elif n != "recorder":  # the recorder stamps with receive times and polls on wall time
            argv += _p("use_sim_time", lockstep)
        if n in ("stabilizer", "swingup", "supervisor"):  # their command reaches every listener before they start
            argv += _p("min_subscribers", 2 if record else 1)
        if n == "stabilizer" and o.method:
            argv += _p("method", o.method)
        if n == "supervisor":
            argv += _p("autostart", o.autostart) + _p("swing_up", "swingup" in nodes)
            argv += _p("controller_timeout", 10.0 if lockstep else 0.5)
        if n == "recorder":
            argv += _p("storage", o.storage)
            if o.bag:
                argv += _p("output", o.bag)
        argv += o.extra.get(n, [])
        out[n] = _qualify(argv, n)
    return out


def _qualify(argv: list[str], node: str) -> list[str]:
    """``-p name:=v`` -> ``-p node:name:=v``.

    A value in a node's own section of the params file takes precedence over
    a plain ``-p``; one qualified with the node's name takes precedence over
    both, so that the launch options always hold.
    """
    out = list(argv)
    for i in range(1, len(out)):
        if out[i - 1] == "-p" and not out[i].startswith(f"{node}:"):
            out[i] = f"{node}:{out[i]}"
    return out


def _wait_for(nodes: list[str]) -> dict[str, int]:
    """Subscribers each topic must have before the plant starts (who listens to what)."""
    rec = 1 if "recorder" in nodes else 0
    out = {"/sip/voltage": 1 + rec, "/sip/stabilizer/voltage": 1 + rec}
    if "swingup" in nodes:
        out["/sip/swingup/voltage"] = 1 + rec
    if rec:
        out["/sip/applied_voltage"] = 1
        out["/sip/mode"] = 1
    return out


def _fifo(priority: int):
    """A ``preexec_fn``: SCHED_FIFO at ``priority`` for the child and every thread it starts, if permitted."""
    def apply() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass  # not permitted: normal scheduling; the parent reports it
    return apply


class Graph:
    """The running processes of one launch.

    Parameters
    ----------
    argvs : dict
        ``{node: argv}``, in start order.
    log_dir : str, optional
        Each node's output goes to ``<log_dir>/<node>.log``.
    clock : str
        ``realtime`` or ``lockstep`` (see :func:`graph_env`).
    rt_priority : int
        0: normal scheduling. 1..99: the nodes of :data:`LOOP` run under
        SCHED_FIFO at this priority (real-time scheduling, ahead of every
        normal process; needs CAP_SYS_NICE or root, else a warning and
        normal scheduling). The recorder never does.
    """

    def __init__(self, argvs: dict[str, list[str]], log_dir: str | None = None, rt_priority: int = 0,
                 clock: str = "realtime") -> None:
        if not 0 <= rt_priority <= 99:
            raise ValueError(f"rt_priority must be 0 (off) or 1..99, got {rt_priority}")
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = []
        for name, argv in argvs.items():
            out = None
            if log_dir:
                Path(log_dir).mkdir(parents=True, exist_ok=True)
                out = open(Path(log_dir) / f"{name}.log", "w")
                self._logs.append(out)
            rt = rt_priority if name in LOOP else 0
            self.procs[name] = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT if out else None,
                                                start_new_session=True, env=graph_env(clock),
                                                preexec_fn=_fifo(rt) if rt else None)
            if rt and os.sched_getscheduler(self.procs[name].pid) != os.SCHED_FIFO:
                print(f"sip launch: {name}: SCHED_FIFO not permitted, normal scheduling", file=sys.stderr)

    def exited(self) -> dict[str, int]:
        """The nodes that have exited, with their status."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self, timeout: float = 5.0) -> dict[str, int]:
        """Stop every node (recorder last): SIGINT, then SIGTERM, then SIGUSR1 and SIGKILL.

        SIGUSR1 makes a hung node print its threads' stacks to its log
        (:mod:`sip_plant.nodes.spin`); a process without a handler for it dies of it.

        Returns
        -------
        dict
            Exit status of every node.
        """
        order = [n for n in self.procs if n != "recorder"] + [n for n in self.procs if n == "recorder"]
        groups = [order[:-1], order[-1:]] if order and order[-1] == "recorder" else [order]
        for group in groups:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                alive = [n for n in group if self.procs[n].poll() is None]
                if not alive:
                    break
                if sig == signal.SIGKILL:
                    self._dump_stacks(alive)
                for n in alive:
                    try:
                        self.procs[n].send_signal(sig)
                    except ProcessLookupError:
                        pass
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline and any(self.procs[n].poll() is None for n in alive):
                    time.sleep(0.05)
        for fh in self._logs:
            fh.close()
        return {n: p.wait() for n, p in self.procs.items()}

    def _dump_stacks(self, names: list[str]) -> None:
        """Before SIGKILL: SIGUSR1 makes each hung node print its threads' stacks to its log."""
        print(f"sip launch: {', '.join(names)} did not stop on SIGINT and SIGTERM; "
              "the stacks of its threads go to its log, then SIGKILL", file=sys.stderr)
        for n in names:
            with contextlib.suppress(ProcessLookupError):
                self.procs[n].send_signal(signal.SIGUSR1)
        time.sleep(0.5)


def run_graph(o: GraphOptions, wall_limit: float | None = None) -> tuple[int, dict[str, int], dict | None]:
    """Start the graph, wait for its end, stop it cleanly.

    The run ends when the plant exits (its ``duration`` is over), any other
    node exits, ``wall_limit`` seconds have passed, or SIGINT/SIGTERM arrives.

    Returns
    -------
    status : int
        0 if the plant finished (or the run was interrupted) and every node
        exited cleanly, 1 otherwise.
    exits : dict
        Exit status per node.
    stats : dict or None
        The plant's loop figures (see :mod:`sip_plant.loopstats`).
    """
    tmp = None
    if not o.stats_file:
        fd, tmp = tempfile.mkstemp(prefix="sip_stats_", suffix=".json")
        os.close(fd)
        o.stats_file = tmp
    argvs = commands(o)
    stop = {"sig": None}

    def handler(signum, _frame):
        stop["sig"] = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    graph = Graph(argvs, o.log_dir, o.rt_priority, o.clock)
    print(f"sip launch: started {', '.join(f'{n} (pid {p.pid})' for n, p in graph.procs.items())}",
          file=sys.stderr)
    t0 = time.monotonic()
    early = None
    try:
        while stop["sig"] is None:
            ex = graph.exited()
            if ex:
                early = {n: s for n, s in ex.items() if n not in ("plant_sim", "plant_bridge") or s != 0}
                break
            if wall_limit is not None and time.monotonic() - t0 > wall_limit:
                print(f"sip launch: wall-clock limit of {wall_limit:.0f} s reached", file=sys.stderr)
                early = {"wall_limit": 1}
                break
            time.sleep(0.05)
        exits = graph.stop()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    stats = None
    try:
        text = Path(o.stats_file).read_text()
        stats = json.loads(text) if text.strip() else None
    except (OSError, ValueError):
        stats = None
    if tmp:
        os.unlink(tmp)
        o.stats_file = None
    bad = {n: s for n, s in exits.items() if s not in (0, -signal.SIGINT, 130)}
    status = 1 if (early or bad) else 0
    if early:
        print(f"sip launch: stopped early: {early}", file=sys.stderr)
    if bad:
        print(f"sip launch: nodes with a failing exit status: {bad}", file=sys.stderr)
    return status, exits, stats


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``sip launch`` (also used by ``sip demo``)."""
    parser.add_argument("--params", help="ROS 2 params file (default: config/sip.yaml)")
    parser.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                        help="plant clock: wall-clock timer or lockstep with /clock (default realtime)")
    parser.add_argument("--rate", type=float, default=500.0, help="plant sample rate (Hz, default 500)")
    parser.add_argument("--duration", type=float, default=0.0,
                        help="plant time to run (s); 0 = until Ctrl-C (default)")
    parser.add_argument("--initial-state", type=float, nargs=4, metavar=("X", "ALPHA", "XDOT", "ALPHADOT"),
                        default=[0.0, math.radians(10.0), 0.0, 0.0],
                        help="initial state (m, rad, m/s, rad/s); default alpha = 10 deg")
    rec = parser.add_mutually_exclusive_group()
    rec.add_argument("--record", dest="record", action="store_true", default=None,
                     help="record a bag (default when the recorder is installed)")
    rec.add_argument("--no-record", dest="record", action="store_false")
    parser.add_argument("--bag", help="bag directory to write (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--method", help="stabilizer method (default from the params file: lqr)")
    parser.add_argument("--no-autostart", dest="autostart", action="store_false",
                        help="leave the supervisor idle until /sip/supervisor/start is called")
    parser.add_argument("--stats", dest="stats_file", help="write the plant's loop figures (JSON) here")
    parser.add_argument("--log-dir", help="write each node's output to <dir>/<node>.log")
    parser.add_argument("--plant", choices=("sim", "bridge"), default="sim",
                        help="simulated plant, or the cart's board on a serial port (default sim)")
    parser.add_argument("--port", help="with --plant bridge: the serial device (e.g. the pty of sip emulate)")
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="run the loop's nodes (plant, controllers, supervisor) under SCHED_FIFO at priority "
                             "N (1-99; needs root or CAP_SYS_NICE); 0 = normal scheduling (default)")


def options_from_args(args: argparse.Namespace) -> GraphOptions:
    """GraphOptions from the parsed options of :func:`add_arguments`."""
    return GraphOptions(
        params=args.params, clock=args.clock, rate=args.rate, duration=args.duration,
        initial_state=list(args.initial_state), record=args.record, bag=args.bag, storage=args.storage,
        method=args.method, autostart=args.autostart, stats_file=args.stats_file, log_dir=args.log_dir,
        plant=args.plant, port=args.port, rt_priority=args.rt_priority,
    )


def run(args: argparse.Namespace) -> int:
    """``sip launch``."""
    from sip_plant.loopstats import format_summary

    try:
        o = options_from_args(args)
        status, _, stats = run_graph(o)
    except (ValueError, FileNotFoundError) as e:
        print(f"sip launch: {e}", file=sys.stderr)
        return 2
    if stats:
        print(format_summary(stats))
    return status
