"""The suite's own arithmetic: result lines, the summary against the goal, the bag comparison."""

from __future__ import annotations

import numpy as np

from sip_control.faults import GOAL, Result, format_result, missing_states, summary


def test_line_and_summary():
    a = Result("state: NaN angle", "fault, 0 V", 0.004, "nothing", True)
    b = Result("plant killed", "fault", 0.2, "the plant", False, "mode balance")
    line = format_result(a)
    assert "state: NaN angle" in line and "4.0 ms" in line and line.split()[-1] == "PASS"
    assert "FAIL" in format_result(b) and "(mode balance)" in format_result(b)
    text = summary([a, b])
    assert text.startswith("1 of 2 faults") and "200.0 ms (plant killed)" in text and "NOT met" in text
    assert "met" in summary([a]) and "NOT" not in summary([a]) and 0.004 < GOAL


def test_missing_states_are_found_by_stamp():
    t = 1.7e9 + np.arange(100) * 0.002
    probe = [(0.0, float(s), 0.0) for s in t]
    assert missing_states(t, probe) == (0, 100)
    assert missing_states(np.delete(t, [10, 50]), probe) == (2, 100)
    # states after the bag's last one (the unflushed tail of a killed recorder) are not counted here
    assert missing_states(t[:60], probe) == (0, 60)


def test_a_spontaneous_fault_fails_the_next_scenario_unless_it_is_a_timeout():
    from types import SimpleNamespace

    from sip_control.faults.common import collector

    s = SimpleNamespace(pending=0, pending_starved=0, note="")
    out: list[Result] = []
    add = collector(s, "g", out, lambda r: None)
    s.pending, s.pending_starved = 1, 1      # a stale-state fault of a starved loop: reported, not failing
    add(Result("a", "fault", 0.01, "nothing", True))
    s.pending, s.pending_starved = 2, 1      # and one other spontaneous fault: fails
    add(Result("b", "fault", 0.01, "nothing", True))
    add(Result("c", "fault", 0.01, "nothing", True))   # charged once only
    assert [r.ok for r in out] == [True, False, True]
    assert (out[0].spontaneous, out[0].starved) == (1, 1) and "1 timeout" in format_result(out[0])
    assert "not a timeout" in out[1].detail and out[2].spontaneous == 0
    assert "timeout faults of a starved loop before injections: 2" in summary(out)


def test_the_timeout_reasons_are_the_supervisors():
    """The texts STARVED matches are those the supervisor writes (a change of wording would fail every run)."""
    from pathlib import Path

    from sip_control.faults.session import STARVED

    src = (Path(__file__).parents[2] / "sip_control" / "supervisor.py").read_text() + (
        Path(__file__).parents[2] / "sip_control" / "nodes" / "supervisor.py").read_text()
    for reason in STARVED:
        assert f'"{reason}' in src or f"f\"{reason}" in src, reason


def _motor(applied: list[float], sent: list[float]) -> Result:
    """``motor_zero`` on a made-up record: commands ``sent`` before the safe state at t = 1, then the plant's
    ``applied`` samples stamped after it (one per 2 ms, as its states carry them), the cart at the centre."""
    from types import SimpleNamespace

    from sip_control.faults.common import motor_zero
    from sip_control.faults.settings import Settings

    probe = SimpleNamespace(voltages=[(0.9 + 0.001 * i, v) for i, v in enumerate(sent)],
                            stamped_applied=[(1.001 + 0.002 * i, v, 0.0) for i, v in enumerate(applied)])
    s = SimpleNamespace(probe=probe, settings=Settings())
    r = Result("f", "fault, 0 V", 0.005, "nothing", True)
    r.bound = s.settings.safe_bound(0.020)
    motor_zero(s, r, 1.0, 2.0)
    return r


def test_the_motor_check_judges_the_samples_in_the_plants_order():
    # earlier commands in flight, then 0 V for good: passes, however late the probe received them
    assert _motor([0.3, -0.29, 0.0, 0.0, 0.0], [0.3, -0.29]).ok
    # a non-zero sample after the first 0 V fails, even a command sent before the safe state
    r = _motor([0.3, 0.0, 0.3, 0.0], [0.3])
    assert not r.ok and "not 0 V after the safe state" in r.detail and r.motor  # a wrong voltage: never excused
    # before the first 0 V, a voltage the supervisor never sent fails
    r = _motor([7.77, 0.0], [0.3])
    assert not r.ok and "never sent by the supervisor" in r.detail and r.motor
    # no 0 V at all fails
    r = _motor([0.3, 0.3], [0.3])
    assert not r.ok and r.motor == ["the motor never got 0 V after the safe state"]
    # more earlier commands than the bound (safe-state bound in plant samples + the amplifier's delay) fail,
    # as a timing failure (the safe state came late), not a wrong voltage
    r = _motor([0.3] * 40 + [0.0], [0.3])
    assert not r.ok and "before the first 0 V" in r.detail and not r.motor
    # no sample after the safe state (the probe's loss): a failure, not a wrong voltage
    r = _motor([], [0.3])
    assert not r.ok and not r.motor
    assert _motor([0.3] * 20 + [0.0], [0.3]).ok
