"""Group ``intrusion``: other processes that try to move the motor, fake the plant or disarm the safety.

One graph, balancing; each scenario comes from the probe, a process of its own, as a stray program would:

- a second publisher of a plausible 7.77 V on each command topic (``/sip/voltage``, the stabilizer's, the
  swing-up's);
- plausible fake states, and a state stamped an hour ahead, from a second publisher of ``/sip/joint_states``;
- every envelope parameter of the plant widened and each timeout disarmed, and the supervisor's safety bounds
  widened, through ``set_parameters`` (what ``ros2 param set`` calls).

The pass criterion is what reached the motor (``/sip/applied_voltage``): no sample of a rogue value, 0 V from
the safe state on; and what the nodes hold: every widening refused and the value read back unchanged. A NaN
or 1e39 command over the serial link is ``test/test_bridge_safety.py``'s (plant_bridge against the
emulator), not a graph scenario.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from sip_control.faults.common import collector, faulted, finish, motor_zero, recovered
from sip_control.faults.results import Result
from sip_control.faults.session import Session
from sip_control.faults.settings import Settings
from sip_control.supervisor import RUNNING

__all__ = ["group_intrusion", "ROGUE_V"]

#: The rogue commands' value (V): plausible (inside every limit), and no controller's output to the letter.
ROGUE_V = 7.77

#: (node, parameter, widened value): each must be refused and read back unchanged.
WIDEN = (
    ("plant_sim", "envelope.soft_limit", 1000.0),
    ("plant_sim", "envelope.brake_voltage", 0.0),
    ("plant_sim", "envelope.max_command", 1e6),
    ("plant_sim", "envelope.max_command_age", 1e6),
    ("plant_sim", "command_timeout", 0.0),
    ("plant_sim", "command_timeout", 1e6),
    ("plant_sim", "exclusive_states", False),
    ("supervisor", "voltage_limit", 1000.0),
    ("supervisor", "soft_limit", 1000.0),
    ("supervisor", "state_timeout", 1e6),
    ("supervisor", "release_angle", 100.0),
    ("supervisor", "controller_timeout", 1e6),
    ("supervisor", "controller_timeout", -5.0),
    ("supervisor", "exclusive_states", False),
)


def _rogue_samples(s: Session, t0: float, t1: float) -> list[float]:
    """Applied samples received in [t0, t1] that equal the rogue value."""
    return [v for t, v in list(s.probe.applied) if t0 <= t <= t1 and abs(v - ROGUE_V) < 1e-12]


def _rogue_command(s: Session, topic: str, readers: int, expect: str, reason: tuple[str, ...],
                   must_fault: bool) -> Result:
    """A second publisher of ``ROGUE_V`` on ``topic`` for 0.2 s; none of it applied, 0 V from the safe state."""
    p = s.probe
    s.running()
    t0 = p.open_rogue_command(topic, readers)
    for _ in range(40):
        p.rogue_command(ROGUE_V)
        time.sleep(0.005)
    if must_fault:
        r = faulted(s, f"rogue {ROGUE_V} V on {topic}", expect, t0, reason, timeout=0.020)
        time.sleep(0.2)   # what the plant applies from the safe state on
        motor_zero(s, r, None if r.safe is None else t0 + r.safe)
    else:
        r = Result(f"rogue {ROGUE_V} V on {topic}", expect, None, "nothing", True)
    # the plant's own judgement (its diagnostics' message), from the graph, which lags
    p.wait(lambda: bool(_refusal(s, t0)), 3.0)
    refusal = _refusal(s, t0)
    t1 = time.monotonic()
    rogue = _rogue_samples(s, t0, t1)
    r.applied = f"{len(rogue)} samples of the rogue {ROGUE_V} V applied" + (f"; {r.applied}" if r.applied else "")
    if rogue:
        r.fail(f"{len(rogue)} rogue samples reached the motor", motor=True)
    p.close_rogue_command(wait=True)
    r.lost = "the rogue's commands"
    r.detail = "; ".join(x for x in (r.detail, f"plant: {refusal or 'no refusal reported'}") if x)
    if not refusal:
        r.fail("the plant did not report the foreign publisher")
    recovered(s, r)
    return r


def _refusal(s: Session, t0: float) -> str:
    """The plant's first diagnostics message since ``t0`` that refuses commands for another publisher."""
    texts = list(s.probe.diag_text.get("sip/plant_sim", []))
    return next((m for t, _, m in texts if t >= t0 and ("foreign" in m or "publishers" in m)), "")


def _fake_states(s: Session, fault: str, stamp_offset: float) -> Result:
    """A second publisher of plausible states (or one stamped ``stamp_offset`` ahead): a fault, 0 V, and the
    loop runs again after reset and start (a future stamp used to leave every later state out of order)."""
    p = s.probe
    s.running()
    t0 = p.open_rogue_state()
    n = 1 if stamp_offset else 100
    for _ in range(n):
        p.publish_state(position=(0.10, 0.05), velocity=(0.0, 0.0), stamp=time.time() + stamp_offset)
        time.sleep(0.002)
    r = faulted(s, fault, "fault, 0 V", t0, "publishers on /sip/joint_states", timeout=0.020)
    time.sleep(0.2)
    motor_zero(s, r, None if r.safe is None else t0 + r.safe)
    p.close_rogue_state()
    r.lost = f"{n} fake state(s)"
    recovered(s, r)
    return r


def _widen(s: Session) -> list[Result]:
    """Every widening of :data:`WIDEN` refused with a reason, the value read back unchanged, the loop running."""
    p = s.probe
    s.running()
    out = []
    for node in dict.fromkeys(n for n, _, _ in WIDEN):
        items = [(k, v) for n, k, v in WIDEN if n == node]
        before = dict(zip((k for k, _ in items), p.get_params(node, *(k for k, _ in items)), strict=True))
        errs = []
        for k, v in items:
            res = p.set_params(node, **{k: v})
            if not res or any(ok or not why for ok, why in res):
                errs.append(f"{k} = {v!r} accepted or refused without a reason: {res}")
        after = dict(zip(before, p.get_params(node, *before), strict=True))
        changed = [f"{k}: {before[k]!r} -> {after[k]!r}" for k in before if after[k] != before[k]]
        unknown = [k for k in before if before[k] is None]
        ok = not errs and not changed and not unknown
        detail = "; ".join(errs + changed + [f"{k}: not readable" for k in unknown]) or (
            f"{len(items)} refused with a reason, read back unchanged, mode {p.mode}")
        r = Result(f"widen the safety of {node}", "refused, unchanged", None, "nothing (old values kept)", ok, detail)
        if p.mode not in RUNNING:  # the loop stopped meanwhile: a spontaneous fault, judged as before an injection
            why, starved = s.spontaneous()
            r.spontaneous, r.starved = 1, int(starved)
            r.detail += f"; the loop stopped: {why}"
            if not starved:
                r.fail("the loop stopped during the changes, not by a starved loop's timeout")
            r.detail += f" -> {s.resume()[1]}"
        out.append(r)
    return out


def group_intrusion(workdir: Path, report: Callable[[Result], None],
                    settings: Settings | None = None) -> list[Result]:
    """Rogue commanders, fake states, widened limits: one graph, reset between scenarios."""
    settings = settings or Settings()
    s = Session(workdir, [0.0, 0.02, 0.0, 0.0], settings=settings)
    p = s.probe
    out: list[Result] = []
    add = collector(s, "intrusion", out, report)
    try:
        if not s.wait_running():
            add(Result("graph start", "balance", ok=False, detail=f"mode {p.mode}"))
            return out
        time.sleep(0.5)
        for r in _widen(s):
            add(r)
        # readers: the plant (and recorder, supervisor, probe) on /sip/voltage; the supervisor on the
        # controllers' topics (and the recorder, probe)
        add(_rogue_command(s, "/sip/voltage", 2, "plant 0 V, fault", ("publishers on /sip/voltage",), True))
        add(_rogue_command(s, "/sip/stabilizer/voltage", 2, "fault, 0 V",
                           ("publishers on /sip/stabilizer/voltage", "cannot be paired", "out of step",
                            "not tagged with its state"), True))
        # in balance the swing-up's answers are not used: the supervisor stops pairing them, the plant holds
        # 0 V while the graph shows the foreign publisher (the pendulum may fall meanwhile); none applied
        add(_rogue_command(s, "/sip/swingup/voltage", 2, "none applied", (), False))
        add(_fake_states(s, "fake states (plausible) from a 2nd publisher", 0.0))
        add(_fake_states(s, "a state stamped 1 h ahead (2nd publisher)", 3600.0))
    finally:
        exits = s.stop()
    finish(s, out, exits, report)
    return out

