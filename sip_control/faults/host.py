"""The machine beside the graph: CPU-bound processes that load it, and a probe of whether it stands still.

A loop that misses its 30 ms deadline either ran late itself or ran on a
machine that stood still (a virtual machine whose host does not run its
processors, say): the fault is the right reaction either way, but only the
first is the software's to fix. :func:`start_stall_probe` tells them apart
as ``cyclictest`` (rt-tests) does: a process at a SCHED_FIFO priority above
the loop's wakes every millisecond and notes every wakeup later than
``late``; when the machine stands still, it is late too, whatever else runs.

Run as ``python -m sip_control.faults.host PRIORITY LATE`` it is that probe:
it prints ``scheduling ...`` once, ``late T D`` for every late wakeup
(``T`` the system's monotonic clock, s; ``D`` the time since the previous
wakeup, s) and ``worst D N`` when it ends on SIGTERM. The probe and the
CPU-bound processes end by themselves when the process that started them
is gone.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

#: The command of one CPU-bound process (marked, so that it can be found); it ends when its parent does.
HOG = [sys.executable, "-c", "import os\np = os.getppid()\nwhile os.getppid() == p:\n"
       "    for _ in range(1000000): pass  # sip soak --load"]


def start_hogs(n: int) -> list[subprocess.Popen]:
    """Start ``n`` CPU-bound processes at normal scheduling (stop them with :func:`stop`)."""
    return [subprocess.Popen(HOG, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL) for _ in range(n)]


def start_stall_probe(loop_priority: int = 0, late: float = 0.010) -> subprocess.Popen:
    """Start the stall probe (this module as a process) at a SCHED_FIFO priority well above the loop's (normal
    scheduling where that is not permitted, said in its report); read it with :func:`read_stall_probe`.

    Parameters
    ----------
    loop_priority : int
        The loop's SCHED_FIFO priority (0: normal scheduling). The probe runs at ``loop_priority + 40``, at
        least 50, at most 99, so that neither the loop nor a CPU-bound process can delay it.
    late : float
        A wakeup more than this after the previous one is noted (s).
    """
    priority = min(99, max(50, loop_priority + 40))
    return subprocess.Popen([sys.executable, "-m", __name__, str(priority), repr(late)],
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)


def cpu_seconds(pid: int) -> float | None:
    """Processor time a process has used (s, user + system, all its threads), from ``/proc/<pid>/stat``; None if
    it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime (fields 14, 15)
    except (OSError, ValueError, IndexError):
        return None


@dataclass
class StallReport:
    """What the stall probe saw.

    Attributes
    ----------
    scheduling : str
        ``SCHED_FIFO N``, or why normal scheduling.
    late : list of (float, float)
        Every late wakeup: the monotonic time (s) and the time since the previous wakeup (s).
    worst : float or None
        The longest time between two wakeups (s); None if the probe did not report.
    wakeups : int
    """

    scheduling: str = ""
    late: list[tuple[float, float]] = field(default_factory=list)
    worst: float | None = None
    wakeups: int = 0


def stop(procs: list[subprocess.Popen]) -> None:
    """Terminate processes (SIGTERM, then SIGKILL after 2 s) and reap them."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def read_stall_probe(proc: subprocess.Popen) -> StallReport:
    """Stop the stall probe and parse what it printed."""
    stop([proc])
    r = StallReport()
    for line in (proc.stdout.read() if proc.stdout else "").splitlines():
        word, _, rest = line.partition(" ")
        try:
            if word == "scheduling":
                r.scheduling = rest
            elif word == "late":
                t, d = rest.split()
                r.late.append((float(t), float(d)))
            elif word == "worst":
                w, n = rest.split()
                r.worst, r.wakeups = float(w), int(n)
        except ValueError:
            continue
    return r


def format_stalls(r: StallReport, t0: float) -> str:
    """The stall probe's line ``machine: ...``: its scheduling, its latest wakeup and the first ten late ones, in
    seconds since ``t0`` (the system's monotonic clock)."""
    if r.worst is None:
        return "machine: the stall probe did not report"
    late = "; ".join(f"{t - t0:.1f} s: {1e3 * d:.1f} ms" for t, d in r.late[:10]) + (" ..." if len(r.late) > 10 else "")
    return (f"machine: a {r.scheduling.split(' (')[0]} process waking every 1 ms: latest wakeup {1e3 * r.worst:.1f} "
            f"ms, {len(r.late)} later than 10 ms" + (f" (at {late}; times since the run's start)" if late else "")
            + (f"; {r.scheduling}" if "not permitted" in r.scheduling else ""))


def _probe(priority: int, late: float) -> None:
    """The probe's loop (see the module's docstring)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        print(f"scheduling SCHED_FIFO {priority}", flush=True)
    except (PermissionError, OSError) as e:
        print(f"scheduling normal (SCHED_FIFO {priority} not permitted: {e.strerror}; the probe then measures "
              f"the machine only where nothing else runs)", flush=True)
    done = []
    signal.signal(signal.SIGTERM, lambda *_: done.append(1))
    signal.signal(signal.SIGINT, lambda *_: done.append(1))
    last = time.monotonic()
    worst, n = 0.0, 0
    parent = os.getppid()
    while not done and os.getppid() == parent:  # ends with its parent too
        time.sleep(0.001)
        now = time.monotonic()
        gap = now - last
        if gap > late:
            print(f"late {now:.6f} {gap:.6f}", flush=True)
        worst = max(worst, gap)
        n += 1
        last = now
    print(f"worst {worst:.6f} {n}", flush=True)


if __name__ == "__main__":
    _probe(int(sys.argv[1]), float(sys.argv[2]))
