"""The machine beside the graph (``sip_control.faults.host``): CPU-bound processes, and the stall probe that
tells a machine standing still from a loop running late. No ROS."""

from __future__ import annotations

import os
import signal
import time

from sip_control.faults import host


def test_the_stall_probe_sees_a_stall_of_its_own_length():
    """Stopped for 80 ms (SIGSTOP: to the probe, as a machine standing still), it reports one wakeup at least
    that late, at the time of the stop."""
    p = host.start_stall_probe(10)
    time.sleep(0.5)  # its start (the interpreter's import) is over
    t_stop = time.monotonic()
    os.kill(p.pid, signal.SIGSTOP)
    time.sleep(0.08)
    os.kill(p.pid, signal.SIGCONT)
    time.sleep(0.3)
    r = host.read_stall_probe(p)
    assert p.returncode == 0
    assert r.scheduling.startswith(("SCHED_FIFO 50", "normal"))
    assert r.wakeups > 100 and r.worst is not None and r.worst >= 0.08
    stalls = [(t, d) for t, d in r.late if d >= 0.08]
    assert stalls and all(t_stop < t < t_stop + 0.3 for t, _ in stalls), r.late
    line = host.format_stalls(r, t_stop)
    assert line.startswith("machine: a ") and "later than 10 ms (at 0." in line, line


def test_a_probe_that_did_not_report_is_said():
    assert host.format_stalls(host.StallReport(), 0.0) == "machine: the stall probe did not report"


def test_the_cpu_bound_processes_work_and_are_gone_after_stop():
    hogs = host.start_hogs(2)
    try:
        time.sleep(1.0)
        used = [host.cpu_seconds(h.pid) for h in hogs]
    finally:
        host.stop(hogs)
    assert all(u is not None and u > 0.2 for u in used), used  # two busy processes on a machine of >= 1 core
    assert all(h.returncode is not None for h in hogs)
    assert all(host.cpu_seconds(h.pid) is None for h in hogs)  # reaped: no /proc entry left


def test_the_cpu_bound_processes_and_the_probe_end_with_their_parent():
    """A soak killed by SIGKILL leaves nothing running: its hogs and its probe end by themselves."""
    import subprocess
    import sys

    code = ("import sys, time\nfrom sip_control.faults import host\nhogs = host.start_hogs(1)\n"
            "probe = host.start_stall_probe(10)\nprint(hogs[0].pid, probe.pid, flush=True)\ntime.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids = [int(x) for x in parent.stdout.readline().split()]
    time.sleep(0.5)
    assert all(host.cpu_seconds(pid) is not None for pid in pids)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(_alive(pid) for pid in pids):
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in pids), pids


def _alive(pid: int) -> bool:
    """A process that runs (not gone and not a zombie waiting for its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
