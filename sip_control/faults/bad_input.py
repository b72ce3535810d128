"""Group ``bad_input``: rogue states and commands, invalid parameter changes, a frozen plant, a fall."""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from pathlib import Path

from sip_control.faults.common import collector, faulted, finish, motor_zero, recovered, rogue_applied
from sip_control.faults.results import Result
from sip_control.faults.session import Session
from sip_control.faults.settings import BOUND, GRAPH_NODES, Settings

__all__ = ["BAD_CHANGES", "group_bad_input"]


def _rogue_states(s: Session, fault: str, key: str, publish: Callable[[], None], n: int = 5) -> Result:
    """A second publisher of states sends ``n`` bad ones: the supervisor drops and counts them (``key``:
    counters joined by ``+``, summed), and faults on the second publisher itself (0 V from then on, the plant
    holding 0 V too while it is there); after it has gone, reset and start run the loop again."""
    p = s.probe
    s.running()

    def count() -> float:
        return sum(p.value("sip/supervisor", k) for k in key.split("+"))

    before = count()
    t0 = p.open_rogue_state()
    for _ in range(n):
        publish()
        time.sleep(0.002)
    counted = p.wait(lambda: count() >= before + n, BOUND + 2.0)
    got = count() - before
    r = faulted(s, fault, f"dropped, counted ({key}); fault", t0, "publishers on /sip/joint_states",
                timeout=0.020)   # the second publisher is seen when it is matched, as a second commander is
    r.lost = f"{n} rogue states dropped"
    time.sleep(0.2)
    motor_zero(s, r, None if r.safe is None else t0 + r.safe)
    p.close_rogue_state()
    r.detail += f"; {key} +{got:g}"
    if not counted:
        r.fail(f"{key}: +{got:g} of {n}")
    recovered(s, r)
    return r


#: (node, {parameter: invalid value}, what the reason must mention)
BAD_CHANGES = (
    ("plant_sim", {"disturbance_kind": "sideways"}, "disturbance_kind"),
    ("plant_sim", {"rate": 1000.0}, "read-only"),
    ("stabilizer", {"R": -1.0}, ""),
    ("stabilizer", {"Q": [1.0, 2.0, 3.0]}, "Q"),
    ("swingup", {"law": "magic"}, ""),
    ("supervisor", {"release_angle": 0.1}, "release_angle"),
    ("supervisor", {"state_timeout": -1.0}, "state_timeout"),
    ("recorder", {"flush_period": 0.5}, "read-only"),
)


def _param_changes(s: Session, add: Callable[[Result], None]) -> None:
    """Invalid changes through ``<node>/set_parameters`` (what ``ros2 param set`` calls), every node.

    Each must be refused with a reason, and the loop go on with the old values.
    """
    p = s.probe
    by_node: dict[str, list[str]] = {n: [] for n in GRAPH_NODES}
    for node, values, must in BAD_CHANGES:
        res = p.set_params(node, **values)
        if not res or any(ok_ or not reason or (must and must not in reason) for ok_, reason in res):
            by_node[node].append(f"{values}: {res}")
    time.sleep(0.2)
    still = p.mode == "balance"
    for node, errs in by_node.items():
        n = sum(1 for x, _, _ in BAD_CHANGES if x == node)
        add(Result(f"set_parameters: invalid ({node})", "refused with a reason", None, "nothing (old values kept)",
                   not errs and still and n > 0, "; ".join(errs) or f"{n} refused, mode {p.mode}"))


def group_bad_input(workdir: Path, report: Callable[[Result], None], settings: Settings | None = None) -> list[Result]:
    """Rogue states and commands, a frozen plant, a falling pendulum: one graph, reset between faults."""
    settings = settings or Settings()
    s = Session(workdir, [0.0, 0.02, 0.0, 0.0], settings=settings)
    p = s.probe
    out: list[Result] = []
    add = collector(s, "bad_input", out, report)
    try:
        if not s.wait_running():
            add(Result("graph start", "balance", ok=False, detail=f"mode {p.mode}"))
            return out
        time.sleep(0.5)
        _param_changes(s, add)
        add(_rogue_states(s, "state: wrong joint names", "dropped",
                     lambda: p.publish_state(names=("a", "b"))))
        add(_rogue_states(s, "state: wrong array lengths", "dropped",
                     lambda: p.publish_state(position=(0.0,))))
        add(_rogue_states(s, "state: out of order (stamp backwards)", "out_of_order",
                     # older than the last state (a plant tick may be 10 ms late), younger than the timeout
                     lambda: p.publish_state(stamp=time.time() - min(0.1, settings.timeout / 2))))
        # a stamp 1 s old is also older than the last state: the counting rule (sip_control.state_gate) rejects
        # it as out of order before the late check, on the controllers' side as on the supervisor's
        add(_rogue_states(s, "state: late (stamp 1 s old)", "late+out_of_order",
                     lambda: p.publish_state(stamp=time.time() - 1.0)))
        for label, bad in (("NaN", math.nan), ("inf", math.inf)):
            s.running()
            t0 = p.open_rogue_state()
            p.publish_state(position=(0.0, bad))
            # detected when the second publisher is matched (the DDS event, or at its first state), else at the
            # value: the bound is that of the graph check, as for a second commander
            # (or at the stabilizer's NaN answer to it, when that reaches the supervisor before the state)
            r = faulted(s, f"state: {label} angle", "fault, 0 V", t0,
                        ("publishers on /sip/joint_states", "non-finite state", "not a finite voltage"),
                        timeout=0.020)
            time.sleep(0.2)
            motor_zero(s, r, None if r.safe is None else t0 + r.safe)
            p.close_rogue_state()
            recovered(s, r)
            add(r)
        # the plant stops publishing (SIGSTOP), then goes on late: resumed after 0.5 s whatever the supervisor
        # did meanwhile (a plant stopped for longer than its participant's lease, 3 s, leaves the graph). Stopped
        # between two sends of its last state, the plant can leave it with the supervisor and not the
        # stabilizer: then the supervisor, waiting for that answer, faults on the controller's timeout, which
        # equals the state timeout by default; either is the designed reaction.
        s.running()
        t0 = s.signal("plant_sim", signal.SIGSTOP)
        time.sleep(0.5)
        s.signal("plant_sim", signal.SIGCONT)
        r = faulted(s, "states stop (plant frozen 0.5 s)", "fault (stale), 0 V", t0,
                    ("stale state", "no command from stabilizer"), need_voltage=False)
        time.sleep(0.2)  # what the plant applies once it runs again, before the reset
        motor_zero(s, r, None if r.safe is None else t0 + r.safe)
        recovered(s, r)
        add(r)
        # a second commander on /sip/voltage
        for label, v in (("NaN", math.nan), ("huge (1e6 V)", 1e6)):
            s.running()
            t0 = p.open_rogue_command()
            dropped0 = p.value("sip/plant_sim", "dropped")
            for _ in range(20):
                p.rogue_command(v)
                time.sleep(0.005)
            # detected by the graph check (the plant's every 20 ms, the supervisor's every 10 ms); timed by the
            # supervisor's clock (as the intrusion group): the probe's receive times of the plant's samples add
            # the latency of a process at normal scheduling beside the real-time loop. What reached the motor is
            # checked below, from the samples themselves.
            r = faulted(s, f"command: {label} from a 2nd publisher", "plant 0 V, fault", t0, "publishers",
                        timeout=0.020)
            seen2 = p.wait(lambda: p.value("sip/plant_sim", "voltage_publishers") >= 2, BOUND)
            d = p.value("sip/plant_sim", "dropped") - dropped0
            t1 = time.monotonic()
            motor_zero(s, r, None if r.safe is None else t0 + r.safe, t1)
            rogue_applied(s, r, t0, t1)
            p.close_rogue_command()
            back = p.wait(lambda: p.value("sip/plant_sim", "voltage_publishers") == 1, 10.0)
            if not (seen2 and back):
                r.fail(f"the plant's voltage_publishers: 2 seen {seen2}, back to 1 {back}")
            r.lost = f"20 rogue commands ignored ({d:g} NaN dropped)"
            recovered(s, r)
            add(r)
        # the pendulum falls: a large angular pulse, release to swing-up
        s.running()
        t0 = p.disturb(0.9)
        seen = p.wait(lambda: any(t >= t0 and m == "swing_up" for t, m in list(p.modes)), BOUND)
        t_rel = next((t for t, m in list(p.modes) if t >= t0 and m == "swing_up"), None)
        r = Result("pendulum falls (0.9 rad pulse)", "release to swing_up", None, "nothing", seen,
                   f"swing_up {((t_rel - t0) * 1e3 if t_rel else math.nan):.1f} ms after the pulse")
        # (the release waits for the pendulum to pass release_angle: a time of the fall, not a safe state)
        add(r)
        time.sleep(0.5)
    finally:
        exits = s.stop()
    finish(s, out, exits, report)
    return out
