"""``sip faults``: inject every fault of the suite into the running graph, one line per fault.

Each line gives the fault, the designed reaction, the measured time from the
injection to the safe state (fault mode and 0 V), what was lost and PASS or
FAIL; the last lines give the count and the worst time to a safe state
against the goal (50 ms at 500 Hz), and whether the machine itself stood
still during the run (:mod:`sip_control.faults.host`: a timing failure at
such a time is the machine's, not the loop's). See :mod:`sip_control.faults` and
``docs/faults.md``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import time
from pathlib import Path

from sip_control.commands._progress import Progress, add_quiet
from sip_control.commands._units import add_rt_priority, quantity

HELP = "fault-injection suite on the running node graph: one line per fault, time to safe state, pass/fail"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from sip_control.faults import GROUPS, TIMEOUT, Settings

    parser.add_argument("--only", nargs="+", choices=list(GROUPS), metavar="GROUP",
                        help=f"run only these groups ({', '.join(GROUPS)})")
    parser.add_argument("--timeout", type=quantity("time", gt=0), default=TIMEOUT,
                        help=f"detection timeout of a silent node (s): the supervisor's controller_timeout and "
                             f"state_timeout, the plant's command_timeout (default {TIMEOUT})")
    parser.add_argument("--rate", type=quantity("frequency", gt=0, le=5000), default=Settings.rate,
                        help=f"the plant's sample rate (Hz, default {Settings.rate:g})")
    add_rt_priority(parser)
    parser.add_argument("--workdir", help="keep logs and bags here, one directory per group that must not exist "
                                          "yet (default: a temporary directory)")
    add_quiet(parser)


def run(args: argparse.Namespace) -> int:
    """``sip faults``."""
    from sip_control.faults import GROUPS, Settings, format_result, host, run_groups, summary

    names = list(args.only or GROUPS)
    if args.workdir:
        taken = [str(Path(args.workdir) / n) for n in names if (Path(args.workdir) / n).exists()]
        if taken:
            print(f"sip faults: error: --workdir: {', '.join(taken)} exists already; give a new directory",
                  file=sys.stderr)
            return 2

    def on_term(_signum: int, _frame: object) -> None:  # stop the graph of the running group, as Ctrl-C does
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    settings = Settings(timeout=args.timeout, rate=args.rate, rt_priority=args.rt_priority)
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="sip_faults_"))
    results = []
    t0 = time.monotonic()
    stall_probe = host.start_stall_probe(args.rt_priority)  # did the machine stand still?
    try:
        with Progress(len(names), "fault groups", unit="groups", quiet=args.quiet) as bar:
            for name in names:  # one group at a time, so that the bar moves on after each
                bar.note(name)
                results += run_groups([name], workdir, lambda r: bar.write(format_result(r)), settings)
                bar.advance()
    finally:
        stalls = host.read_stall_probe(stall_probe)
    print(summary(results, settings))
    print(host.format_stalls(stalls, t0))
    return 0 if results and all(r.ok for r in results) else 1
