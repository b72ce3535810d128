"""What the scenario groups on a running graph share: the wait for a safe state, and a group's closing checks."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from sip_control.faults.results import Result, bag_loss
from sip_control.faults.session import Session, clean_exits, tracebacks
from sip_control.faults.settings import BOUND, LOSS_BOUND
from sip_control.supervisor import FAULT

__all__ = ["ZERO_V", "faulted", "motor_zero", "rogue_applied", "collector", "finish"]


#: States the bag may lack for the plant's stop alone (see the group checks).
END_RACE = 2


#: Seconds the safe state's timing waits for the supervisor's diagnostics that carry its own times.
STAMPED_WAIT = 0.5


def faulted(s: Session, fault: str, expect: str, t0: float, reason: str | tuple[str, ...], applied: bool = False,
            need_voltage: bool = True, timeout: float | None = None) -> Result:
    """Wait (up to :data:`BOUND`) for the safe state after an injection at ``t0``, for ``reason`` (a text the
    supervisor's reason contains, or a tuple of texts of which it contains one).

    The time to it is asserted below :meth:`Settings.safe_bound` of ``timeout`` (default: the settings' one).
    """
    p = s.probe
    reasons = (reason,) if isinstance(reason, str) else reason

    def named(why: str) -> bool:
        return any(x in why for x in reasons)

    p.wait(lambda: p.safe_time(t0, applied, need_voltage=need_voltage) is not None
           and named(p.diag.get("sip/supervisor", {}).get("reason", "")), BOUND)
    if not applied:  # the supervisor's own times come with its diagnostics, just after the mode and the 0 V
        p.wait(lambda: p.stamped_safe_time(t0, need_voltage) is not None, STAMPED_WAIT)
    safe = p.safe_time(t0, applied, need_voltage=need_voltage)
    clock = ("the plant's samples as received" if applied else "the supervisor's clock"
             if p.stamped_safe_time(t0, need_voltage) is not None else "the probe's receive times")
    why = p.diag.get("sip/supervisor", {}).get("reason", "")
    ok = safe is not None and named(why)
    r = Result(fault, expect, safe, "nothing", ok,
               f"reason: {why}; timed by {clock}" if ok else f"mode {p.mode}, reason {why!r}")
    r.bound = s.settings.safe_bound(timeout)
    if safe is not None and safe > r.bound:
        r.fail(f"time to safe state {safe * 1e3:.1f} ms > {r.bound * 1e3:.0f} ms")
    return r


def recovered(s: Session, r: Result) -> None:
    """After the fault: reset and start, and the loop runs again (mode and applied voltage, 1 s)."""
    ok, text = s.recover()
    r.detail += f"; {text}"
    if not ok:
        r.fail("no recovery after reset and start")


def motor_zero(s: Session, r: Result, t_from: float | None, t_to: float | None = None) -> None:
    """What reached the motor after the safe state at ``t_from``, up to ``t_to`` (default: now): it goes to
    exactly 0 V, at once, and stays there.

    Judged by the plant's own clock: each of its states carries, in its effort, the force of the voltage it
    applied in the period the state ends ((2.32), solved for the voltage: the probe's ``stamped_applied``),
    stamped when the plant took it. So neither the probe's receive latency (it runs beside a real-time loop
    that can delay it by a tenth of a second) nor the order of two topics decides which samples come after
    the safe state. Before the first 0 V sample, only commands the supervisor sent before its first 0 V
    after the injection are allowed (in flight: in the plant's queue, and the amplifier's
    ``amplifier.delay_samples`` of ``config/sip.yaml``), and at most as many as the plant applies in the
    larger of the scenario's bound on the time to a safe state (``r.bound``) and the plant's hold limit
    (``min(max_command_age, command_timeout)``: how long it applies its last command while none newer comes),
    in plant samples, plus that delay; from the
    first 0 V on, every sample is 0 V (or the plant's own brake toward the centre beyond its soft limit)."""
    p = s.probe
    if t_from is None:
        r.applied = "no safe state"
        r.fail("no safe state to check the motor from")
        return
    t_to = time.monotonic() if t_to is None else t_to
    app = [(t, v, x) for t, v, x in list(p.stamped_applied) if t_from < t <= t_to]
    lim = _voltage_limit()
    # the commands the supervisor sent before its first 0 V after the injection (at t_from - r.safe), in the
    # order received: the probe may receive some of them after the safe state, timed by the supervisor's clock
    sent = list(p.voltages)
    t_inj = t_from - (r.safe or 0.0)
    z = next((i for i, (t, v) in enumerate(sent) if t >= t_inj and v == 0.0), None)
    before = {_close(min(max(v, -lim), lim)) for i, (t, v) in enumerate(sent)
              if (i < z if z is not None else t <= t_from) and math.isfinite(v)}
    delay = _amplifier_delay()
    env = _envelope()
    # the plant holds its last command while no newer one arrives, at most the envelope's hold limit (its reader
    # can stand still for that long when a second writer joins the topic): min(max_command_age, command_timeout)
    hold = min(env.max_command_age, s.settings.timeout, 0.2)
    first_zero = next((i for i, (_, v, _) in enumerate(app) if abs(v) <= ZERO_V), len(app))
    flight = [v for _, v, _ in app[:first_zero] if _close(v) in before]
    allowed = delay + math.ceil(max(r.bound if r.bound is not None else 2 * s.settings.period, hold)
                                / s.settings.period)
    nonzero = [(t, v, _envelope_brake(env, x, v)) for i, (t, v, x) in enumerate(app)
               if abs(v) > ZERO_V and not (i < first_zero and _close(v) in before)]
    braked = [v for _, v, brake in nonzero if brake]
    bad = [(t, v) for t, v, brake in nonzero if not brake]
    hi = max((abs(v) for _, v in bad), default=0.0)
    r.applied = (f"{len(app)} samples after the safe state by the plant's stamps, {len(bad)} not 0 V "
                 f"(max |V| {hi:.3g}; bound {ZERO_V:g})"
                 + (f", {len(braked)} the plant's brake toward the centre" if braked else "")
                 + (f", {len(flight)} in flight before the first 0 V: commands from before (bound {allowed})"
                    if flight else ""))
    if not app:
        r.fail("no applied voltage after the safe state")
    elif first_zero == len(app) and not braked:
        r.fail("the motor never got 0 V after the safe state", motor=True)
    if len(flight) > allowed:
        r.fail(f"{len(flight)} earlier commands applied after the safe state before the first 0 V "
               f"(bound {allowed}: the safe-state bound or the plant's hold limit, the larger, in plant samples, "
               "and the amplifier's delay)")
    if bad:
        sent_at = {_close(v): t for t, v in sent}
        where = ", ".join(f"{v:.3g} V at +{(t - t_from) * 1e3:.0f} ms"
                          + (f" (sent by the supervisor at {(sent_at[_close(v)] - t_from) * 1e3:+.0f} ms)"
                             if _close(v) in sent_at else " (never sent by the supervisor)")
                          for t, v in bad)
        r.fail(f"{len(bad)} applied samples not 0 V after the safe state: {where}", motor=True)


def _close(v: float) -> float:
    """A voltage rounded so that a command and the same voltage recovered from the plant's effort compare
    equal (the recovery through (2.32) costs a few units of the last place; 1e-9 V is far below them)."""
    return round(v, 9)


def _amplifier_delay() -> int:
    """The plant's amplifier delay (samples) as configured in ``config/sip.yaml``."""
    from sip_plant.params import load_amplifier

    return load_amplifier().delay_samples


def _voltage_limit() -> float:
    """The amplifier's saturation (``limits.voltage`` of ``config/sip.yaml``, V)."""
    from sip_plant.params import load_limits

    return load_limits().voltage


def _envelope():
    """The plant's envelope as configured in ``config/sip.yaml`` (:class:`sip_plant.params.EnvelopeParams`)."""
    from sip_plant.params import EnvelopeParams, load_config

    return EnvelopeParams(**load_config().get("envelope", {}))


def _envelope_brake(env, x: float, v: float) -> bool:
    """Whether ``v`` applied with the cart at ``x`` is the plant's envelope ``env`` braking: the cart beyond its
    soft limit and ``v`` toward the centre, never more than the brake voltage."""
    return abs(x) > env.soft_limit - 0.01 and v * x < 0 and abs(v) <= env.brake_voltage + ZERO_V


#: What counts as 0 V applied (V): round-off of a zero command through the plant's arithmetic (seen: 6.5e-24 V),
#: far below any amplifier's resolution (a 16-bit DAC over +-10 V resolves 3e-4 V).
ZERO_V = 1e-9


def rogue_applied(s: Session, r: Result, t0: float, t1: float, limit: float = 10.0) -> None:
    """Between a rogue publisher's creation ``t0`` and its removal ``t1``: the rogue commands (NaN, or a huge
    value clipped to ``limit``) that reached the motor: none (the plant refuses each as it comes, by the writer
    count and, before the count has it, by its answer tag: :class:`sip_plant.commander.AnswerCheck`)."""
    app = [v for t, v in list(s.probe.applied) if t0 <= t <= t1]
    rogue = [v for v in app if not math.isfinite(v) or abs(v) >= limit]
    hi = max((abs(v) for v in rogue), default=0.0)
    r.applied = (f"{len(rogue)} rogue sample(s) applied of {len(app)}, max |V| {hi:.3g} (bound 0 samples)"
                 + (f"; {r.applied}" if r.applied else ""))
    if rogue:
        r.fail(f"{len(rogue)} rogue commands reached the motor", motor=True)


def collector(s: Session, group: str, out: list[Result], report: Callable[[Result], None]) -> Callable[[Result], None]:
    """``add(result)`` for a group: tag it; a spontaneous fault before its injection fails it unless it is a
    timeout (:data:`~sip_control.faults.session.STARVED`, reported); keep and report it."""
    def add(r: Result) -> None:
        r.group = group
        if s.pending:
            r.spontaneous, r.starved = s.pending, s.pending_starved
            s.pending = s.pending_starved = 0
            if r.spontaneous > r.starved:
                r.fail(f"{r.spontaneous - r.starved} spontaneous fault(s) before the injection, not a timeout")
        if s.note:
            r.detail, s.note = r.detail + f"; {s.note}", ""
        out.append(r)
        report(r)
    return add


def finish(s: Session, out: list[Result], exits: dict[str, int], report: Callable[[Result], None],
           recover: bool = False) -> None:
    """The group's common checks: exits, tracebacks, the bag against what was published."""
    logs = s.logs()
    bad = clean_exits(exits, s.killed)
    # a teardown that hung in the middleware after a clean run (sip_control.graph.process.teardown_cut): said
    cut = [f"{n}: teardown cut short (the middleware hung after the run)" for n in sorted(s.graph.cut_teardowns)]
    tb = tracebacks(logs)
    sup = "\n".join(v for k, v in logs.items() if k.startswith("supervisor"))
    if s.bag.exists():
        lost, bag_ok = bag_loss(s.bag, s.probe.states, recover=recover)
    else:
        lost, bag_ok = "no bag", False
    stats = s.plant_stats()
    if stats and not recover and bag_ok:
        from msg_adapters.bag import topic_counts

        n_bag = topic_counts(s.bag).get("/sip/joint_states", 0) - s.probe.rogue_states
        d = stats["published"] - n_bag
        lost = (f"bag: {d} of {stats['published']} states missing" if d >= 0 else
                f"bag: {-d} state(s) more than the plant's {stats['published']}")
        # two at least: the plant's last states, published as the graph stops it, can go with its process
        # (a writer's history ends with it) before any reader has them; seen once, 2 of 921, in a short run
        bag_ok = abs(stats["published"] - n_bag) <= max(END_RACE, LOSS_BOUND * stats["published"])
    for r in out:
        if r.lost == "nothing":
            r.lost = lost
    r = Result(f"group {out[0].group if out else '?'}: exits, logs, bag", "clean exits, no traceback", None, lost,
               not bad and not tb and bag_ok and (FAULT in sup or not any(x.safe for x in out)),
               "; ".join(bad + [f"traceback in {n}" for n in tb] + cut) or "clean")
    r.group = out[0].group if out else ""
    out.append(r)
    report(r)
