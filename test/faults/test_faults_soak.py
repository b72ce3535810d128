"""``sip soak`` for a short run: balances under random pulses, no fault, bounded memory, matching counts."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
from fault_harness import RATE, TIMEOUT
from graph_run import REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.realtime]


def soak(ros_env, workdir, *args: str) -> subprocess.CompletedProcess:
    """``sip soak`` at the fault tests' timeout and scheduling (``fault_harness``) with ``args``."""
    return subprocess.run([sys.executable, "-m", "sip_control.cli", "soak", "--interval", "2", "--rate", str(RATE),
                           "--timeout", str(TIMEOUT), "--rt-priority", "0", "--workdir", str(workdir), *args],
                          cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)},
                          capture_output=True, text=True, timeout=300)


def test_short_soak(ros_env, tmp_path, fault_lines):
    """At the fault tests' timeout and scheduling (``fault_harness``): with the shipped 30 ms under SCHED_FIFO, a
    fresh-clone run of the suite here had a stale-state fault (no state for 32 ms) in this soak."""
    proc = soak(ros_env, tmp_path / "soak", "--duration", "20")
    out = proc.stdout
    fault_lines.extend(["soak (20 s): " + ln for ln in out.splitlines()])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert proc.returncode == 0, out + proc.stderr[-3000:]
    assert "faults seen: none" in out and "soak: PASS" in out
    assert out.count("match") >= 4 and "MISMATCH" not in out
    # balanced: >= 99 % of the run in mode balance, |alpha| within 1 deg plus the largest pulse (from the bag)
    assert re.search(r"^balance: .* ok$", out, re.M), out
    # every node's processor time over the run, and their sum: each node worked, and no more than the cores give
    cpu = {m[1]: float(m[2]) for m in re.finditer(r"^  (\w+) .* cpu +([\d.]+) %$", out, re.M)}
    assert set(cpu) == {"plant_sim", "stabilizer", "swingup", "supervisor", "recorder"}, out
    assert all(c > 0.5 for c in cpu.values()), cpu
    total = float(re.search(r"the graph's processor time: (\d+) % of one core \((\d+) cores\)", out)[1])
    # the machine watched beside the graph (the stall probe of sip_control.faults.host)
    assert re.search(r"^machine: a (SCHED_FIFO 50|normal) process waking every 1 ms: latest wakeup [\d.]+ ms, "
                     r"\d+ later than 10 ms", out, re.M), out
    assert abs(total - sum(cpu.values())) < 3 and total <= 100 * os.cpu_count() + 5, (total, cpu)


def test_soak_beside_cpu_bound_processes(ros_env, tmp_path):
    """``--load 2``: two CPU-bound processes run beside the graph (their processor time printed) and are gone
    when the soak ends, whatever its outcome (not judged here: a short run on a loaded machine)."""
    proc = soak(ros_env, tmp_path / "soak", "--duration", "4", "--load", "2")
    out = proc.stdout
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert re.search(r"^soak: .*; beside 2 CPU-bound processes$", out, re.M), out
    load = re.search(r"^load: (\d+) %, (\d+) % of one core for the CPU-bound processes", out, re.M)
    assert load and all(int(x) >= 10 for x in load.groups()), out
    left = subprocess.run(["pgrep", "-f", "sip soak --load"], capture_output=True, text=True).stdout.split()
    assert left == [], left
