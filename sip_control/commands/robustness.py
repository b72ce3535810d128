"""Swing-up and catch in-process: the nominal table and randomized trials.

``sip swingup-robustness --table`` runs each swing-up law once from hanging
at rest on the nominal plant and prints, per law, the time to catch, the
largest ``|x|`` and ``|Vm|``, and the pendulum's energy at the catch.

``sip swingup-robustness`` (default) runs ``--trials`` randomized trials per
law: the plant's ``M, Mp, lp, Beq, Bp`` each off by up to ``--spread`` from
what the controllers assume, the initial angle in ``pi +- 0.2`` rad, ``x0``
in ``+-0.1`` m, and the controllers seeing encoder counts (cart
2.275e-5 m, pendulum 2 pi / 4096 rad) with the rates from a filtered
difference of the counts, as on the hardware. A trial succeeds when the
supervisor catches the pendulum, the cart never reaches the end stops nor
the supervisor's soft limit, and after a settling time the pendulum stays
within ``+-1`` deg for the holding time. Every failure is printed with its
cause. All trials of all laws run as one batch (one vectorized plant).

The loop is that of the node graph: plant (RK4, 1 ms, end stops,
saturation), controllers sampled at 500 Hz, the supervisor core of
:mod:`sip_control.supervisor` choosing between the swing-up law and the
stabilizer, with its catch rule (``--catch-rule``: ``certified``, the
verified region of :mod:`sip_control.catch`, by default; ``voltage``, the
stabilizer's own command within ``--catch-voltage``). The stabilizer after
the catch is built with the stabilizer node's default weights,
``Q = diag(800, 150, 1, 1)``, ``R = 0.1``.

The trials run as jobs of at most ``--chunk`` trials
(:func:`sip_control.swingup.trials.trial_chunk`, a function of its job),
with a progress line on stderr. ``--engine kernel`` (default) runs each job
in the compiled kernel of :mod:`sip_control.swingup.kernel`, its trials
spread over numba's threads, the jobs one after the other in this process
unless ``--workers`` or ``--scheduler`` is given (then one thread per job); ``--engine numpy`` runs the numpy loop (the
reference; the same figures and JSON) over ``--workers`` forked processes
(:func:`sip_control.batch.map_jobs`). Per
law the failure rate is printed with its 95 % upper confidence bound
(one-sided Clopper-Pearson, :func:`sip_control.swingup.trials.clopper_pearson_upper`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sip_control.batch import map_jobs
from sip_control.region import Progress
from sip_control.supervisor import SupervisorConfig
from sip_control.swingup.trials import (
    PERTURBED,
    PerRow,
    Run,
    catch_stabilizer,
    clopper_pearson_upper,
    perturbed_params,
    swing_and_catch,
    trial_chunk,
)

#: A trial must be caught within this (s): the ``swing_time`` of :func:`swing_and_catch`.
SWING_TIME = 30.0

HELP = "swing-up from hanging: nominal table (--table) or randomized robustness trials"

# Command ---------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", action="store_true",
                        help="one nominal run per law from hanging at rest; print the table of the docs")
    parser.add_argument("--law", action="append", help="law(s) to run (default: all)")
    parser.add_argument("--trials", type=int, default=50, help="randomized trials per law (default 50)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--spread", type=float, default=0.10,
                        help="relative parameter error of the plant, uniform in +-spread (default 0.10)")
    parser.add_argument("--stabilizer", default="lqr", help="stabilizer used after the catch (default lqr)")
    parser.add_argument("--no-quantize", action="store_true", help="controllers see the true state")
    parser.add_argument("--catch-rule", choices=("certified", "voltage"), default="certified",
                        help="certified: catch only inside the verified catch region (sip catch-region); "
                             "voltage: the heuristic of --catch-voltage (default certified)")
    parser.add_argument("--catch-voltage", type=float, default=20.0,
                        help="with --catch-rule voltage: catch only where the stabilizer's own command is "
                             "within this (V; inf: off)")
    parser.add_argument("--engine", choices=("kernel", "numpy"), default="kernel",
                        help="kernel: the compiled batch kernel (sip_control.swingup.kernel; the numpy loop where "
                             "it cannot express the configuration); numpy: the numpy loop, the reference "
                             "(default kernel)")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes (default: the number of CPUs; with --engine kernel and no --scheduler 1, "
                             "the trials of a job running on numba's threads, NUMBA_NUM_THREADS)")
    parser.add_argument("--chunk", type=int, default=500, help="trials simulated together in one job (default 500)")
    parser.add_argument("--plot", metavar="PNG", help="with --table: plot the runs to this file")
    parser.add_argument("--scheduler", default="none", metavar="{none,local,tcp://HOST:PORT}",
                        help="where the jobs run: none = this machine's processes (default), local = a Dask "
                             "cluster on this machine, tcp://HOST:PORT = the scheduler of a Dask cluster")
    parser.add_argument("--json", action="store_true", help="print every trial's figures as JSON instead")


def run(args: argparse.Namespace) -> int:
    from sip_control.swingup import SWINGUP_LAWS
    from sip_plant.params import load_limits, load_params

    p = load_params()
    limits = load_limits()
    laws = args.law or list(SWINGUP_LAWS)
    for name in laws:
        if name not in SWINGUP_LAWS:
            print(f"unknown law {name!r}; choose from {', '.join(SWINGUP_LAWS)}")
            return 2
    try:
        stab = catch_stabilizer(args.stabilizer, p)
    except ValueError as e:
        print(f"error: stabilizer {args.stabilizer!r}: {e}")
        return 2
    if args.engine == "kernel":
        from sip_control.kernel import feedback_polynomial

        if feedback_polynomial(stab) is None:
            print(f"note: the kernel has no stabilizer {args.stabilizer!r} (not a polynomial of the state): "
                  "the trials run on the numpy loop", file=sys.stderr)
    sup = SupervisorConfig(voltage_limit=limits.voltage, catch_rule=args.catch_rule,
                           catch_voltage=args.catch_voltage)
    region = None
    if args.catch_rule == "certified":
        from sip_control.catch import catch_region

        region = catch_region(p, limits, progress=lambda m: print(f"catch region (first use): {m}", flush=True))
    if args.table:
        return _table(laws, p, limits, stab, args.plot, sup, region, args.engine)
    if args.trials < 1 or not 0 <= args.spread < 1 or args.chunk < 1 or (args.workers is not None
                                                                           and args.workers < 1):
        print("--trials, --chunk and --workers must be >= 1 and --spread in [0, 1)")
        return 2
    from sip_control.scale import SchedulerError, map_chunks, open_scheduler, parse_scheduler

    try:
        parse_scheduler(args.scheduler)
    except SchedulerError as e:
        print(f"sip swingup-robustness: error: {e}", file=sys.stderr)
        return 2
    N = args.trials
    X0s, plants, facs = [], [], []
    for name in laws:
        rng = np.random.default_rng([args.seed, SWINGUP_LAWS.index(name)])
        plant_p, fac = perturbed_params(p, rng, N, args.spread)
        X0 = np.zeros((N, 4))
        X0[:, 0] = rng.uniform(-0.1, 0.1, N)
        X0[:, 1] = math.pi + rng.uniform(-0.2, 0.2, N)
        X0s.append(X0)
        plants.append(plant_p)
        facs.append(fac)
    rule = (f"catch in the certified region X'PX <= {region.c:.3f}" if region is not None
            else f"catch also |u_stabilizer| < {args.catch_voltage:g} V")
    out = sys.stderr if args.json else sys.stdout
    print(f"{N} trials per law, seed {args.seed}: plant's M, Mp, lp, Beq, Bp within +-{100 * args.spread:g}% of "
          f"the controllers' values; alpha0 in pi +- 0.2 rad, x0 in +-0.1 m; "
          f"{'true state' if args.no_quantize else 'encoder counts, filtered differences'}; "
          f"stabilizer {args.stabilizer}, {rule}", flush=True, file=out)
    jobs = trial_jobs(laws, p, limits, plants, X0s, args.stabilizer, sup, region, not args.no_quantize,
                      args.chunk, args.engine)
    # the kernel spreads a job's trials over numba's threads: its jobs run one after the other here
    local = parse_scheduler(args.scheduler) is None
    workers = 1 if args.workers is None and args.engine == "kernel" and local else args.workers
    t0 = time.perf_counter()
    progress = Progress(sys.stderr, f"{N * len(laws)} trials")
    finished = 0
    progress(0.0)

    def done(i: int, run: Run) -> None:
        nonlocal finished
        finished += len(run.t_catch)
        progress(finished / (N * len(laws)))

    try:
        if local:
            r = Run.concat(map_jobs(trial_chunk, jobs, workers, done))
        else:
            with open_scheduler(args.scheduler) as sched:
                r = Run.concat(map_chunks(trial_chunk, jobs, sched, workers, progress=done))
    except SchedulerError as e:
        print(f"sip swingup-robustness: error: --scheduler: {e}", file=sys.stderr)
        return 2
    el = time.perf_counter() - t0
    fails = r.failures(math.radians(1.0), 0.4, SWING_TIME)
    if args.json:
        print(json.dumps(_as_json(args, laws, N, r, fails, X0s, facs), indent=2))
        return 0 if all(f is None for f in fails) else 1
    total_ok = 0
    for j, name in enumerate(laws):
        rows = slice(j * N, (j + 1) * N)
        f = fails[rows]
        ok = sum(x is None for x in f)
        total_ok += ok
        tc = r.t_catch[rows][np.isfinite(r.t_catch[rows])]
        good = np.array([x is None for x in f])
        hold = math.degrees(np.max(r.alpha_hold[rows][good])) if good.any() else math.nan
        ub = clopper_pearson_upper(N - ok, N)
        print(f"{name:8s} success {ok}/{N} ({100.0 * ok / N:.1f}%), failure rate {100.0 * (N - ok) / N:.1f}% "
              f"(95% upper bound {100.0 * ub:.2f}%);  catch time median "
              f"{np.median(tc) if tc.size else math.nan:.2f} s, max {tc.max() if tc.size else math.nan:.2f} s;"
              f"  |x|max {r.x_max[rows].max():.3f} m;  |Vm|max {r.V_max[rows].max():.2f} V;  "
              f"hold |alpha|max {hold:.3f} deg (successful trials)")
        for i, x in enumerate(f):
            if x is not None:
                errs = ", ".join(f"{k} {100 * (facs[j][k][i] - 1):+.1f}%" for k in PERTURBED)
                print(f"  trial {i}: {x}; x0 = {X0s[j][i, 0]:+.3f} m, alpha0 = {X0s[j][i, 1]:.3f} rad; {errs}")
    print("(95% upper bound: one-sided Clopper-Pearson, the 0.95 quantile of Beta(k + 1, n - k) for k failures"
          " in n; 1 - 0.05^(1/n) for k = 0)")
    print(f"({el:.1f} s)")
    return 0 if total_ok == len(laws) * N else 1


def trial_jobs(laws: list[str], p: Any, limits: Any, plants: list, X0s: list, stabilizer: str, sup: Any,
               region: Any, encoders: bool, chunk: int, engine: str = "kernel") -> list[dict]:
    """The trials as jobs of :func:`sip_control.swingup.trials.trial_chunk`, at most ``chunk`` rows each.

    Rows ``[j N, (j + 1) N)`` of the whole batch belong to ``laws[j]``; a job may span two laws.
    """
    from dataclasses import asdict

    names = np.repeat(laws, [len(x) for x in X0s])
    X0 = np.concatenate(X0s)
    plant = {k: np.concatenate([np.broadcast_to(getattr(pp, k), (len(x),)) for pp, x in zip(plants, X0s,
                                                                                          strict=True)])
             for k in vars(plants[0])}
    base = {"p": p.as_dict(), "limits": asdict(limits), "stabilizer": stabilizer, "supervisor": asdict(sup),
            "region": region.to_json() if region is not None else None, "encoders": encoders, "engine": engine}
    jobs = []
    for a in range(0, len(X0), chunk):
        b = min(a + chunk, len(X0))
        seg = [(n, sum(1 for _ in g)) for n, g in itertools.groupby(names[a:b])]
        jobs.append(dict(base, X0=X0[a:b], plant={k: v[a:b] for k, v in plant.items()},
                         laws=[str(n) for n, _ in seg], counts=[c for _, c in seg]))
    return jobs


def _as_json(args: argparse.Namespace, laws: list[str], N: int, r: Run, fails: Any, X0s: list,
             facs: list) -> dict:
    """Every trial's draws and figures (NaN as null)."""
    def num(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    out: dict = {"seed": args.seed, "trials": N, "spread": args.spread, "chunk": args.chunk,
                 "stabilizer": args.stabilizer, "quantize": not args.no_quantize, "catch_rule": args.catch_rule,
                 "catch_voltage": num(args.catch_voltage), "laws": {}}
    for j, name in enumerate(laws):
        rows = []
        for i in range(N):
            k = j * N + i
            rows.append({"x0": float(X0s[j][i, 0]), "alpha0": float(X0s[j][i, 1]),
                         "factors": {n: float(facs[j][n][i]) for n in PERTURBED},
                         "t_catch": num(r.t_catch[k]), "x_max": float(r.x_max[k]), "V_max": float(r.V_max[k]),
                         "E_catch": num(r.E_catch[k]), "alpha_hold": float(r.alpha_hold[k]),
                         "end_stop": bool(r.end_stop[k]), "failure": fails[k]})
        out["laws"][name] = {"success": sum(f is None for f in fails[j * N:(j + 1) * N]), "trials": rows}
    return out


def _table(laws: list[str], p: Any, limits: Any, stab: Callable, plot: str | None, sup: Any, region: Any,
           engine: str = "kernel") -> int:
    from sip_control.swingup import make_swingup

    objs = [make_swingup(name, p) for name in laws]
    X0 = np.tile([0.0, math.pi, 0.0, 0.0], (len(laws), 1))
    r = swing_and_catch(PerRow(objs, [1] * len(laws)), stab, X0, p, sup, limits=limits, keep_log=plot is not None,
                        catch_region=region, engine=engine)
    print("| law | time to catch (s) | abs(x) max (m) | abs(Vm) max (V) | Ep at catch (J) | "
          "abs(alpha) max, 5-35 s after catch (deg) |")
    print("|---|---|---|---|---|---|")
    fails = r.failures(math.radians(1.0), 0.4)
    for i, (name, law) in enumerate(zip(laws, objs, strict=True)):
        print(f"| {name} {type(law).equation} | {r.t_catch[i]:.3f} | {r.x_max[i]:.3f} | {r.V_max[i]:.2f} | "
              f"{r.E_catch[i]:+.4f} | {math.degrees(r.alpha_hold[i]):.2g} |")
    for name, f in zip(laws, fails, strict=True):
        if f is not None:
            print(f"{name}: {f}")
    if plot:
        try:
            _plot(laws, r, plot)
        except OSError as e:
            print(f"error: cannot write the plot: {e}")
            return 2
        print(f"plot written to {plot}")
    return 0 if all(f is None for f in fails) else 1


def _plot(laws: list[str], r: Run, path: str) -> None:
    """State and control effort of each law's run, up to 5 s after its catch (as Figs. 4.2, 4.5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(5, len(laws), figsize=(4.2 * len(laws), 10), sharex="col", squeeze=False)
    for j, name in enumerate(laws):
        t = r.log["t"]
        X = r.log["X"][:, j]
        tc = r.t_catch[j] if np.isfinite(r.t_catch[j]) else t[-1]
        end = min(len(t), int(np.searchsorted(t, tc + 5.0)))
        t, X, Vm = t[:end], X[:end], r.log["Vm"][:end, j]
        a = np.degrees(np.unwrap(X[:, 1]))
        rows = [(X[:, 0] * 1000, "x (mm)"), (a, "alpha (deg)"), (X[:, 2] * 1000, "xdot (mm/s)"),
                (np.degrees(X[:, 3]), "alphadot (deg/s)"), (Vm, "Vm (V)")]
        for i, (y, lab) in enumerate(rows):
            ax[i, j].plot(t, y, lw=0.8)
            ax[i, j].axvline(tc, color="k", ls=":", lw=0.8)
            ax[i, j].set_ylabel(lab)
            ax[i, j].grid(True, lw=0.3)
        ax[0, j].set_title(f"{name}: catch at {tc:.2f} s")
        ax[-1, j].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
