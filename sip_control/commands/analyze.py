"""``sip analyze BAG``: Tables 3.1-3.4, swing-up, modes and faults of a recorded run."""

from __future__ import annotations

import argparse
import json
import sys

HELP = "metrics (Tables 3.1-3.4), swing-up, modes and faults of a recorded bag; plots as PNG"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="bag directory (the recorder's, or ros2 bag record's; mcap or sqlite3)")
    p.add_argument(
        "--window",
        default="balance",
        help="balance (default: the balance phase from the mode changes), all, "
        "or T0:T1 in seconds from the first state (either side may be empty)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON (SI units)")
    p.add_argument("--plot", metavar="DIR", help="write states.png and control.png into DIR")
    p.add_argument(
        "--recover",
        action="store_true",
        help="read a bag that was not closed or is truncated, up to the damage",
    )


def _fail(msg: str) -> int:
    print(f"sip analyze: error: {msg}", file=sys.stderr)
    return 1


def run(args: argparse.Namespace) -> int:
    from msg_adapters.bag import BagError, read_run
    from sip_control.analysis import analyze_run, parse_window
    from sip_plant.params import ParameterError

    try:
        parse_window(args.window)
    except ValueError as e:
        return _fail(str(e))
    try:
        r = read_run(args.bag, recover=args.recover)
        report = analyze_run(r, args.window)
    except (BagError, ValueError, ParameterError, FileNotFoundError) as e:
        return _fail(str(e))
    if args.plot:
        from sip_control.analysis.plots import plot_run

        try:
            files = plot_run(r, args.plot, (report.metrics.t0, report.metrics.t1))
        except OSError as e:
            return _fail(f"cannot write plots to {args.plot}: {e}")
    if args.json:
        d = report.to_dict()
        if args.plot:
            d["plots"] = [str(f) for f in files]
        print(json.dumps(d, indent=2))
        for w in report.warnings:  # the table lists them itself
            print(f"sip analyze: warning: {w}", file=sys.stderr)
    else:
        print(report.format_table())
        if args.plot:
            print("plots: " + ", ".join(str(f) for f in files))
    return 0
