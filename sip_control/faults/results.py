"""The outcome of one injected fault, its line, the closing summary, and the bag against the probe."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sip_control.faults.settings import GOAL, LOSS_BOUND, Settings

__all__ = ["Result", "format_result", "summary", "missing_states", "bag_loss"]


@dataclass
class Result:
    """The outcome of one injected fault.

    Attributes
    ----------
    fault : str
        What was injected.
    expect : str
        The designed reaction.
    safe : float or None
        Time from the injection to the safe state (s); None when the fault
        needs no safe state (a dropped message) or it was not reached.
    lost : str
        What was lost (from the bag and the nodes' counters).
    ok : bool
        Whether the designed outcome was observed.
    detail : str
        Evidence, or why it failed.
    bound : float or None
        The asserted bound on :attr:`safe` (s), see :meth:`Settings.safe_bound`.
    applied : str
        What reached the motor (``/sip/applied_voltage``): the figures and their bound.
    spontaneous : int
        Faults the loop made by itself before this injection (each fails the scenario, but a timeout).
    starved : int
        Of these, the timeout faults on an overloaded machine (``sip_control.faults.session.STARVED``):
        reported, not failing.
    motor : list of str
        The failures that are a wrong voltage at the motor (``fail(why, motor=True)``): a sample not 0 V
        after the safe state, no 0 V at all, more than one rogue sample. The tests never excuse these.
    """

    fault: str
    expect: str
    safe: float | None = None
    lost: str = "nothing"
    ok: bool = False
    detail: str = ""
    group: str = ""
    bound: float | None = None
    applied: str = ""
    spontaneous: int = 0
    starved: int = 0
    motor: list[str] = field(default_factory=list)

    def fail(self, why: str, motor: bool = False) -> None:
        """Mark the scenario failed with a reason (kept with the others); ``motor``: the reason is a wrong
        voltage that reached the motor (kept in :attr:`motor` too)."""
        self.ok = False
        if motor:
            self.motor.append(why)
        self.detail = f"{self.detail}; FAILED: {why}" if self.detail else f"FAILED: {why}"


def format_result(r: Result) -> str:
    """One line: fault, time to safe state, what was lost, PASS or FAIL."""
    t = "-" if r.safe is None else f"{r.safe * 1e3:.1f} ms"
    b = "" if r.bound is None else f" <= {r.bound * 1e3:.0f} ms"
    a = f"  applied: {r.applied}" if r.applied else ""
    sp = (f"  spontaneous faults before: {r.spontaneous} ({r.starved} timeout)" if r.spontaneous else "")
    return (f"{r.fault:<38} {r.expect:<34} safe: {t:>9}{b}  lost: {r.lost:<40} {'PASS' if r.ok else 'FAIL'}"
            + a + sp + (f"  ({r.detail})" if r.detail else ""))


def summary(results: list[Result], settings: Settings | None = None) -> str:
    """The closing lines: passes, and the worst time to a safe state against :data:`GOAL`.

    ``settings`` are those the results were obtained with (default: the defaults).
    """
    settings = settings or Settings()
    n_ok = sum(r.ok for r in results)
    timed = [r for r in results if r.safe is not None]
    lines = [f"{n_ok} of {len(results)} faults handled as designed"]
    starved = sum(r.starved for r in results)
    if starved:
        lines.append(f"timeout faults of a starved loop before injections: {starved} (reported, not failing; "
                     f"load average {os.getloadavg()[0]:.1f})")
    if timed:
        worst = max(timed, key=lambda r: r.safe)
        met = "met" if worst.safe < GOAL else "NOT met"
        sched = f"SCHED_FIFO {settings.rt_priority}" if settings.rt_priority else "normal scheduling"
        lines.append(f"worst time to safe state: {worst.safe * 1e3:.1f} ms ({worst.fault}) at "
                     f"{settings.rate:g} Hz, timeouts {settings.timeout:g} s, {sched}; "
                     f"goal {GOAL * 1e3:.0f} ms at 500 Hz: {met}; load average {os.getloadavg()[0]:.1f}")
    return "\n".join(lines)


def missing_states(run_t: np.ndarray, probe_states: list[tuple[float, float, float]]) -> tuple[int, int]:
    """Plant states the probe received within the bag's span that the bag lacks: (missing, seen)."""
    bag = np.unique(np.asarray(run_t, dtype=float))
    if not len(bag):
        return 0, 0
    seen = np.unique([st for _, st, _ in list(probe_states)])
    seen = seen[(seen >= bag[0] - 1e-6) & (seen <= bag[-1] + 1e-6)]
    if not len(seen):
        return 0, 0
    i = np.clip(np.searchsorted(bag, seen), 1, len(bag) - 1)
    nearest = np.minimum(np.abs(bag[i] - seen), np.abs(bag[i - 1] - seen))
    return int(np.count_nonzero(nearest > 1e-6)), len(seen)  # stamps as float s: 1 us tolerance


def bag_loss(bag: Path, probe_states: list[tuple[float, float, float]], recover: bool = False) -> tuple[str, bool]:
    """Compare the bag's plant states with those the probe received; (text, ok)."""
    from msg_adapters.bag import BagError, read_run

    try:
        run = read_run(bag, recover=recover)
    except BagError as e:
        return f"bag unreadable: {e}", False
    if not len(run.t) or not probe_states:
        return "no states recorded", False
    missing, seen = missing_states(run.t, probe_states)
    return f"bag: {missing} of {seen} states missing", missing <= LOSS_BOUND * seen
