"""Faults injected into the running node graph (real time, 500 Hz): each reaches its designed outcome.

The outcomes are asserted with generous time bounds (``sip_control.faults.BOUND``);
the measured times to the safe state are printed in the terminal summary, not asserted.
"""

from __future__ import annotations

import pytest
from fault_harness import run_and_check

from sip_control.faults import GOAL

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.realtime]


def test_bad_states_commands_parameters_and_a_fall(ros_env, tmp_path, fault_lines):
    results = run_and_check("bad_input", tmp_path, fault_lines)
    by = {r.fault: r for r in results}
    # the designed reactions, one by one
    assert by["state: NaN angle"].safe is not None and by["state: inf angle"].safe is not None
    assert "stale" in by["states stop (plant frozen 0.5 s)"].detail
    for r in results:
        if r.fault.startswith("command:"):
            assert "publishers on /sip/voltage" in r.detail and "max applied" in r.detail
        if r.fault.startswith("set_parameters"):
            assert "refused" in r.detail
    assert all(r.fault.startswith("state:") for r in results if "dropped" in r.expect)
    assert GOAL > 0


def test_killed_nodes(ros_env, tmp_path, fault_lines):
    results = run_and_check("kills", tmp_path, fault_lines)
    by = {r.fault: r for r in results}
    assert "no command from stabilizer" in by["stabilizer killed (SIGKILL)"].detail
    assert "watchdog on" in by["supervisor killed (SIGKILL)"].detail
    assert "missing before the last flush" in by["recorder killed (SIGKILL)"].detail
    assert "stale state" in by["plant killed (SIGKILL)"].detail


def test_track_limits(ros_env, tmp_path, fault_lines):
    results = run_and_check("limits", tmp_path, fault_lines)
    by = {r.fault: r for r in results}
    assert "soft limit" in by["cart beyond the soft limit"].detail
    assert "homed" in by["after the soft limit: reset, home, start"].detail
    assert "logged by the plant" in by["cart into the end stop (soft limit off)"].detail
