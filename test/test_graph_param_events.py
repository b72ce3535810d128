"""Live gain changes are in the bag (``/parameter_events``) and ``sip analyze`` lists them with their times."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import pytest
from graph_run import REPO, finish, launch

from msg_adapters.bag import BagError, read_run


def _sip(env: dict, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sip_control.cli", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=60, env={**env, "PYTHONPATH": str(REPO)})


@pytest.mark.ros
@pytest.mark.slow
def test_two_live_gain_changes_are_listed_by_sip_analyze(ros_env, tmp_path):
    bag = tmp_path / "bag"
    # ended by Ctrl-C after the second change: a fixed --duration ran out before it on a loaded machine
    proc = launch(ros_env, tmp_path, "--duration", "300", "--bag", str(bag))
    deadline = time.monotonic() + 60
    n = 0
    while n < 500 and time.monotonic() < deadline:  # a second of balance recorded (the bag is readable as written)
        time.sleep(0.5)
        try:
            n = len(read_run(bag, recover=True).t)
        except BagError:
            n = 0
    assert n >= 500, "the run did not start"
    for value in ("0.2", "0.15"):
        r = _sip(ros_env, "param", "set", "/stabilizer", "R", value)
        assert r.returncode == 0, r.stdout + r.stderr
        time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    finish(proc, tmp_path, timeout=90)
    run = read_run(bag)
    changes = [(c.node, c.name, c.value) for c in run.param_changes]
    assert changes == [("/stabilizer", "R", 0.2), ("/stabilizer", "R", 0.15)]
    t1, t2 = (c.t for c in run.param_changes)
    assert run.t[0] < t1 < t2 < run.t[-1] and t2 - t1 > 1.0
    out = _sip(ros_env, "analyze", str(bag)).stdout
    listed = re.findall(r"^\s+([\d.]+) s\s+/stabilizer R = ([\d.]+)$", out, re.M)
    assert [v for _, v in listed] == ["0.2", "0.15"], out
    assert abs(float(listed[0][0]) - (t1 - run.t[0])) < 1e-3
