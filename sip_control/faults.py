"""Fault injection on the running node graph: scenarios, a probe, the time to a safe state.

Every scenario starts the real graph (``plant_sim`` in real time,
``stabilizer``, ``swingup``, ``supervisor``, ``recorder``) as separate
processes with :mod:`sip_control.commands.launch`, injects one fault, and
judges the outcome from what the nodes answer (``/sip/mode``,
``/sip/voltage``, ``/sip/applied_voltage``, ``/diagnostics``, the Trigger
and parameter services, exit codes, logs) and from the recorded bag.

The *time to a safe state* is measured on this process's monotonic clock by
a probe node, from the injection (the signal sent, the message published,
the publisher created) to the first moment at which the supervisor's mode
is ``fault`` *and* 0 V has been commanded (or, when the supervisor itself is
gone, 0 V applied by the plant; when the plant is gone, the fault mode
alone). It includes the probe's own receive latency, so it is an upper
bound. A scenario passes when the designed outcome is reached within
:data:`BOUND` (generous, so that a loaded machine does not make it fail);
the measured times are reported beside it, and :func:`summary` compares the
worst of them with the goal of 50 ms at 500 Hz.

The timeouts that set these times are those of :func:`timeouts`: the
supervisor's ``controller_timeout`` and ``state_timeout`` and the plant's
``command_timeout``, all :data:`TIMEOUT` unless :func:`run_groups` is given
another.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BOUND", "TIMEOUT", "timeouts", "GOAL", "Result", "Probe", "Session", "GROUPS", "run_groups", "summary",
           "format_result"]

#: Outcome must be reached within this (s) for a scenario to pass.
BOUND = 3.0
#: Share of the plant's states the recorder may miss under load (its subscription and the
#: publisher's history bound the backlog; a reader stalled beyond it loses the oldest).
LOSS_BOUND = 0.002
#: The goal for the worst time to a safe state (s), at 500 Hz in real time.
GOAL = 0.050
#: The detection timeout of a silent node (wall s) used by default: the supervisor's
#: ``controller_timeout`` and ``state_timeout`` and the plant's ``command_timeout``.
#: 0.03 s is what the 50 ms goal needs; on a heavily loaded machine (load 5 and more on
#: 2 cores) states can be that late and the supervisor faults by itself (the tests use more).
TIMEOUT = 0.03


def timeouts(t: float) -> dict[str, dict[str, float]]:
    """The nodes' detection timeouts for a timeout of ``t`` seconds.

    The plant's watchdog gets at most 0.2 s: while it waits, the plant holds the
    last command, which in swing-up drives the cart a long way; a spurious trip
    only holds 0 V until the next command.
    """
    return {"supervisor": {"controller_timeout": t, "state_timeout": t},
            "plant_sim": {"command_timeout": min(t, 0.2)}}
FAULT = "fault"
RUNNING = ("balance", "swing_up")


@dataclass
class Result:
    """The outcome of one injected fault.

    Attributes
    ----------
    fault : str
        What was injected.
    expect : str
        The designed reaction.
    safe : float or None
        Time from the injection to the safe state (s); None when the fault
        needs no safe state (a dropped message) or it was not reached.
    lost : str
        What was lost (from the bag and the nodes' counters).
    ok : bool
        Whether the designed outcome was observed.
    detail : str
        Evidence, or why it failed.
    """

    fault: str
    expect: str
    safe: float | None = None
    lost: str = "nothing"
    ok: bool = False
    detail: str = ""
    group: str = ""


def format_result(r: Result) -> str:
    """One line: fault, time to safe state, what was lost, PASS or FAIL."""
    t = "-" if r.safe is None else f"{r.safe * 1e3:.1f} ms"
    return (f"{r.fault:<38} {r.expect:<34} safe: {t:>9}  lost: {r.lost:<40} {'PASS' if r.ok else 'FAIL'}"
            + (f"  ({r.detail})" if r.detail else ""))


def summary(results: list[Result]) -> str:
    """The closing lines: passes, and the worst time to a safe state against :data:`GOAL`."""
    n_ok = sum(r.ok for r in results)
    timed = [r for r in results if r.safe is not None]
    lines = [f"{n_ok} of {len(results)} faults handled as designed"]
    if timed:
        worst = max(timed, key=lambda r: r.safe)
        met = "met" if worst.safe < GOAL else "NOT met"
        lines.append(f"worst time to safe state: {worst.safe * 1e3:.1f} ms ({worst.fault}) at "
                     f"{Session.rate:g} Hz, timeouts {Session.timeout:g} s; goal {GOAL * 1e3:.0f} ms at 500 Hz: "
                     f"{met}; load average {os.getloadavg()[0]:.1f}")
    return "\n".join(lines)


# -- the probe ------------------------------------------------------------------------------------
class Probe:
    """A node in this process that watches the graph and injects faults; spun in a thread.

    Every message is kept with its receive time (``time.monotonic()``, s).
    """

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, String

        from msg_adapters.qos import CONTROL_QOS, DIAGNOSTICS_QOS, LATCHED_QOS

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("fault_probe", context=self.ctx)
        self.exe = EventsExecutor(context=self.ctx)  # the executor of the nodes (sip_plant.nodes.spin)
        self.exe.add_node(self.node)
        self.modes: list[tuple[float, str]] = []
        self.voltages: list[tuple[float, float]] = []
        self.applied: list[tuple[float, float]] = []
        self.states: list[tuple[float, float, float]] = []   # (receive time, stamp, x) of the plant's states
        self.controller: dict[str, list[float]] = {"stabilizer": [], "swingup": []}  # receive times
        self.diag: dict[str, dict[str, str]] = {}
        self.diag_text: dict[str, list[tuple[float, int, str]]] = {}
        n = self.node
        n.create_subscription(String, "/sip/mode", lambda m: self.modes.append((time.monotonic(), m.data)),
                              LATCHED_QOS)
        n.create_subscription(Float64, "/sip/voltage", lambda m: self.voltages.append((time.monotonic(), m.data)),
                              CONTROL_QOS)
        n.create_subscription(Float64, "/sip/applied_voltage",
                              lambda m: self.applied.append((time.monotonic(), m.data)), CONTROL_QOS)
        n.create_subscription(JointState, "/sip/joint_states", self._on_state, CONTROL_QOS)
        for c in self.controller:
            n.create_subscription(Float64, f"/sip/{c}/voltage", lambda m, c=c: self.controller[c].append(
                time.monotonic()), CONTROL_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DIAGNOSTICS_QOS)
        self.pub_state = n.create_publisher(JointState, "/sip/joint_states", CONTROL_QOS)
        self.pub_dist = n.create_publisher(Float64, "/sip/disturbance", CONTROL_QOS)
        self.rogue_u = None
        self.rogue_states = 0
        self.rogue_stamps: set[int] = set()
        self._run = True
        self.spin_errors = 0
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._run:
            try:
                self.exe.spin_once(timeout_sec=0.05)
            except Exception:  # an entity created or destroyed meanwhile, or the context shutting down
                if not self._run:
                    return
                self.spin_errors += 1

    def _on_state(self, m: Any) -> None:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if list(m.name) == ["cart", "pendulum"] and stamp not in self.rogue_stamps and len(m.position) == 2:
            self.states.append((time.monotonic(), stamp * 1e-9, m.position[0]))

    def _on_diag(self, msg: Any) -> None:
        t = time.monotonic()
        for s in msg.status:
            self.diag[s.name] = {kv.key: kv.value for kv in s.values}
            self.diag_text.setdefault(s.name, []).append((t, s.level[0] if isinstance(s.level, bytes) else s.level,
                                                          s.message))

    # -- waiting and reading ------------------------------------------------------------------
    @staticmethod
    def wait(cond: Callable[[], bool], timeout: float) -> bool:
        """Poll ``cond`` until true or ``timeout`` (s)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.005)
        return bool(cond())

    @property
    def mode(self) -> str | None:
        return self.modes[-1][1] if self.modes else None

    def value(self, status: str, key: str, default: float = 0.0) -> float:
        """A numeric value of a diagnostic status (``default`` if absent)."""
        try:
            return float(self.diag.get(status, {}).get(key, default))
        except ValueError:
            return default

    def fault_time(self, t0: float) -> float | None:
        """Receive time of the first ``fault`` mode at or after ``t0``."""
        return next((t for t, m in list(self.modes) if t >= t0 and m == FAULT), None)

    def first_zero(self, series: list[tuple[float, float]], t0: float) -> float | None:
        """Receive time of the first exact 0 V at or after ``t0``."""
        return next((t for t, v in list(series) if t >= t0 and v == 0.0), None)

    def safe_time(self, t0: float, applied: bool = False, need_mode: bool = True,
                  need_voltage: bool = True) -> float | None:
        """Seconds from ``t0`` to fault mode and 0 V (commanded, or applied with ``applied``)."""
        tf = self.fault_time(t0) if need_mode else t0
        if tf is None:
            return None
        if not need_voltage:
            return tf - t0
        tz = self.first_zero(self.applied if applied else self.voltages, t0)
        return None if tz is None else max(tf, tz) - t0

    # -- services -----------------------------------------------------------------------------
    def _call(self, client: Any, request: Any, timeout: float = 10.0) -> Any:
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        fut = client.call_async(request)
        self.wait(fut.done, timeout)
        return fut.result() if fut.done() else None

    def trigger(self, name: str) -> tuple[bool, str]:
        """Call ``/sip/supervisor/<name>`` (std_srvs/Trigger)."""
        from std_srvs.srv import Trigger

        if not hasattr(self, "_trig"):
            self._trig = {}
        if name not in self._trig:
            self._trig[name] = self.node.create_client(Trigger, f"/sip/supervisor/{name}")
        r = self._call(self._trig[name], Trigger.Request())
        return (False, "no answer") if r is None else (bool(r.success), str(r.message))

    def home(self, timeout: float = 15.0) -> tuple[bool, str]:
        """Call ``home`` and wait until the supervisor is back in ``idle`` (the cart at the centre)."""
        t0 = time.monotonic()
        ok, text = self.trigger("home")
        return ok and self.wait(lambda: any(t > t0 and m == "idle" for t, m in list(self.modes)), timeout), text

    def set_params(self, node: str, **values: Any) -> list[tuple[bool, str]]:
        """``<node>/set_parameters`` (what ``ros2 param set`` calls): ``[(successful, reason)]``."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        try:
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            r = self._call(client, req)
            return [(False, "no answer")] if r is None else [(x.successful, x.reason) for x in r.results]
        finally:
            self.node.destroy_client(client)

    # -- injection ------------------------------------------------------------------------------
    def publish_state(self, names: Iterable[str] = ("cart", "pendulum"), position: Iterable[float] = (0.0, 0.0),
                      velocity: Iterable[float] = (0.0, 0.0), stamp: float | None = None) -> float:
        """Publish one rogue JointState; returns the monotonic time of publishing."""
        from sensor_msgs.msg import JointState

        from msg_adapters.joint_state import sec_to_stamp

        m = JointState(name=list(names), position=[float(v) for v in position],
                       velocity=[float(v) for v in velocity])
        m.header.stamp = sec_to_stamp(time.time() if stamp is None else stamp)
        self.rogue_stamps.add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
        t = time.monotonic()
        self.pub_state.publish(m)
        self.rogue_states += 1
        return t

    def open_rogue_command(self) -> float:
        """Create a second publisher on ``/sip/voltage``; returns the monotonic time."""
        from std_msgs.msg import Float64

        from msg_adapters.qos import CONTROL_QOS

        t = time.monotonic()
        self.rogue_u = self.node.create_publisher(Float64, "/sip/voltage", CONTROL_QOS)
        return t

    def rogue_command(self, v: float) -> None:
        from std_msgs.msg import Float64

        self.rogue_u.publish(Float64(data=float(v)))

    def close_rogue_command(self) -> None:
        if self.rogue_u is not None:
            self.node.destroy_publisher(self.rogue_u)
            self.rogue_u = None

    def disturb(self, v: float) -> float:
        from std_msgs.msg import Float64

        t = time.monotonic()
        self.pub_dist.publish(Float64(data=float(v)))
        return t

    def close(self) -> None:
        import rclpy

        self._run = False
        self._thread.join(timeout=5.0)
        self.exe.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


# -- a running graph ----------------------------------------------------------------------------
def _params(values: dict[str, Any]) -> list[str]:
    out = []
    for k, v in values.items():
        out += ["-p", f"{k}:={v}"]
    return out


class Session:
    """One node graph started as processes, with a probe; see :class:`sip_control.commands.launch.Graph`.

    Parameters
    ----------
    workdir : Path
        Logs, the bag and the plant's figures go here.
    initial_state : list of float
        The plant's initial state.
    params : dict
        Extra parameters per node, over :func:`timeouts`.
    record : bool
        Run the recorder (into ``workdir/bag``).
    duration : float
        The plant's run (s of plant time; 0 = until stopped).
    fast : bool
        Apply :func:`timeouts` (else the nodes' own).
    """

    #: detection timeout of the nodes (s); see :func:`timeouts`
    timeout = TIMEOUT
    #: the plant's sample rate (Hz)
    rate = 500.0

    def __init__(self, workdir: Path, initial_state: list[float], params: dict[str, dict[str, Any]] | None = None,
                 record: bool = True, duration: float = 0.0, fast: bool = True) -> None:
        from sip_control.commands.launch import GraphOptions, commands

        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.bag = self.dir / "bag"
        self.stats = self.dir / "stats.json"
        extra = timeouts(self.timeout) if fast else {}
        for n, v in (params or {}).items():
            extra.setdefault(n, {}).update(v)
        o = GraphOptions(clock="realtime", rate=self.rate, duration=duration, initial_state=list(initial_state),
                         record=record, bag=str(self.bag) if record else None, stats_file=str(self.stats),
                         extra={n: _params(v) for n, v in extra.items()})
        self.argvs = commands(o)
        if "plant_sim" in self.argvs:
            self.argvs["plant_sim"] = [_count_probe(a) for a in self.argvs["plant_sim"]]
        self.killed: set[str] = set()
        self.spurious: list[str] = []
        self.note = ""
        self.restarted: dict[str, int] = {}
        self.probe = Probe()
        from sip_control.commands.launch import Graph

        self.graph = Graph(self.argvs, str(self.dir / "logs"))

    @property
    def pids(self) -> dict[str, int]:
        return {n: p.pid for n, p in self.graph.procs.items()}

    def wait_running(self, timeout: float = 90.0, mode: str = "balance") -> bool:
        """Until the supervisor is in ``mode`` and commands flow."""
        p = self.probe
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if p.wait(lambda: p.mode == mode and len(p.voltages) > 50 or p.mode == FAULT, end - time.monotonic()):
                if p.mode == mode:
                    return True
                self.ensure_running(max(1.0, end - time.monotonic()))  # a spurious fault at the start
        return False

    def signal(self, name: str, sig: int) -> float:
        """Send ``sig`` to a node; returns the monotonic time."""
        t = time.monotonic()
        os.kill(self.graph.procs[name].pid, sig)
        if sig == signal.SIGKILL:
            self.killed.add(name)
            self.graph.procs[name].wait(timeout=10)
        return t

    def restart(self, name: str) -> None:
        """Start a node again with the same command line (its log is appended to)."""
        from sip_control.commands.launch import graph_env

        k = self.restarted.get(name, 0) + 1
        self.restarted[name] = k
        log = open(self.dir / "logs" / f"{name}.restart{k}.log", "w")
        self.graph._logs.append(log)
        self.graph.procs[name] = subprocess.Popen(self.argvs[name], stdout=log, stderr=subprocess.STDOUT,
                                                  start_new_session=True, env=graph_env())

    def ensure_running(self, timeout: float = 60.0) -> str:
        """Before an injection: if a spurious fault (a loaded machine) stopped the loop, reset and start.

        Returns
        -------
        str
            Empty, or a note of the spurious fault that was cleared.
        """
        p = self.probe
        end = time.monotonic() + timeout
        notes = []
        while time.monotonic() < end:
            # running, and still running half a second later
            if p.mode in RUNNING and not p.wait(lambda: p.mode not in RUNNING, 0.5):
                break
            if p.mode in RUNNING:
                continue
            why = p.diag.get("sip/supervisor", {}).get("reason", "")
            self.spurious.append(why)
            ok, text = self.resume(max(1.0, end - time.monotonic()))
            notes.append(f"{why} -> {text}")
        if notes:
            self.note = f"cleared {len(notes)} spurious stop(s) first: " + "; ".join(notes)
        return self.note

    def resume(self, timeout: float = 20.0) -> tuple[bool, str]:
        """Reset the fault and start again; True once the loop commands non-zero voltages again."""
        p = self.probe
        t = time.monotonic()
        if not p.wait(lambda: sum(1 for r, _, _ in list(p.states) if r > t) >= 5, timeout):
            return False, "no fresh states to start on"
        ok, text = p.trigger("reset")
        if not ok:
            return False, f"reset refused: {text}"
        homed = ""
        for _ in range(50):
            ok, text = p.trigger("start")
            if ok or "already running" in text:  # e.g. a restarted supervisor's autostart came first
                ok = True
                break
            if "beyond the soft limit" in text and not homed:
                # the fault left the cart out there (e.g. the plant held a swing-up command until its
                # watchdog tripped): drive it back to the centre first, as an operator would
                homed = p.home()[1] or "home refused"
                continue
            time.sleep(0.02)
        if not ok:
            return False, f"start refused: {text}" + (f" ({homed})" if homed else "")
        t = time.monotonic()
        running = p.wait(lambda: p.mode in RUNNING and sum(1 for s, v in list(p.voltages) if s > t and v != 0.0) > 100,
                         timeout)
        return running, (f"after reset{', ' + homed if homed else ''}: {p.mode}"
                         + ("" if running else " without commands"))

    def logs(self) -> dict[str, str]:
        out = {}
        for f in sorted((self.dir / "logs").glob("*.log")):
            with contextlib.suppress(OSError):
                out[f.stem] = f.read_text(errors="replace")
        return out

    def stop(self) -> dict[str, int]:
        """Stop the graph and the probe; exit status of every node."""
        try:
            exits = self.graph.stop()
        finally:
            self.probe.close()
        return exits

    def plant_stats(self) -> dict | None:
        try:
            return json.loads(self.stats.read_text())
        except (OSError, ValueError):
            return None


def _count_probe(arg: str) -> str:
    """The plant's start condition with the probe as one more subscriber of every topic it waits for."""
    import re

    if re.search(r"(^|:)start_subscribers:=\d+$", arg):
        return re.sub(r"(\d+)$", lambda m: str(int(m.group(1)) + 1), arg)
    if re.search(r"(^|:)start_topics:=", arg):
        return re.sub(r"=(\d+)'", lambda m: f"={int(m.group(1)) + 1}'", arg)
    return arg


def _clean_exits(exits: dict[str, int], killed: Iterable[str]) -> list[str]:
    """Nodes that did not exit cleanly (other than the ones killed on purpose)."""
    return [f"{n}: exit {s}" for n, s in exits.items() if n not in killed and s not in (0, -signal.SIGINT, 130)]


def _tracebacks(logs: dict[str, str]) -> list[str]:
    return [n for n, text in logs.items() if "Traceback" in text]


def _missing(run_t: np.ndarray, probe_states: list[tuple[float, float, float]]) -> tuple[int, int]:
    """Plant states the probe received within the bag's span that the bag lacks: (missing, seen)."""
    bag = np.unique(np.asarray(run_t, dtype=float))
    if not len(bag):
        return 0, 0
    seen = np.unique([st for _, st, _ in list(probe_states)])
    seen = seen[(seen >= bag[0] - 1e-6) & (seen <= bag[-1] + 1e-6)]
    if not len(seen):
        return 0, 0
    i = np.clip(np.searchsorted(bag, seen), 1, len(bag) - 1)
    nearest = np.minimum(np.abs(bag[i] - seen), np.abs(bag[i - 1] - seen))
    return int(np.count_nonzero(nearest > 1e-6)), len(seen)  # stamps as float s: 1 us tolerance


def _bag_loss(bag: Path, probe_states: list[tuple[float, float, float]], recover: bool = False) -> tuple[str, bool]:
    """Compare the bag's plant states with those the probe received; (text, ok)."""
    from msg_adapters.bag import BagError, read_run

    try:
        run = read_run(bag, recover=recover)
    except BagError as e:
        return f"bag unreadable: {e}", False
    if not len(run.t) or not probe_states:
        return "no states recorded", False
    missing, seen = _missing(run.t, probe_states)
    return f"bag: {missing} of {seen} states missing", missing <= LOSS_BOUND * seen


# -- the scenarios ----------------------------------------------------------------------------------
def _dropped(s: Session, fault: str, key: str, publish: Callable[[], None], n: int = 5) -> Result:
    p = s.probe
    s.ensure_running()
    mode = p.mode
    before = p.value("sip/supervisor", key)
    for _ in range(n):
        publish()
        time.sleep(0.002)
    t0 = time.monotonic()
    ok = p.wait(lambda: p.value("sip/supervisor", key) >= before + n, BOUND + 2.0)
    got = p.value("sip/supervisor", key) - before
    # a fault of the loaded machine's timing (stale, no command) is not one caused by these states
    timing = ("stale state", "no command from")
    why = p.diag.get("sip/supervisor", {}).get("reason", "")
    still = p.mode == mode or (p.fault_time(t0) is not None and why.startswith(timing))
    return Result(fault, f"dropped, counted ({key})", None, f"{n} rogue states dropped", ok and still,
                  f"{key} +{got:g}, mode {p.mode}")


def _faulted(s: Session, fault: str, expect: str, t0: float, reason: str, applied: bool = False,
             need_voltage: bool = True) -> Result:
    p = s.probe
    p.wait(lambda: p.safe_time(t0, applied, need_voltage=need_voltage) is not None
           and reason in p.diag.get("sip/supervisor", {}).get("reason", ""), BOUND)
    safe = p.safe_time(t0, applied, need_voltage=need_voltage)
    why = p.diag.get("sip/supervisor", {}).get("reason", "")
    ok = safe is not None and safe < BOUND and reason in why
    return Result(fault, expect, safe, "nothing", ok, f"reason: {why}" if ok else f"mode {p.mode}, reason {why!r}")


def _homed(s: Session) -> Result:
    """After the soft-limit fault: reset, ``home`` back to the centre, then ``start`` runs again."""
    p = s.probe
    fault, expect = "after the soft limit: reset, home, start", "homing to the centre, runs again"
    time.sleep(1.0)  # the cart coasts to rest at 0 V
    steps = [f"reset: {p.trigger('reset')[1]}"]
    ok, text = p.trigger("start")
    steps.append(f"start: {text}")
    if ok:  # the cart came to rest inside the soft limit: nothing to home; stop to try homing all the same
        steps.append(f"stop: {p.trigger('stop')[1]}")
    x0 = p.states[-1][2] if p.states else math.nan
    t0 = time.monotonic()
    homed, text = p.home()
    steps.append(f"home: {text}")
    took = time.monotonic() - t0
    why = p.diag.get("sip/supervisor", {}).get("reason", "")
    x1 = p.states[-1][2] if p.states else math.nan
    runs = homed and p.trigger("start")[0] and p.wait(lambda: p.mode in RUNNING, 5.0)
    detail = f"x {x0:+.3f} m -> {x1:+.4f} m in {took:.1f} s ({why}); " + "; ".join(steps)
    return Result(fault, expect, None, "nothing", bool(homed and "homed" in why and runs),
                  detail + ("; started again" if runs else "; did not start again"))


def _collector(s: Session, group: str, out: list[Result], report: Callable[[Result], None]) -> Callable[[Result], None]:
    """``add(result)`` for a group: tag it, append the session's note of spurious stops, keep and report it."""
    def add(r: Result) -> None:
        r.group = group
        if s.note:
            r.detail, s.note = r.detail + f"; {s.note}", ""
        out.append(r)
        report(r)
    return add


def group_bad_input(workdir: Path, report: Callable[[Result], None]) -> list[Result]:
    """Rogue states and commands, a frozen plant, a falling pendulum: one graph, reset between faults."""
    s = Session(workdir, [0.0, 0.02, 0.0, 0.0])
    p = s.probe
    out: list[Result] = []
    add = _collector(s, "bad_input", out, report)
    try:
        if not s.wait_running():
            add(Result("graph start", "balance", ok=False, detail=f"mode {p.mode}"))
            return out
        time.sleep(0.5)
        _param_changes(s, add)
        add(_dropped(s, "state: wrong joint names", "dropped",
                     lambda: p.publish_state(names=("a", "b"))))
        add(_dropped(s, "state: wrong array lengths", "dropped",
                     lambda: p.publish_state(position=(0.0,))))
        add(_dropped(s, "state: out of order (stamp backwards)", "out_of_order",
                     # older than the last state (a plant tick may be 10 ms late), younger than the timeout
                     lambda: p.publish_state(stamp=time.time() - min(0.1, Session.timeout / 2))))
        add(_dropped(s, "state: late (stamp 1 s old)", "late",
                     lambda: p.publish_state(stamp=time.time() - 1.0)))
        for label, bad in (("NaN", math.nan), ("inf", math.inf)):
            s.ensure_running()
            t0 = p.publish_state(position=(0.0, bad))
            r = _faulted(s, f"state: {label} angle", "fault, 0 V", t0, "non-finite state")
            ok, text = s.resume()
            r.ok, r.detail = r.ok and ok, r.detail + f"; {text}"
            add(r)
        # the plant stops publishing (SIGSTOP), then goes on late
        s.ensure_running()
        t0 = s.signal("plant_sim", signal.SIGSTOP)
        r = _faulted(s, "states stop (plant frozen 0.5 s)", "fault (stale), 0 V", t0, "stale state",
                     need_voltage=False)
        time.sleep(max(0.0, 0.5 - (time.monotonic() - t0)))
        s.signal("plant_sim", signal.SIGCONT)
        ok, text = s.resume()
        r.ok, r.detail = r.ok and ok, r.detail + f"; {text}"
        add(r)
        # a second commander on /sip/voltage
        for label, v in (("NaN", math.nan), ("huge (1e6 V)", 1e6)):
            s.ensure_running()
            t0 = p.open_rogue_command()
            dropped0 = p.value("sip/plant_sim", "dropped")
            for _ in range(20):
                p.rogue_command(v)
                time.sleep(0.005)
            r = _faulted(s, f"command: {label} from a 2nd publisher", "plant 0 V, fault", t0, "publishers",
                         applied=True)
            hi = max((abs(a) for t, a in list(p.applied) if t >= t0), default=0.0)
            seen2 = p.wait(lambda: p.value("sip/plant_sim", "voltage_publishers") >= 2, BOUND)
            d = p.value("sip/plant_sim", "dropped") - dropped0
            p.close_rogue_command()
            back = p.wait(lambda: p.value("sip/plant_sim", "voltage_publishers") == 1, 10.0)
            ok, text = s.resume()
            r.ok = r.ok and seen2 and back and ok and hi <= 10.0
            r.lost = f"20 rogue commands ignored ({d:g} NaN dropped)"
            r.detail += f"; max applied {hi:.2f} V; {text}"
            add(r)
        # the pendulum falls: a large angular pulse, release to swing-up
        s.ensure_running()
        t0 = p.disturb(0.9)
        seen = p.wait(lambda: any(t >= t0 and m == "swing_up" for t, m in list(p.modes)), BOUND)
        t_rel = next((t for t, m in list(p.modes) if t >= t0 and m == "swing_up"), None)
        add(Result("pendulum falls (0.9 rad pulse)", "release to swing_up", None, "nothing", seen,
                   f"swing_up {((t_rel - t0) * 1e3 if t_rel else math.nan):.1f} ms after the pulse"))
        time.sleep(0.5)
    finally:
        exits = s.stop()
    _finish(s, out, exits, report)
    return out


def _finish(s: Session, out: list[Result], exits: dict[str, int], report: Callable[[Result], None],
            recover: bool = False) -> None:
    """The group's common checks: exits, tracebacks, the bag against what was published."""
    logs = s.logs()
    bad = _clean_exits(exits, s.killed)
    tb = _tracebacks(logs)
    sup = "\n".join(v for k, v in logs.items() if k.startswith("supervisor"))
    if s.bag.exists():
        lost, bag_ok = _bag_loss(s.bag, s.probe.states, recover=recover)
    else:
        lost, bag_ok = "no bag", False
    stats = s.plant_stats()
    if stats and not recover and bag_ok:
        from msg_adapters.bag import topic_counts

        n_bag = topic_counts(s.bag).get("/sip/joint_states", 0) - s.probe.rogue_states
        d = stats["published"] - n_bag
        lost = (f"bag: {d} of {stats['published']} states missing" if d >= 0 else
                f"bag: {-d} state(s) more than the plant's {stats['published']}")
        bag_ok = abs(stats["published"] - n_bag) <= max(1, LOSS_BOUND * stats["published"])
    for r in out:
        if r.lost == "nothing":
            r.lost = lost
    r = Result(f"group {out[0].group if out else '?'}: exits, logs, bag", "clean exits, no traceback", None, lost,
               not bad and not tb and bag_ok and (FAULT in sup or not any(x.safe for x in out)),
               "; ".join(bad + [f"traceback in {n}" for n in tb]) or "clean")
    r.group = out[0].group if out else ""
    out.append(r)
    report(r)


def group_kills(workdir: Path, report: Callable[[Result], None]) -> list[Result]:
    """Controller, supervisor, recorder and plant killed in turn; the test restarts the first two."""
    s = Session(workdir, [0.0, 0.02, 0.0, 0.0], {"recorder": {"flush_period": 0.5}})
    p = s.probe
    out: list[Result] = []
    add = _collector(s, "kills", out, report)
    try:
        if not s.wait_running():
            add(Result("graph start", "balance", ok=False, detail=f"mode {p.mode}"))
            return out
        time.sleep(0.5)
        s.ensure_running()
        t0 = s.signal("stabilizer", signal.SIGKILL)
        r = _faulted(s, "stabilizer killed (SIGKILL)", "fault, 0 V", t0, "no command from stabilizer")
        s.restart("stabilizer")
        t1 = time.monotonic()
        up = p.wait(lambda: any(t > t1 for t in p.controller["stabilizer"][-5:]), 60.0)
        ok, text = s.resume(timeout=60.0) if up else (False, "the restarted stabilizer did not answer")
        r.lost = "the stabilizer's answers after the kill"
        r.ok, r.detail = r.ok and ok, r.detail + f"; restarted, {text}"
        add(r)
        # go on at once: a long swing-up on a loaded machine may end beyond the soft limit
        s.ensure_running()
        t0 = s.signal("supervisor", signal.SIGKILL)
        p.wait(lambda: p.first_zero(p.applied, t0) is not None and p.diag.get("sip/plant_sim", {}).get(
            "watchdog") == "True", BOUND)
        tz = p.first_zero(p.applied, t0)
        wd = p.diag.get("sip/plant_sim", {}).get("watchdog") == "True"
        r = Result("supervisor killed (SIGKILL)", "plant watchdog holds 0 V",
                   None if tz is None else tz - t0, "commands after the kill", tz is not None and wd,
                   f"plant watchdog {'on' if wd else 'off'}, trips {p.value('sip/plant_sim', 'watchdog_trips'):g}, "
                   f"plant's longest gap so far {1e3 * p.value('sip/plant_sim', 'longest_gap', math.nan):.0f} ms")
        s.restart("supervisor")  # autostart: it starts again at its first state
        t1 = time.monotonic()
        # The killed supervisor's publisher stays in the graph until its participant's lease ends
        # (about 20 s): until then the plant sees two publishers on /sip/voltage and holds 0 V.
        # And if the held command took the cart beyond the soft limit, autostart is refused.
        p.wait(lambda: any(t > t1 for t, _ in list(p.modes))
               and p.diag.get("sip/plant_sim", {}).get("voltage_publishers") == "1", 60.0)
        if p.mode not in RUNNING:
            s.ensure_running(60.0)
        again = p.wait(lambda: any(t > t1 and m in RUNNING for t, m in list(p.modes))
                       and p.diag.get("sip/plant_sim", {}).get("watchdog") == "False", 60.0)
        r.ok, r.detail = r.ok and again, r.detail + f"; restarted: {p.mode}"
        add(r)
        # the recorder killed: what it flushed is readable, the loss bounded by its flush period
        t0 = s.signal("recorder", signal.SIGKILL)
        t_kill_wall = time.time()
        add(_recorder_loss(s, t0, t_kill_wall, flush=0.5))
        time.sleep(0.2)
        s.ensure_running()
        t0 = s.signal("plant_sim", signal.SIGKILL)
        r = _faulted(s, "plant killed (SIGKILL)", "fault (stale state)", t0, "stale state", need_voltage=False)
        r.lost = "the plant (no actuator left)"
        add(r)
    finally:
        exits = s.stop()
    _finish(s, out, exits, report, recover=True)
    return out


def _recorder_loss(s: Session, t0: float, t_kill_wall: float, flush: float) -> Result:
    from msg_adapters.bag import BagError, read_run

    fault = "recorder killed (SIGKILL)"
    try:
        run = read_run(s.bag, recover=True)
    except BagError as e:
        return Result(fault, "bag readable (recover)", None, "everything", False, str(e))
    if not len(run.t):
        return Result(fault, "bag readable (recover)", None, "everything", False, "no states in the bag")
    gap = t_kill_wall - float(run.t[-1])
    missing, seen = _missing(run.t, s.probe.states)
    ok = gap <= flush + 0.5 and missing <= LOSS_BOUND * seen
    return Result(fault, "bag readable (recover)", None, f"last {gap:.2f} s ({int(gap * 500)} states); "
                  f"flush {flush} s", ok, f"{seen - missing} states readable, {missing} missing before the last flush")


def group_limits(workdir: Path, report: Callable[[Result], None]) -> list[Result]:
    """The cart driven into the soft limit (supervisor) and the hard end stop (plant), two graphs."""
    from sip_plant.params import load_limits

    out: list[Result] = []

    def add(r: Result) -> None:
        r.group = "limits"
        out.append(r)
        report(r)

    # alpha0 = 0.29 rad: the LQR catches it but takes the cart to |x| = 0.38 m, beyond 0.35 m
    s = Session(workdir / "soft", [0.0, 0.29, 0.0, 0.0])
    try:
        p = s.probe
        lim = load_limits().track - 0.05  # the supervisor's default soft limit
        if p.wait(lambda: any(abs(x) > lim for _, _, x in list(p.states)), 90.0):
            t0 = next(t for t, _, x in list(p.states) if abs(x) > lim)
            # the mode may overtake the state on its way to the probe
            t0 = min([t0] + [t for t, m in list(p.modes) if m == FAULT and t > t0 - 0.5])
            add(_faulted(s, "cart beyond the soft limit", "fault, 0 V", t0, "soft limit"))
            out[-1].detail += " (time from the first state beyond it)"
            add(_homed(s))
        else:
            add(Result("cart beyond the soft limit", "fault, 0 V", ok=False, detail="graph did not start"))
        time.sleep(0.5)
    finally:
        exits = s.stop()
    _finish(s, out, exits, report)
    # soft limit beyond the track: the end stop is hit, and the plant reports it
    s = Session(workdir / "hard", [0.0, 0.32, 0.0, 0.0],
                {"supervisor": {"soft_limit": 0.45, "catch_angle": 0.35}})
    n = len(out)
    try:
        p = s.probe
        ok = p.wait(lambda: p.value("sip/plant_sim", "end_stop_hits") >= 1, 90.0)
        hi = max((abs(x) for _, _, x in list(p.states)), default=0.0)
        add(Result("cart into the end stop (soft limit off)", "plant reports end stop", None, "nothing", ok,
                   f"end_stop_hits {p.value('sip/plant_sim', 'end_stop_hits'):g}, max |x| {hi:.3f} m"))
        time.sleep(0.5)
    finally:
        exits = s.stop()
    logs = s.logs()
    if "end stop hit" not in logs.get("plant_sim", ""):
        out[-1].ok, out[-1].detail = False, out[-1].detail + "; not in the plant's log"
    else:
        out[-1].detail += "; logged by the plant"
    sub = out[n:]
    _finish(s, sub, exits, report)
    out[n:] = sub
    return out


# -- faults that need no running graph -------------------------------------------------------------------
NODE_MODULES = {
    "plant_sim": "sip_plant.nodes.plant_sim",
    "stabilizer": "sip_control.nodes.stabilizer",
    "swingup": "sip_control.nodes.swingup",
    "supervisor": "sip_control.nodes.supervisor",
    "recorder": "sip_control.nodes.recorder",
}


def _env() -> dict[str, str]:
    from sip_control.commands.launch import graph_env

    repo = str(Path(__file__).resolve().parent.parent)
    env = graph_env()
    env["PYTHONPATH"] = repo + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def group_config(workdir: Path, report: Callable[[Result], None]) -> list[Result]:
    """Broken params files for every node, a config with a missing or non-physical value."""
    from sip_plant.params import config_path

    workdir.mkdir(parents=True, exist_ok=True)
    env = _env()
    cfg = config_path().read_text()
    files = {
        "params file: malformed YAML": "/**:\n  ros__parameters:\n    model: [1, 2\n",
        "params file: wrong type": None,
        "config: missing model value (Mp)": "\n".join(
            ln for ln in cfg.splitlines() if not ln.strip().startswith("Mp:")) + "\n",
        "config: non-physical value (M = -0.94)": cfg.replace("M: 0.94", "M: -0.94"),
    }
    wrong_type = {"plant_sim": "rate", "stabilizer": "R", "swingup": "law", "supervisor": "state_timeout",
                  "recorder": "flush_period"}
    out: list[Result] = []
    jobs = []
    n_nodes = {}
    for i, (label, text) in enumerate(files.items()):
        # the recorder reads no model: the config cases concern the other four
        nodes = [n for n in NODE_MODULES if n != "recorder" or label.startswith("params")]
        n_nodes[label] = len(nodes)
        for node in nodes:
            if text is None:
                body = cfg + f"{node}:\n  ros__parameters:\n    {wrong_type[node]}: [true, false]\n"
            else:
                body = text
            f = workdir / f"case{i}_{node}.yaml"
            f.write_text(body)
            args = ["--params-file", str(f)]
            if node == "recorder":
                args += ["-p", f"output:={workdir / f'bag_case{i}'}"]
            jobs.append((label, node, NODE_MODULES[node], args))
    # each must exit at once with a message: run them a few at a time
    results: dict[str, list[str]] = {}
    okay: dict[str, bool] = {}
    procs = []
    for label, node, module, args in jobs:
        procs.append((label, node, subprocess.Popen([sys.executable, "-m", module, "--ros-args", *args], cwd=workdir,
                                                    env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                                    text=True)))
        if len(procs) >= 5:
            _collect(procs, results, okay)
            procs = []
    _collect(procs, results, okay)
    for label in files:
        bad = results.get(label, [])
        r = Result(label, "exit 2 with a message, no traceback", None, "nothing (nothing started)",
                   okay.get(label, False), "; ".join(bad) or f"{n_nodes[label]} nodes: exit 2, one line")
        r.group = "config"
        out.append(r)
        report(r)
    return out


def _collect(procs: list, results: dict[str, list[str]], okay: dict[str, bool]) -> None:
    for label, node, proc in procs:
        try:
            text, _ = proc.communicate(timeout=30)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            proc.kill()
            text, _ = proc.communicate()
            rc = None
        good = rc == 2 and "Traceback" not in text and "error" in text.lower()
        okay[label] = okay.get(label, True) and good
        if not good:
            last = (text.strip().splitlines() or [""])[-1][:120]
            results.setdefault(label, []).append(f"{node}: exit {rc}: {last}")


#: (node, {parameter: invalid value}, what the reason must mention)
BAD_CHANGES = (
    ("plant_sim", {"disturbance_kind": "sideways"}, "disturbance_kind"),
    ("plant_sim", {"rate": 1000.0}, "read-only"),
    ("stabilizer", {"R": -1.0}, ""),
    ("stabilizer", {"Q": [1.0, 2.0, 3.0]}, "Q"),
    ("swingup", {"law": "magic"}, ""),
    ("supervisor", {"release_angle": 0.1}, "release_angle"),
    ("supervisor", {"state_timeout": -1.0}, "state_timeout"),
    ("recorder", {"flush_period": 0.5}, "read-only"),
)


def _param_changes(s: Session, add: Callable[[Result], None]) -> None:
    """Invalid changes through ``<node>/set_parameters`` (what ``ros2 param set`` calls), every node.

    Each must be refused with a reason, and the loop go on with the old values.
    """
    p = s.probe
    by_node: dict[str, list[str]] = {n: [] for n in NODE_MODULES}
    for node, values, must in BAD_CHANGES:
        res = p.set_params(node, **values)
        if not res or any(ok_ or not reason or (must and must not in reason) for ok_, reason in res):
            by_node[node].append(f"{values}: {res}")
    time.sleep(0.2)
    still = p.mode == "balance"
    for node, errs in by_node.items():
        n = sum(1 for x, _, _ in BAD_CHANGES if x == node)
        add(Result(f"set_parameters: invalid ({node})", "refused with a reason", None, "nothing (old values kept)",
                   not errs and still and n > 0, "; ".join(errs) or f"{n} refused, mode {p.mode}"))


def group_bags(workdir: Path, report: Callable[[Result], None]) -> list[Result]:
    """Truncated, empty and foreign bags given to ``sip analyze``: a message, exit 1, no traceback."""
    from msg_adapters.bag import BagWriter, string_bytes, write_run_bag

    workdir.mkdir(parents=True, exist_ok=True)
    K = 2000
    t = np.arange(K) * 0.002
    X = np.zeros((K, 4))
    X[:, 1] = 0.02 * np.exp(-t)
    good = write_run_bag(workdir / "good", t, X, np.zeros(K), modes=[(0.0, "balance")])
    cases = {}
    trunc = workdir / "truncated"
    trunc.mkdir()
    for f in good.iterdir():
        data = f.read_bytes()
        (trunc / f.name).write_bytes(data[: len(data) // 2] if f.suffix == ".mcap" else data)
    cases["bag: truncated mcap"] = trunc
    empty = workdir / "empty"
    empty.mkdir()
    cases["bag: empty directory"] = empty
    zero = workdir / "zero"
    zero.mkdir()
    (zero / "zero_0.mcap").write_bytes(b"")
    cases["bag: zero-byte file"] = zero
    other = workdir / "other_type"
    w = BagWriter(other)
    w.add_topic("/sip/joint_states", "std_msgs/msg/String")
    for k in range(10):
        w.write("/sip/joint_states", k * 2_000_000, string_bytes("not a state"))
    w.close()
    cases["bag: another message type"] = other
    out: list[Result] = []
    for label, path in cases.items():
        proc = subprocess.run([sys.executable, "-m", "sip_control.cli", "analyze", str(path)], env=_env(),
                              capture_output=True, text=True, timeout=120)
        text = proc.stdout + proc.stderr
        ok = proc.returncode != 0 and "Traceback" not in text and "sip analyze: error" in text
        last = (proc.stderr.strip().splitlines() or [""])[-1][:100]
        r = Result(label, "message, exit != 0", None, "nothing", ok, f"exit {proc.returncode}: {last}")
        r.group = "bags"
        out.append(r)
        report(r)
    return out


#: name -> scenario group, in the order they run.
GROUPS: dict[str, Callable[[Path, Callable[[Result], None]], list[Result]]] = {
    "bad_input": group_bad_input,
    "kills": group_kills,
    "limits": group_limits,
    "config": group_config,
    "bags": group_bags,
}


def run_groups(names: Iterable[str] | None = None, workdir: Path | None = None,
               report: Callable[[Result], None] | None = None, timeout: float = TIMEOUT,
               rate: float = 500.0) -> list[Result]:
    """Run scenario groups (default: all) and return every result.

    Parameters
    ----------
    names : iterable of str, optional
        Keys of :data:`GROUPS`.
    workdir : Path, optional
        Where logs and bags go (default: a new temporary directory).
    report : callable, optional
        Called with each result as soon as it is known.
    timeout : float
        The nodes' detection timeout (s), see :func:`timeouts`.
    rate : float
        The plant's sample rate (Hz).
    """
    Session.timeout, Session.rate = timeout, rate
    workdir = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="sip_faults_"))
    report = report or (lambda r: None)
    results: list[Result] = []
    for name in names or GROUPS:
        try:
            results += GROUPS[name](workdir / name, report)
        except Exception as e:  # a scenario that breaks is a failure, reported like the others
            r = Result(f"group {name}", "runs", None, "unknown", False, f"{type(e).__name__}: {e}", group=name)
            results.append(r)
            report(r)
    return results
