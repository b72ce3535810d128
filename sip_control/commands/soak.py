"""``sip soak``: the full system balances for a long run in real time under random disturbances.

The graph of ``sip launch`` (plant in real time, stabilizer, swing-up,
supervisor, recorder) runs for ``--duration`` seconds of plant time with the
nodes' own timeouts (or ``--timeout``, as ``sip faults``; ``--rt-priority``
as ``sip launch``); every few seconds (uniform in ``[interval / 2,
3 interval / 2]``) an angular pulse of random sign and size up to
``--amplitude`` goes out on ``/sip/disturbance``. Printed at the end:

- the plant's loop figures (latency from a state to its command, stale
  steps, the longest gap between states);
- the faults seen (the supervisor's ``/sip/mode`` and its ``faults`` count;
  there must be none);
- the machine: every wakeup more than 10 ms late of a process at SCHED_FIFO
  above the loop's that wakes every millisecond
  (:mod:`sip_control.faults.host`): a fault at such an instant came from a
  machine that stood still, not from the loop running late;
- the resident memory (VmRSS) of every node shortly after the start and
  shortly before the end, and its growth against ``--rss-bound``; the
  processor time each node used between the two (% of one core, all its
  threads) and the graph's sum, against the machine's cores;
- the bag's message counts against what was published: the plant's states
  (its stats file) against ``/sip/joint_states``, the pulses sent against
  ``/sip/disturbance`` and against those the plant applied, the commands the
  plant received against ``/sip/voltage``.

The soak's own probe (the mode, the pulses) watches the 500 Hz topics best
effort, as a viewer does: everything is judged from the bag and the plant's
figures, and a probe starved by a busy machine cannot make the loop's
writers resend.

``--load N`` runs N CPU-bound processes beside the graph for the whole soak
(their processor time is printed), the test of a lab host with other work
on it.

Exit 0 only if there was no fault, no node grew beyond the bound, the counts
match and every node exited cleanly.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import sys
import time
from pathlib import Path

from sip_control.commands._progress import Progress, add_quiet
from sip_control.commands._units import add_rt_priority, quantity, whole_number

HELP = "long real-time run with random disturbances: faults, node memory growth, bag counts"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=quantity("time", gt=0), default=600.0,
                        help="plant time to run, s (default 600)")
    parser.add_argument("--interval", type=quantity("time", gt=0), default=3.0,
                        help="mean time between disturbances, s (default 3)")
    parser.add_argument("--amplitude", type=quantity("angle", gt=0, le=math.pi / 4), default=math.radians(1.5),
                        help="largest angular pulse, rad, or suffixed: 1.5deg (default 1.5deg = 0.026 rad, as the "
                             "dissertation's 3.5.3)")
    parser.add_argument("--rss-bound", type=float, default=20.0,
                        help="allowed growth of each node's resident memory, MiB (default 20)")
    parser.add_argument("--rate", type=quantity("frequency", gt=0, le=5000), default=500.0,
                        help="the plant's sample rate, Hz (default 500)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the disturbances (default 1)")
    parser.add_argument("--timeout", type=quantity("time", gt=0, le=10), default=None,
                        help="the nodes' detection timeouts, as sip faults --timeout (default: the nodes' own)")
    add_rt_priority(parser)
    parser.add_argument("--load", type=whole_number(0, 64, "0..64 processes"), default=0,
                        metavar="N",
                        help="run N CPU-bound processes beside the graph, 0..64 (default 0)")
    parser.add_argument("--workdir", help="logs and the bag go here; WORKDIR/bag must not exist "
                                          "(default: a temporary directory)")
    add_quiet(parser)


def rss_mib(pid: int) -> float | None:
    """Resident memory of a process (MiB), from ``/proc/<pid>/status``; None if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def run(args: argparse.Namespace) -> int:
    """``sip soak``."""
    import tempfile

    from msg_adapters.bag import BagError, topic_counts
    from sip_control.faults import Session, Settings, clean_exits, host, tracebacks
    from sip_control.faults.settings import GraphStartTimeout

    if not (math.isfinite(args.rss_bound) and args.rss_bound > 0):
        print(f"sip soak: error: --rss-bound must be > 0 MiB, got {args.rss_bound}", file=sys.stderr)
        return 2
    if args.workdir and (Path(args.workdir) / "bag").exists():
        print(f"sip soak: error: --workdir: {Path(args.workdir) / 'bag'} exists already; give a new directory",
              file=sys.stderr)
        return 2
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="sip_soak_"))
    rng = random.Random(args.seed)
    stop = {"sig": None}

    def handler(signum: int, _frame: object) -> None:  # a second Ctrl-C must not orphan the nodes
        stop["sig"] = signum

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    fast = args.timeout is not None
    s = Session(work, [0.0, 0.02, 0.0, 0.0], record=True, duration=args.duration, fast=fast,
                settings=Settings(rate=args.rate, rt_priority=args.rt_priority,
                                  **({"timeout": args.timeout} if fast else {})), watch_only=True)
    p = s.probe
    sent = 0
    rss0: dict[str, float] = {}
    rss1: dict[str, float] = {}
    cpu0: tuple[float, dict[str, float]] = (0.0, {})  # (monotonic time, processor seconds per node)
    cpu1: tuple[float, dict[str, float]] = (0.0, {})
    hog0: list[float] = []  # the same for the --load processes
    hog1: list[float] = []
    t_start = time.monotonic()
    bar = Progress(args.duration, "soak", unit="s", quiet=args.quiet)
    hogs = host.start_hogs(args.load)
    stall_probe = host.start_stall_probe(args.rt_priority)
    try:
        try:
            if not s.wait_running(timeout=120.0):
                print(f"sip soak: error: the graph did not reach balance (mode {p.mode})", file=sys.stderr)
        except GraphStartTimeout as e:
            print(f"sip soak: error: {e} (the nodes' logs: {work / 'logs'})", file=sys.stderr)
            stop["sig"] = "no start"
        t_run = time.monotonic()
        warm = min(10.0, args.duration / 4)
        next_pulse = t_run + rng.uniform(0.5, 1.5) * args.interval
        while s.graph.procs["plant_sim"].poll() is None and stop["sig"] is None:
            now = time.monotonic()
            if not rss0 and now - t_run > warm:
                rss0 = {n: m for n, pid in s.pids.items() if (m := rss_mib(pid)) is not None}
                cpu0 = (now, {n: c for n, pid in s.pids.items() if (c := host.cpu_seconds(pid)) is not None})
                hog0 = [host.cpu_seconds(h.pid) or 0.0 for h in hogs]
            if now >= next_pulse and now - t_run < args.duration - 1.0:
                p.disturb(rng.choice((-1.0, 1.0)) * rng.uniform(0.2, 1.0) * args.amplitude)
                sent += 1
                next_pulse = now + rng.uniform(0.5, 1.5) * args.interval
                bar.note(f"{sent} pulses, mode {p.mode}")
            bar.at(now - t_run)
            if rss0 and now - t_run < args.duration - 0.5:
                rss1 = {n: m for n, pid in s.pids.items() if (m := rss_mib(pid)) is not None}
                cpu1 = (now, {n: c for n, pid in s.pids.items() if (c := host.cpu_seconds(pid)) is not None})
                hog1 = [host.cpu_seconds(h.pid) or 0.0 for h in hogs]
            if now - t_start > args.duration * 3 + 120:
                print("sip soak: error: the plant did not finish in time; stopping", file=sys.stderr)
                break
            time.sleep(0.05)
        time.sleep(1.0)  # the supervisor goes idle on the plant's "finished"; the recorder takes the rest
    finally:
        bar.close()
        exits = s.stop()
        host.stop(hogs)
        stalls = host.read_stall_probe(stall_probe)
        for sig, h in old.items():
            signal.signal(sig, h)
    if stop["sig"] is not None and stop["sig"] != "no start":
        print("sip soak: error: interrupted", file=sys.stderr)
    faults = [(t - t_run, m) for t, m in p.modes if m == "fault"]
    reason = p.diag.get("sip/supervisor", {}).get("reason", "")
    n_faults = p.value("sip/supervisor", "faults")
    stats = s.plant_stats() or {}
    ok = stop["sig"] is None  # an interrupted soak is no pass
    print(f"soak: {stats.get('t', 0.0):.1f} s of plant time at {args.rate:g} Hz, {sent} disturbances "
          f"(up to {math.degrees(args.amplitude):.2f} deg), load average {os.getloadavg()[0]:.1f}; "
          + (f"timeouts {args.timeout:g} s" if fast else "the nodes' own timeouts")
          + (f", SCHED_FIFO {args.rt_priority}" if args.rt_priority else "")
          + (f"; beside {args.load} CPU-bound process{'es' if args.load > 1 else ''}" if args.load else ""))
    print(host.format_stalls(stalls, t_run))
    if hog1 and cpu1[0] > cpu0[0]:
        print("load: " + ", ".join(f"{100 * (b - a) / (cpu1[0] - cpu0[0]):.0f} %"
                                  for a, b in zip(hog0, hog1, strict=True))
              + " of one core for the CPU-bound process" + ("es" if len(hog1) > 1 else "")
              + " over the span of the processor times below")
    if stats.get("samples"):
        from sip_plant.loopstats import format_summary

        print(f"loop: {format_summary(stats)}")
    untagged = stats.get("untagged")
    if untagged is not None:   # the supervisor tags every command but 0 V: the plant refuses none on a healthy run
        ok &= untagged == 0
        print(f"plant: {untagged} command(s) refused as answering none of its recent states (bound 0)  "
              f"{'ok' if untagged == 0 else 'FAIL'}")
    if faults or n_faults:
        ok = False
        print(f"faults seen: {len(faults)} (first at {faults[0][0]:.1f} s: {reason})" if faults else
              f"faults seen: supervisor counted {n_faults:g}")
    else:
        print("faults seen: none")
    print(f"memory (VmRSS, MiB; bound {args.rss_bound:g} MiB growth per node, start after {warm:.0f} s) "
          f"and processor time (% of one core, over the same span; {os.cpu_count()} cores):")
    span = cpu1[0] - cpu0[0]
    total = 0.0
    for n in s.pids:
        a, b = rss0.get(n), rss1.get(n)
        c0, c1 = cpu0[1].get(n), cpu1[1].get(n)
        cpu = f"  cpu {100 * (c1 - c0) / span:5.1f} %" if c0 is not None and c1 is not None and span > 0 else ""
        total += (c1 - c0) / span if cpu else 0.0
        if a is None or b is None:
            ok = False
            print(f"  {n:<11} not measured")
            continue
        grow = b - a
        good = grow <= args.rss_bound
        ok &= good
        print(f"  {n:<11} {a:7.1f} -> {b:7.1f}  growth {grow:+6.1f}  {'ok' if good else 'BEYOND BOUND'}{cpu}")
    if span > 0:
        print(f"  the graph's processor time: {100 * total:.0f} % of one core ({os.cpu_count()} cores)")
    # balance, from the bag: the share of the run in mode balance (from the first balance to the plant's end) and
    # the largest |alpha| in it, against the dissertation's 1 degree balance band plus the largest pulse
    alpha_bound = math.radians(1.0) + args.amplitude
    try:
        from msg_adapters.bag import read_run

        run = read_run(s.bag)
        t_b = next(t for t, m in run.modes if m == "balance")
        edges = [t for t, _ in run.modes] + [float(run.t[-1])]
        in_bal = sum(max(0.0, min(edges[i + 1], run.t[-1]) - max(t, t_b))
                     for i, (t, m) in enumerate(run.modes) if m == "balance")
        share = in_bal / max(1e-9, float(run.t[-1]) - t_b)
        bal = [(tm, m) for tm, m in run.modes]
        import numpy as np

        mode_at = np.searchsorted([t for t, _ in bal], run.t, side="right") - 1
        is_bal = np.array([k >= 0 and bal[k][1] == "balance" for k in mode_at])
        a_max = float(np.max(np.abs(run.X[is_bal, 1]))) if is_bal.any() else math.inf
        good = share >= 0.99 and a_max <= alpha_bound
        print(f"balance: {100 * share:.2f} % of the run after the first catch (bound >= 99 %), max |alpha| "
              f"{math.degrees(a_max):.3f} deg (bound {math.degrees(alpha_bound):.2f} deg)  {'ok' if good else 'FAIL'}")
    except (BagError, StopIteration, IndexError, ValueError) as e:
        good = False
        print(f"balance: not measured ({type(e).__name__}: {e})  FAIL")
    ok &= good
    try:
        counts = topic_counts(s.bag)
    except BagError as e:
        counts = {}
        ok = False
        print(f"bag: {e}")
    rows = [
        ("/sip/joint_states", counts.get("/sip/joint_states", 0), "plant published", stats.get("published")),
        ("/sip/disturbance", counts.get("/sip/disturbance", 0), "sent", sent),
        ("/sip/disturbance", counts.get("/sip/disturbance", 0), "plant applied", stats.get("disturbances")),
        ("/sip/voltage", counts.get("/sip/voltage", 0), "plant received", (stats.get("commands") or 0)
         + (stats.get("dropped") or 0) if stats else None),
    ]
    print(f"bag {s.bag}:")
    for topic, n_bag, what, n_ref in rows:
        good = n_ref is not None and n_bag == n_ref
        ok &= good
        print(f"  {topic:<18} {n_bag:8d} in the bag, {what} {n_ref}  {'match' if good else 'MISMATCH'}")
    bad = clean_exits(exits, ()) + [f"traceback in {n}" for n in tracebacks(s.logs())]
    if bad:
        ok = False
    print(f"nodes: {'; '.join(bad) or 'all exited cleanly'}")
    print(f"soak: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1
