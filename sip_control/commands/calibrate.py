"""``sip calibrate BAG``: fit Beq and Bp (or other parameters) to a recorded run (section 2.3).

``sip calibrate --friction``: the one calibration of the simulated plant's
unmodelled effects (the cart's Coulomb friction, the velocity filter's
cut-off) on one row of Table 3.1/3.2, by a grid of in-process runs
(:func:`sip_control.experiments.calibrate_plant`).
"""

from __future__ import annotations

import argparse
import json
import sys

from ._stabilizer_args import add_params_argument
from ._units import quantity

HELP = "fit model parameters (default Beq, Bp) to a recorded run by least squares"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", nargs="?", help="bag directory (recorder or ros2 bag record)")
    p.add_argument("--fit", default="Beq,Bp", help="comma-separated parameters to fit (default Beq,Bp)")
    p.add_argument("--window", default=None, metavar="T0:T1", help="time window of the record to use, s")
    p.add_argument("--segment", type=quantity("time", gt=0), default=1.0, help="shooting segment length, s (default 1)")
    add_params_argument(p)
    p.add_argument("--plot", default=None, metavar="PNG", help="write a residual plot")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument(
        "--make-bag",
        default=None,
        metavar="DIR",
        help="instead: record a simulated calibration experiment (multisine drive, then free decay) to DIR",
    )
    p.add_argument("--true", action="append", default=[], metavar="NAME=VALUE",
                   help="with --make-bag: a plant parameter different from the config")
    p.add_argument("--duration", type=quantity("time", gt=0), default=20.0, help="with --make-bag: record length, s")
    p.add_argument("--seed", type=int, default=0, help="with --make-bag: random seed")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"), help="with --make-bag")
    p.add_argument("--friction", action="store_true",
                   help="instead: calibrate the simulated plant's cart friction and velocity filter on one "
                        "row of Tables 3.1-3.2 by a grid of in-process runs (no BAG)")
    p.add_argument("--row", default=None, help="with --friction: the experiment (default t31_3_lqr)")
    p.add_argument("--Fc", default="0.05,0.1,0.15,0.25,0.35,0.5,0.75,1", metavar="N,N,...",
                   help="with --friction: grid of the cart's Coulomb friction, N "
                        "(default 0.05,0.1,0.15,0.25,0.35,0.5,0.75,1)")
    p.add_argument("--cutoff", default="5,7.5,10,15,20", metavar="HZ,HZ,...",
                   help="with --friction: grid of the velocity filter's cut-off, Hz (default 5,7.5,10,15,20)")
    p.add_argument("--breakaway-ratio", type=float, default=None,
                   help="with --friction: Fs_cart / Fc_cart (default the config file's)")
    p.add_argument("--run-duration", type=quantity("time", gt=0), default=30.0,
                   help="with --friction: simulated time of each run, s (default 30, the tables' window)")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from msg_adapters.bag import BagError, write_run_bag
    from sip_control.calibrate import calibrate_bag, excitation_run
    from sip_plant.params import ParameterError, load_params

    try:
        p0 = load_params(args.config)
    except (ParameterError, FileNotFoundError) as e:
        print(f"sip calibrate: error: {e}", file=sys.stderr)
        return 2

    if args.friction:
        return run_friction(args)

    if args.make_bag:
        try:
            changes = {k: float(v) for k, v in (it.split("=", 1) for it in args.true)}
            true = p0.replace(**changes)
        except (ValueError, TypeError, ParameterError) as e:
            print(f"sip calibrate: error: bad --true: {e}", file=sys.stderr)
            return 2
        t, X, Vm = excitation_run(true, duration=args.duration, seed=args.seed)
        write_run_bag(args.make_bag, t, X, Vm, applied=Vm, storage=args.storage)
        print(f"wrote {args.make_bag}: {len(t)} states, true " +
              ", ".join(f"{k}={getattr(true, k):g}" for k in ("Beq", "Bp")))
        return 0

    if not args.bag:
        print("sip calibrate: error: give a BAG (or --make-bag DIR)", file=sys.stderr)
        return 2
    window = None
    if args.window:
        try:
            window = tuple(float(z) for z in args.window.split(":"))
            if len(window) != 2:
                raise ValueError
        except ValueError:
            print(f"sip calibrate: error: --window must be T0:T1, got {args.window!r}", file=sys.stderr)
            return 2
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    try:
        res = calibrate_bag(args.bag, p0, names=names, segment=args.segment, window=window)
    except (BagError, ValueError) as e:
        print(f"sip calibrate: error: {e}", file=sys.stderr)
        return 2
    out = res.as_dict()
    if args.plot:
        plot_residuals(res, args.plot)
        out["plot"] = args.plot
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{res.samples} samples in {res.segments} segments; {res.message}")
        print(f"{'parameter':>10} {'nominal':>12} {'fit':>12} {'std':>10} {'95% interval':>28}")
        for n, d in out["parameters"].items():
            lo, hi = d["ci95"]
            print(f"{n:>10} {d['nominal']:12.6g} {d['value']:12.6g} {d['std']:10.2g}   [{lo:.6g}, {hi:.6g}]")
        print(f"rms residual: x {1e3 * res.rms_x:.4f} mm, alpha {np.degrees(res.rms_alpha):.4f} deg")
    return 0 if res.success else 1


def plot_residuals(res, path: str) -> None:
    """Residuals of the fit over time (cart position and pendulum angle)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax[0].plot(res.t, 1e3 * res.x_res, ".", ms=1.5)
    ax[0].set_ylabel("x residual (mm)")
    ax[1].plot(res.t, np.degrees(res.alpha_res), ".", ms=1.5, color="tab:red")
    ax[1].set_ylabel("alpha residual (deg)")
    ax[1].set_xlabel("t (s)")
    fit = ", ".join(f"{n} = {v:.4g} ± {s:.2g}" for n, v, s in zip(res.names, res.values, res.std, strict=True))
    ax[0].set_title(f"Model fit residuals: {fit}", fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _grid(text: str, name: str, positive: bool) -> list[float]:
    import math

    try:
        vals = [float(z) for z in text.split(",") if z.strip()]
    except ValueError:
        raise ValueError(f"{name} must be comma-separated numbers, got {text!r}") from None
    if not vals or not all(math.isfinite(v) and (v > 0 if positive else v >= 0) for v in vals):
        raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} and finite, got {text!r}")
    return vals


def run_friction(args: argparse.Namespace) -> int:
    """``sip calibrate --friction``: the grid, its table, the best point."""
    import math

    from sip_control.experiments import CALIBRATION_ROW, SEED, calibrate_plant, experiment_key

    key = args.row or CALIBRATION_ROW
    try:
        if args.bag:
            raise ValueError("--friction takes no BAG")
        experiment_key(key)
        Fc = _grid(args.Fc, "--Fc", False)
        cut = _grid(args.cutoff, "--cutoff", True)
        r = args.breakaway_ratio
        if r is not None and not (math.isfinite(r) and r >= 1):
            raise ValueError(f"--breakaway-ratio must be >= 1, got {r!r}")
        if not (math.isfinite(args.run_duration) and args.run_duration > 0):
            raise ValueError(f"--run-duration must be > 0, got {args.run_duration!r}")
    except ValueError as e:
        print(f"sip calibrate: error: {e}", file=sys.stderr)
        return 2
    cols = [k for k, v in SEED[key].items() if v is not None]

    def show(res: dict) -> None:
        if not args.json:
            row = res["row"]
            print(f"{res['Fc_cart']:7.3g} {res['Fs_cart']:7.3g} {res['cutoff']:7.3g} {res['rms']:6.3f} "
                  f"{10 ** res['worst']:7.2f}  " + " ".join(f"{row[c]:.3g}" for c in cols), flush=True)

    if not args.json:
        print(f"row {key}; dissertation: " + " ".join(f"{c}={SEED[key][c]:.3g}" for c in cols))
        print(f"{'Fc (N)':>7} {'Fs (N)':>7} {'fc (Hz)':>7} {'rms':>6} {'worst x':>7}  " + " ".join(cols))
    res = calibrate_plant(Fc, cut, key, r, args.run_duration, progress=show)
    best = min(res, key=lambda d: d["rms"])
    if args.json:
        print(json.dumps({"row": key, "seed": SEED[key], "grid": res, "best": best}, indent=1, default=float))
    else:
        print(f"best (least RMS log10 ratio over the row): Fc_cart = {best['Fc_cart']:g} N, "
              f"Fs_cart = {best['Fs_cart']:g} N, cut-off {best['cutoff']:g} Hz: RMS {best['rms']:.3f} decades, "
              f"worst column a factor {10 ** best['worst']:.2f}")
    return 0
