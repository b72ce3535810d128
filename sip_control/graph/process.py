"""Running the graph of :mod:`sip_control.graph.spec` as processes, and stopping it cleanly.

Each node runs as ``python -m <module> --ros-args ...`` in its own session.
SIGINT or SIGTERM to the caller is forwarded: the plant, the controllers and
the supervisor are stopped first, the recorder last so that the bag holds
everything, each with SIGINT, then SIGTERM and SIGKILL if it does not exit.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sip_control.defaults import TIMEOUT
from sip_control.graph.spec import LOOP, GraphOptions, commands, graph_env

__all__ = ["Graph", "priority_fn", "run_graph", "teardown_cut"]

#: Frames of :func:`msg_adapters.ros.runtime.spin_node`'s teardown in which the middleware has been seen to hang.
_TEARDOWN_CALLS = ("destroy_node", "try_shutdown", "shutdown")


def teardown_cut(log: str) -> bool:
    """Whether a node's log shows its teardown cut short by the bound of :mod:`msg_adapters.ros.runtime`.

    The run was over (no traceback) and the middleware's destruction of the node hung: either the
    bound's watcher said so (the node then exits with its run's status), or, the hang holding the
    interpreter's lock, ``faulthandler`` printed the stacks after its ``Timeout (...)!`` header, the main
    thread in one of the teardown's calls from ``spin_node``, and ended the process with status 1.
    """
    if "Traceback" in log:
        return False
    if "teardown: not over after" in log:
        return True
    i = log.rfind("Timeout (")
    tail = log[i:] if i >= 0 else ""
    return "in spin_node\n" in tail and any(f" in {f}\n" in tail for f in _TEARDOWN_CALLS)


def _fifo(priority: int):
    """A ``preexec_fn``: SCHED_FIFO at ``priority`` for the child and every thread it starts, if permitted."""
    def apply() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass  # not permitted: normal scheduling; the parent reports it
    return apply


def _priority(name: str, rt_priority: int) -> int:
    """SCHED_FIFO priority of node ``name`` (0: normal scheduling) when the loop runs at ``rt_priority``."""
    if not rt_priority:
        return 0
    if name in LOOP:
        return rt_priority
    return max(1, rt_priority - 1) if name == "recorder" else 0


def priority_fn(name: str, rt_priority: int):
    """The ``preexec_fn`` that starts node ``name`` at its priority (None: normal scheduling)."""
    rt = _priority(name, rt_priority)
    return _fifo(rt) if rt else None


#: Characters of a hung node's stack dump echoed to stderr before its SIGKILL.
STACKS_SHOWN = 8000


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
        0: normal scheduling. 1..99: in real time, the nodes of :data:`LOOP` run under
        SCHED_FIFO at this priority (real-time scheduling, ahead of every
        normal process; needs CAP_SYS_NICE or root, else a warning and
        normal scheduling), and the recorder one below it (ahead of normal
        processes, so that it keeps up and the writers never repair its
        gaps, but never ahead of the loop).
    """

    def __init__(self, argvs: dict[str, list[str]], log_dir: str | None = None, rt_priority: int = 0,
                 clock: str = "realtime") -> None:
        if not 0 <= rt_priority <= 99:
            raise ValueError(f"rt_priority must be 0 (off) or 1..99, got {rt_priority}")
        if clock != "realtime":  # lockstep: nothing to keep up with, and its nodes compute flat out
            rt_priority = 0
        self.procs: dict[str, subprocess.Popen] = {}
        refused = []
        self._logs = []
        self._log_paths: dict[str, Path] = {}
        self.cut_teardowns: set[str] = set()   # nodes whose teardown hung and was cut short (see status)
        for name, argv in argvs.items():
            out = None
            if log_dir:
                Path(log_dir).mkdir(parents=True, exist_ok=True)
                out = open(Path(log_dir) / f"{name}.log", "w")
                self._logs.append(out)
                self._log_paths[name] = Path(log_dir) / f"{name}.log"
            self.procs[name] = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT if out else None,
                                                start_new_session=True, env=graph_env(clock),
                                                preexec_fn=priority_fn(name, rt_priority))
            if _priority(name, rt_priority) and os.sched_getscheduler(self.procs[name].pid) != os.SCHED_FIFO:
                refused.append(name)
        if refused:
            print(f"sip: SCHED_FIFO not permitted here: {', '.join(refused)} at normal scheduling; the "
                  f"{TIMEOUT * 1e3:g} ms timeouts may then fault on a loaded host (README, \"Real-time priority\"; "
                  "--rt-priority 0 chooses normal scheduling)", file=sys.stderr)

    def exited(self) -> dict[str, int]:
        """The nodes that have exited, with their status (a cut teardown's 1 counts as 0: :meth:`status`)."""
        return {n: self.status(n) for n, p in self.procs.items() if p.poll() is not None}

    def status(self, name: str) -> int:
        """The exit status of node ``name``; 0 for a 1 from faulthandler after a clean run whose teardown hung
        in the middleware (:func:`teardown_cut`; the node is then in :attr:`cut_teardowns`)."""
        code = self.procs[name].returncode
        if code == 1 and name in self._log_paths:
            with contextlib.suppress(OSError):
                if teardown_cut(self._log_paths[name].read_text(errors="replace")):
                    self.cut_teardowns.add(name)
                    return 0
        return code

    def stop(self, timeout: float = 5.0) -> dict[str, int]:
        """Stop every node (recorder last): SIGINT, then SIGTERM, then SIGUSR1 and SIGKILL.

        SIGUSR1 makes a hung node print its threads' stacks to its log
        (:mod:`msg_adapters.ros.runtime`); a process without a handler for it dies of it.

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
        for p in self.procs.values():
            p.wait()
        exits = {n: self.status(n) for n in self.procs}
        self._report_cut_teardowns()
        return exits

    def _report_cut_teardowns(self) -> None:
        """A node whose teardown hung in the middleware exits without it (:mod:`msg_adapters.ros.runtime`):
        said here too, where the user sees it."""
        for n, path in self._log_paths.items():
            with contextlib.suppress(OSError):
                if n in self.cut_teardowns or teardown_cut(path.read_text(errors="replace")):
                    print(f"sip launch: {n}: its teardown hung in the middleware and was cut short "
                          f"(stacks in {path})", file=sys.stderr)

    def _dump_stacks(self, names: list[str]) -> None:
        """Before SIGKILL: SIGUSR1 makes each hung node print its threads' stacks to its log."""
        print(f"sip launch: {', '.join(names)} did not stop on SIGINT and SIGTERM; "
              "the stacks of its threads go to its log, then SIGKILL", file=sys.stderr)
        sizes = {}
        for n in names:
            with contextlib.suppress(OSError):
                sizes[n] = self._log_paths[n].stat().st_size if n in self._log_paths else 0
            with contextlib.suppress(ProcessLookupError):
                self.procs[n].send_signal(signal.SIGUSR1)
        time.sleep(0.5)
        for n in names:  # and to the caller's stderr, where a test or a CI log shows them
            if n in self._log_paths:
                with contextlib.suppress(OSError), open(self._log_paths[n], errors="replace") as fh:
                    fh.seek(sizes.get(n, 0))
                    stacks = fh.read(STACKS_SHOWN).strip()
                    print(f"sip launch: {n}'s stacks ({self._log_paths[n]}):\n{stacks or '(none printed)'}",
                          file=sys.stderr)


#: Wall seconds the graph runs on after a node exits, before it is stopped: the supervisor's
#: reaction to a dead plant (a stale-state fault, within its ``state_timeout``) or the plant's
#: "finished" reaches the recorder and so the bag.
EXIT_GRACE = 1.0


def _wait(seconds: float, stop: dict) -> None:
    deadline = time.monotonic() + seconds
    while stop["sig"] is None and time.monotonic() < deadline:
        time.sleep(0.05)


def stop_supervisor(timeout: float = 2.0) -> None:
    """Call ``/sip/supervisor/stop`` (0 V, idle) from this process; a failure is only reported."""
    try:
        from std_srvs.srv import Trigger

        from msg_adapters.ros.client import GraphClient

        with GraphClient("sip_launch_stop") as c:
            r = c.call(Trigger, "/sip/supervisor/stop", Trigger.Request(), timeout)
        print(f"sip launch: supervisor stop: {r.message}", file=sys.stderr)
    except Exception as e:  # the supervisor's own rule (require_recorder) still stops it
        print(f"sip launch: could not call the supervisor's stop: {e}", file=sys.stderr)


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
        recorder_gone = False
        while stop["sig"] is None:
            ex = graph.exited()
            if "recorder" in ex and not recorder_gone and len(ex) == 1:
                # a dead recorder does not tear control down: the supervisor stops the cart (0 V, idle;
                # its require_recorder), the stop is called here too at once, and the run goes on
                recorder_gone = True
                print(f"sip launch: the recorder exited ({ex['recorder']}): the run is no longer recorded; "
                      "the supervisor stops the cart, the graph runs on", file=sys.stderr)
                stop_supervisor()
            ex = {n: v for n, v in ex.items() if not (recorder_gone and n == "recorder")}
            if ex:
                early = {n: s for n, s in ex.items() if n not in ("plant_sim", "plant_bridge") or s != 0}
                if early:
                    print(f"sip launch: {', '.join(early)} exited; the others run on {EXIT_GRACE:.1f} s "
                          "(the supervisor's reaction reaches the bag), then stop", file=sys.stderr)
                _wait(EXIT_GRACE, stop)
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
    if recorder_gone:
        early = dict(early or {}, recorder=exits.get("recorder", 1))  # not recorded to the end: status 1
    status = 1 if (early or bad) else 0
    if early:
        print(f"sip launch: stopped early: {early}", file=sys.stderr)
    if bad:
        print(f"sip launch: nodes with a failing exit status: {bad}", file=sys.stderr)
    return status, exits, stats


