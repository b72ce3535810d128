"""Faults injected into the running node graph (real time, 500 Hz): one test per scenario.

Each group starts one graph and runs its scenarios in turn (once per module); each test asserts one
scenario's outcome as the harness judged it: the designed reaction, what reached the motor
(``/sip/applied_voltage``: 0 V from the safe state on, no rogue sample), the time to the safe
state below the detection timeout plus two periods plus ``sip_control.faults.MARGIN``, the recovery after
reset and start (running 1 s with the applied voltage following the commands), and no spontaneous fault
before the injection but the timeout faults of an overloaded machine (``sip_control.faults.session.STARVED``,
reported in the line and the summary). The lines are printed in the terminal summary.
"""

from __future__ import annotations

import pytest
from fault_harness import SCENARIOS, check

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.realtime]

#: Scenarios whose timing bounds this 2-core machine has not met in every run of the whole suite (each failed
#: in at least one full run while the suite's own graphs loaded both cores: a time to safe state over its
#: bound, one late sample seen by the probe). They run and report every time, never rerun; a failure of theirs
#: is an xfail with its line only when the machine denied the loop its time during the group (the stall probe
#: woke late, or the load average was above OVERLOAD times the cores: ``fault_harness.starved``), and a wrong
#: voltage at the motor (a sample not 0 V after the safe state, any rogue sample) fails them always.
#: Removed once their cause was found and fixed: "supervisor killed" and "plant killed" for a spontaneous fault
#: after the supervisor's restart (answers to states it never counted taken for its first states' answers; a
#: start before it heard the swing-up), "states stop" for the other detection reason, accepted since.
FRAGILE = {
    "pendulum falls (0.9 rad pulse)": "the release to swing-up not seen by the probe in one run",
    "stabilizer killed (SIGKILL)": "time to safe state over its bound under load (279 ms > 274 ms seen); the "
                                   "probe received no applied sample in its 1 s hold once (the bag has them)",
    "cart beyond the soft limit": "time to safe state 566 ms > 24 ms once in a full suite run (the probe's "
                                  "fault mode came late)",
    "plant killed (SIGKILL)": "time to safe state near its bound under load (257 ms of 274 ms seen); once the "
                              "fault came 2.26 s after the kill, naming 0.26 s without a state: the supervisor "
                              "had taken no state for about 2 s after the kill (a stall, cause not found)",
}


def _check(group: str, fault: str, tmp_path_factory, fault_lines):
    return check(group, fault, tmp_path_factory.getbasetemp() / "faults", fault_lines, FRAGILE.get(fault))


@pytest.mark.parametrize("fault", SCENARIOS["bad_input"])
def test_bad_input(fault, ros_env_module, tmp_path_factory, fault_lines):
    r = _check("bad_input", fault, tmp_path_factory, fault_lines)
    if fault.startswith("command:"):
        assert "rogue sample(s) applied" in r.applied
    if fault.startswith(("state: NaN", "state: inf", "states stop", "command:")):
        assert r.safe is not None and r.safe <= r.bound


@pytest.mark.parametrize("fault", SCENARIOS["intrusion"])
def test_intrusion(fault, ros_env_module, tmp_path_factory, fault_lines):
    r = _check("intrusion", fault, tmp_path_factory, fault_lines)
    if fault.startswith("rogue"):
        assert r.applied.startswith("0 samples of the rogue")
    if fault.startswith(("rogue 7.77 V on /sip/voltage", "rogue 7.77 V on /sip/stabilizer", "fake", "a state")):
        assert r.safe is not None and r.safe <= r.bound


@pytest.mark.parametrize("fault", SCENARIOS["kills"])
def test_kills(fault, ros_env_module, tmp_path_factory, fault_lines):
    r = _check("kills", fault, tmp_path_factory, fault_lines)
    if fault in ("stabilizer killed (SIGKILL)", "supervisor killed (SIGKILL)", "plant killed (SIGKILL)"):
        assert r.safe is not None and r.safe <= r.bound


@pytest.mark.parametrize("fault", SCENARIOS["limits"])
def test_limits(fault, ros_env_module, tmp_path_factory, fault_lines):
    r = _check("limits", fault, tmp_path_factory, fault_lines)
    if fault == "cart beyond the soft limit":
        assert r.safe is not None and r.safe <= r.bound
