"""Group ``kills``: the stabilizer, the supervisor, the recorder and the plant killed in turn."""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sip_control.faults.common import ZERO_V, collector, faulted, finish, motor_zero
from sip_control.faults.results import Result, missing_states
from sip_control.faults.session import Session
from sip_control.faults.settings import BOUND, LOSS_BOUND, Settings
from sip_control.supervisor import RUNNING

__all__ = ["group_kills"]


def group_kills(workdir: Path, report: Callable[[Result], None], settings: Settings | None = None) -> list[Result]:
    """Controller, supervisor, recorder and plant killed in turn; the test restarts the first two."""
    s = Session(workdir, [0.0, 0.02, 0.0, 0.0], {"recorder": {"flush_period": 0.5}}, settings=settings)
    p = s.probe
    out: list[Result] = []
    add = collector(s, "kills", out, report)
    try:
        if not s.wait_running():
            add(Result("graph start", "balance", ok=False, detail=f"mode {p.mode}"))
            return out
        time.sleep(0.5)
        s.running()
        t0 = s.signal("stabilizer", signal.SIGKILL)
        r = faulted(s, "stabilizer killed (SIGKILL)", "fault, 0 V", t0, "no command from stabilizer")
        time.sleep(0.2)
        motor_zero(s, r, None if r.safe is None else t0 + r.safe)
        s.restart("stabilizer")
        t1 = time.monotonic()
        up = p.wait(lambda: any(t > t1 for t in p.controller["stabilizer"][-5:]), 60.0)
        ok, text = s.recover(timeout=60.0) if up else (False, "the restarted stabilizer did not answer")
        r.lost = "the stabilizer's answers after the kill"
        r.detail += f"; restarted, {text}"
        if not ok:
            r.fail("no recovery after the restart, reset and start")
        add(r)
        # go on at once: a long swing-up on a loaded machine may end beyond the soft limit
        s.running()
        t0 = s.signal("supervisor", signal.SIGKILL)
        # 0 V at the motor by the plant's own stamps (its states' effort), not by this probe's receipt
        p.wait(lambda: p.first_stamped_zero(t0, ZERO_V) is not None and p.diag.get("sip/plant_sim", {}).get(
            "watchdog") == "True", BOUND)
        tz = p.first_stamped_zero(t0, ZERO_V)
        wd = p.diag.get("sip/plant_sim", {}).get("watchdog") == "True"
        r = Result("supervisor killed (SIGKILL)", "plant watchdog holds 0 V",
                   None if tz is None else tz - t0, "commands after the kill", tz is not None and wd,
                   f"plant watchdog {'on' if wd else 'off'}, trips {p.value('sip/plant_sim', 'watchdog_trips'):g}, "
                   f"plant's longest gap so far {1e3 * p.value('sip/plant_sim', 'longest_gap', math.nan):.0f} ms")
        r.bound = s.settings.safe_bound(min(s.settings.timeout, 0.2))  # the plant's command_timeout
        if r.safe is not None and r.safe > r.bound:
            r.fail(f"time to 0 V applied {r.safe * 1e3:.1f} ms > {r.bound * 1e3:.0f} ms")
        time.sleep(0.2)
        motor_zero(s, r, tz)
        s.restart("supervisor")  # autostart: it starts again at its first state
        t1 = time.monotonic()
        # The killed supervisor's publisher stays in the graph until its participant's lease ends
        # (about 20 s): until then the plant sees two publishers on /sip/voltage and holds 0 V.
        # And if the held command took the cart beyond the soft limit, autostart is refused.
        p.wait(lambda: any(t > t1 for t, _ in list(p.modes))
               and p.diag.get("sip/plant_sim", {}).get("voltage_publishers") == "1", 60.0)
        how = "autostart"
        if p.mode not in RUNNING:  # the restarted supervisor's autostart refused (cart beyond the soft limit)
            ok, how = s.resume(60.0)
            if not ok:
                r.fail(f"the restarted supervisor did not run: {how}")
        again = p.wait(lambda: any(t > t1 and m in RUNNING for t, m in list(p.modes))
                       and p.diag.get("sip/plant_sim", {}).get("watchdog") == "False", 60.0)
        held_ok, held = s.hold(time.monotonic(), 1.0) if again else (False, "not running")
        r.detail += f"; restarted ({how}): {held}"
        if not (again and held_ok):
            r.fail("no recovery after the restart")
        add(r)
        # the recorder killed: what it flushed is readable, the loss bounded by its flush period
        t0 = s.signal("recorder", signal.SIGKILL)
        t_kill_wall = time.time()
        add(_recorder_loss(s, t0, t_kill_wall, flush=0.5))
        time.sleep(0.2)
        s.running()
        t0 = s.signal("plant_sim", signal.SIGKILL)
        # the plant may die between sending its last state to the supervisor and to the stabilizer: the
        # supervisor then waits for that answer and times out (controller_timeout) rather than on the silence
        r = faulted(s, "plant killed (SIGKILL)", "fault (stale state)", t0, ("stale state", "no command from"),
                    need_voltage=False)
        r.lost = "the plant (no actuator left)"
        r.applied = "no actuator left"
        add(r)
    finally:
        exits = s.stop()
    finish(s, out, exits, report, recover=True)
    return out


def _recorder_loss(s: Session, t0: float, t_kill_wall: float, flush: float) -> Result:
    """After the recorder's SIGKILL: what it flushed is readable, the loss bounded by its flush period."""
    from msg_adapters.bag import BagError, read_run

    fault = "recorder killed (SIGKILL)"
    try:
        run = read_run(s.bag, recover=True)
    except BagError as e:
        return Result(fault, "bag readable (recover)", None, "everything", False, str(e))
    if not len(run.t):
        return Result(fault, "bag readable (recover)", None, "everything", False, "no states in the bag")
    gap = t_kill_wall - float(run.t[-1])
    missing, seen = missing_states(run.t, s.probe.states)
    # published before the kill (the probe's independent count of the plant's states received before it) minus
    # what the bag recovered of them: at most what arrives in one flush period
    before = [st for t, st, _ in list(s.probe.states) if t < t0]
    got = int(np.count_nonzero(np.asarray(run.t) <= (before[-1] + 1e-6))) if before else 0
    loss, bound = len(before) - got, s.settings.rate * flush
    r = Result(fault, "bag readable (recover)", None, f"{loss} of {len(before)} states published before the kill "
               f"(last {gap:.2f} s); flush {flush} s", missing <= LOSS_BOUND * seen and loss <= bound,
               f"{seen - missing} states readable, {missing} missing before the last flush; loss {loss} "
               f"<= rate x flush {bound:g}")
    if loss > bound:
        r.fail(f"lost {loss} states published before the kill > {bound:g}")
    return r
