"""A session: one node graph started as processes, with a probe, and what it left behind."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from sip_control.faults.probe import Probe
from sip_control.faults.settings import TIMEOUT, Settings, timeouts
from sip_control.supervisor import FAULT, RUNNING

__all__ = ["Session", "clean_exits", "tracebacks"]


#: The reasons of the supervisor's timeout faults (its texts in :mod:`sip_control.nodes.supervisor` and
#: :meth:`sip_control.supervisor.Supervisor.check_stale`). Before an injection, on an overloaded machine
#: (:data:`OVERLOAD`), such a fault is the designed reaction to a loop starved of CPU time (the suite's own
#: graph and its tests on 2 cores), not a wrong one: it is reported with the next scenario and in the summary,
#: and does not fail it; any other spontaneous fault, or this one at a lower load, does.
STARVED = ("stale state", "no command from", "no answer in time")

#: A machine is overloaded when its 1-minute load average exceeds this many times its cores: only then is a
#: spontaneous timeout fault taken for the machine's (reported, not failing); at a lower load it fails the
#: scenario as any other spontaneous fault does, since the loop should then keep its timing.
OVERLOAD = 2.0


class Session:
    """One node graph started as processes, with a probe; see :class:`sip_control.graph.process.Graph`.

    Parameters
    ----------
    workdir : Path
        Logs, the bag and the plant's figures go here.
    initial_state : list of float
        The plant's initial state.
    params : dict
        Extra parameters per node, over :func:`~sip_control.faults.settings.timeouts`.
    record : bool
        Run the recorder (into ``workdir/bag``).
    duration : float
        The plant's run (s of plant time; 0 = until stopped).
    fast : bool
        Apply :func:`~sip_control.faults.settings.timeouts` (else the nodes' own).
    settings : Settings, optional
        The detection timeout of the nodes, the plant's sample rate and the loop's SCHED_FIFO priority
        (default: the defaults).
    watch_only : bool
        The probe subscribes the 500 Hz topics best effort (see :class:`~sip_control.faults.probe.Probe`).
    """

    def __init__(self, workdir: Path, initial_state: list[float], params: dict[str, dict[str, Any]] | None = None,
                 record: bool = True, duration: float = 0.0, fast: bool = True,
                 settings: Settings | None = None, watch_only: bool = False) -> None:
        from sip_control.graph.spec import GraphOptions, commands, ros_args

        self.settings = settings or Settings()
        self.dir = Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.bag = self.dir / "bag"
        self.stats = self.dir / "stats.json"
        # the shipped timeouts are the nodes' own: not passed, so that the run is of the shipped configuration
        extra = timeouts(self.settings.timeout) if fast and self.settings.timeout != TIMEOUT else {}
        for n, v in (params or {}).items():
            extra.setdefault(n, {}).update(v)
        o = GraphOptions(clock="realtime", rate=self.settings.rate, duration=duration,
                         initial_state=list(initial_state), record=record, bag=str(self.bag) if record else None,
                         stats_file=str(self.stats), extra={n: ros_args(v) for n, v in extra.items()})
        self.argvs = commands(o)
        if "plant_sim" in self.argvs:
            self.argvs["plant_sim"] = [_count_probe(a) for a in self.argvs["plant_sim"]]
        self.killed: set[str] = set()
        self.spurious: list[str] = []
        self.pending = 0  # spontaneous faults not yet charged to a scenario
        self.pending_starved = 0  # of which timeout faults (a starved loop, see STARVED)
        self.note = ""
        self.restarted: dict[str, int] = {}
        self.probe = Probe(watch_only=watch_only)
        from sip_control.graph.process import Graph

        self.rt_priority = self.settings.rt_priority
        self.graph = Graph(self.argvs, str(self.dir / "logs"), rt_priority=self.rt_priority)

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
        if p.mode is None and not p.states:
            from sip_control.faults.settings import GraphStartTimeout

            raise GraphStartTimeout(f"graph start: no state and no mode in {timeout:g} s")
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
        from sip_control.graph.process import priority_fn
        from sip_control.graph.spec import graph_env

        k = self.restarted.get(name, 0) + 1
        self.restarted[name] = k
        log = open(self.dir / "logs" / f"{name}.restart{k}.log", "w")
        self.graph._logs.append(log)
        self.graph.procs[name] = subprocess.Popen(self.argvs[name], stdout=log, stderr=subprocess.STDOUT,
                                                  start_new_session=True, env=graph_env(),
                                                  preexec_fn=priority_fn(name, self.rt_priority))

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
        starved = 0
        while time.monotonic() < end:
            # running, and still running half a second later
            if p.mode in RUNNING and not p.wait(lambda: p.mode not in RUNNING, 0.5):
                break
            if p.mode in RUNNING:
                continue
            why, was_starved = self.spontaneous()
            starved += was_starved
            ok, text = self.resume(max(1.0, end - time.monotonic()))
            notes.append(f"{why} -> {text}")
        if notes:
            self.pending += len(notes)
            self.pending_starved += starved
            self.note = (self.note + "; " if self.note else "") + (
                f"{len(notes)} spontaneous fault(s) before the injection: " + "; ".join(notes))
        return self.note

    def spontaneous(self) -> tuple[str, bool]:
        """The supervisor's fault, taken as spontaneous (kept in :attr:`spurious`): its reason, with the load
        average if the machine is overloaded, and whether it is a starved loop's (:data:`STARVED`, overloaded)."""
        why = self.probe.diag.get("sip/supervisor", {}).get("reason", "")
        load = os.getloadavg()[0]
        starved = False
        if load > OVERLOAD * (os.cpu_count() or 1):
            starved = why.startswith(STARVED)
            why += f" (overloaded: load average {load:.1f} on {os.cpu_count()} cores)"
        self.spurious.append(why)
        return why, starved

    def running(self, timeout: float = 60.0) -> bool:
        """Before an injection: True if the loop is running; a spontaneous fault is reset (so that the group goes
        on) and counted against the next scenario (:attr:`pending`, taken by the group's ``add``)."""
        n = self.pending
        self.ensure_running(timeout)
        return self.pending == n and self.probe.mode in RUNNING

    def hold(self, t: float, seconds: float) -> tuple[bool, str]:
        """After a start at ``t``: the mode stays running for ``seconds`` and the applied voltage follows the
        commands (at least a quarter of the plant's samples received in the window, 90 % of them equal to a
        command the supervisor sent in it or just before)."""
        p = self.probe
        t_end = t + seconds
        p.wait(lambda: False, max(0.0, t_end - time.monotonic()))
        modes = [m for tm, m in list(p.modes) if t < tm <= t_end]
        left = [m for m in modes if m not in RUNNING]
        cmds = {v for tv, v in list(p.voltages) if t - 0.1 < tv <= t_end}
        app = [v for ta, v in list(p.applied) if t < ta <= t_end]
        follow = sum(1 for v in app if v in cmds)
        # the probe keeps the last message of each topic only (CONTROL_QOS) and drops the rest when its thread is
        # late: it sees 45-85 % of the plant's samples at load 7 on 2 cores; a quarter is asked for
        need = 0.25 * self.settings.rate * seconds
        ok = not left and p.mode in RUNNING and len(app) >= need and follow >= 0.9 * len(app)
        return ok, (f"held {seconds:g} s: mode {p.mode}{' (left: ' + ','.join(left) + ')' if left else ''}, "
                    f"{follow} of {len(app)} applied samples = a command (need >= {need:.0f}, 90 % following)")

    def recover(self, timeout: float = 20.0) -> tuple[bool, str]:
        """:meth:`resume`, then :meth:`hold` for :data:`~sip_control.faults.settings.RECOVERY_HOLD` s."""
        from sip_control.faults.settings import RECOVERY_HOLD

        ok, text = self.resume(timeout)
        if not ok:
            return False, text
        ok, held = self.hold(time.monotonic(), RECOVERY_HOLD)
        return ok, f"{text}, {held}"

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
        end = time.monotonic() + timeout   # a restarted supervisor may have no state yet for a few seconds
        while time.monotonic() < end:
            ok, text = p.trigger("start")
            if ok or "already running" in text:  # e.g. a restarted supervisor's autostart came first
                ok = True
                break
            if "beyond the soft limit" in text and not homed:
                # the fault left the cart out there (e.g. the plant held a swing-up command until its
                # watchdog tripped): drive it back to the centre first, as an operator would
                homed = p.home()[1] or "home refused"
                continue
            if "reset first" in text:   # faulted again since the reset (e.g. a rogue the graph still shows)
                p.trigger("reset")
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


def clean_exits(exits: dict[str, int], killed: Iterable[str]) -> list[str]:
    """Nodes that did not exit cleanly (other than the ones killed on purpose)."""
    return [f"{n}: exit {s}" for n, s in exits.items() if n not in killed and s not in (0, -signal.SIGINT, 130)]


def tracebacks(logs: dict[str, str]) -> list[str]:
    """Nodes whose log holds a traceback."""
    return [n for n, text in logs.items() if "Traceback" in text]
