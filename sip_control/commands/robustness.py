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
stabilizer, with its catch rule (angle, rate and the stabilizer's own
command within ``catch_voltage``, settable with ``--catch-voltage``). The stabilizer after the catch is built with
the stabilizer node's default weights, ``Q = diag(800, 150, 1, 1)``,
``R = 0.1``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from sip_plant.sensing import Encoders

HELP = "swing-up from hanging: nominal table (--table) or randomized robustness trials"

PERTURBED = ("M", "Mp", "lp", "Beq", "Bp")


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def perturbed_params(p: Any, rng: np.random.Generator, n: int, spread: float) -> tuple[SimpleNamespace, dict]:
    """A batch of ``n`` plants with ``M, Mp, lp, Beq, Bp`` off by up to ``+-spread``.

    Returns
    -------
    params : SimpleNamespace
        The attributes of :class:`~sip_plant.params.PlantParams`, the
        perturbed ones as arrays of shape ``(n,)``, plus ``Jp``; the model
        broadcasts over them.
    factors : dict
        ``{name: (n,) array}`` of the factors applied.
    """
    values = p.as_dict()
    factors = {k: 1.0 + rng.uniform(-spread, spread, n) for k in PERTURBED}
    for k, fac in factors.items():
        values[k] = values[k] * fac
    ns = SimpleNamespace(**values)
    ns.Jp = 4.0 * ns.Mp * ns.lp**2 / 3.0
    return ns, factors


@dataclass
class Run:
    """Outcome of a batch of swing-ups (one entry per trial).

    Attributes
    ----------
    t_catch : ndarray
        Time of the first catch (s), NaN if none.
    x_max, V_max : ndarray
        Largest ``|x|`` (m) and applied ``|Vm|`` (V) over the run.
    E_catch : ndarray
        Pendulum energy (4.1) at the catch (J), of the true state.
    alpha_hold : ndarray
        Largest ``|alpha|`` (rad) over the holding window after the catch.
    end_stop : ndarray of bool
        Whether the cart reached an end stop.
    modes : list of list
        The supervisor's transitions per trial.
    log : dict, optional
        ``t``, ``X``, ``Vm``, ``mode`` sampled at the control rate (only when
        asked for).
    """

    t_catch: np.ndarray
    x_max: np.ndarray
    V_max: np.ndarray
    E_catch: np.ndarray
    alpha_hold: np.ndarray
    end_stop: np.ndarray
    modes: list
    log: dict = field(default_factory=dict)

    def failures(self, hold_tol: float, soft_limit: float) -> list[str | None]:
        """Per trial None (success) or the cause of the failure."""
        out: list[str | None] = []
        for i in range(len(self.t_catch)):
            faults = [(t, fr, r) for (t, fr, to, r) in self.modes[i] if to == "fault"]
            if faults:
                t, fr, r = faults[0]
                out.append(f"fault in {fr} at t = {t:.2f} s: {r}")
            elif self.end_stop[i]:
                out.append(f"cart reached the end stop (|x|max = {self.x_max[i]:.3f} m)")
            elif not np.isfinite(self.t_catch[i]):
                out.append("never caught")
            elif not self.alpha_hold[i] <= hold_tol:
                releases = sum(1 for (_, _, to, _) in self.modes[i] if to == "swing_up") - 1
                out.append(f"|alpha| reached {math.degrees(self.alpha_hold[i]):.2f} deg while holding"
                           f" ({releases} release(s))")
            elif self.x_max[i] >= soft_limit:
                out.append(f"|x|max = {self.x_max[i]:.3f} m")
            else:
                out.append(None)
        return out


def swing_and_catch(
    law: Callable[[np.ndarray], Any],
    stabilizer: Callable[[np.ndarray], Any],
    X0: np.ndarray,
    plant_p: Any,
    sup_config: Any = None,
    swing_time: float = 30.0,
    settle: float = 5.0,
    hold: float = 30.0,
    dt: float = 1e-3,
    period: float = 2e-3,
    limits: Any = None,
    measure: Callable[[np.ndarray], np.ndarray] | None = None,
    keep_log: bool = False,
    catch_voltage: float | None = None,
) -> Run:
    """Swing up, catch and hold a batch of trials in-process.

    Parameters
    ----------
    law, stabilizer : callable
        ``(N, 4) -> (N,)`` voltages (V).
    X0 : ndarray, shape (N, 4)
        Initial true states.
    plant_p : PlantParams or namespace of arrays
        The plant's parameters (may differ from the controllers').
    sup_config : SupervisorConfig, optional
    swing_time : float
        The run lasts until ``swing_time + settle + hold`` (s) after the
        start, or ``settle + hold`` after the last catch if that is later.
    settle, hold : float
        After a catch, the pendulum must stay within the tolerance for
        ``hold`` seconds starting ``settle`` seconds after it (s).
    dt, period : float
        Integration step and control period (s).
    limits : Limits, optional
    measure : callable, optional
        True state(s) to measured state(s); default: the true state with
        the angle wrapped.
    keep_log : bool
        Record the trajectories.
    catch_voltage : float, optional
        Overrides the supervisor's ``catch_voltage`` (V): the catch waits
        until the stabilizer's own command is within it.

    Returns
    -------
    Run
    """
    from sip_control.supervisor import BALANCE, SWING_UP, Supervisor, SupervisorConfig
    from sip_plant.integrate import Plant, steps_per_sample
    from sip_plant.params import Limits

    limits = limits or Limits()
    sup_config = sup_config or SupervisorConfig(voltage_limit=limits.voltage)
    if catch_voltage is not None:
        sup_config = sup_config.replace(catch_voltage=catch_voltage)
    X0 = np.atleast_2d(np.asarray(X0, dtype=float))
    N = X0.shape[0]
    n = steps_per_sample(period, dt)
    plant = Plant(plant_p, X0, dt, limits, end_stops=True)
    sups = [Supervisor(sup_config) for _ in range(N)]
    measure = measure or (lambda X: np.concatenate([X[..., :1], _wrap(X[..., 1:2]), X[..., 2:]], axis=-1))
    t_catch = np.full(N, np.nan)
    E_catch = np.full(N, np.nan)
    x_max = np.zeros(N)
    V_max = np.zeros(N)
    alpha_hold = np.zeros(N)
    hit = np.zeros(N, dtype=bool)
    last_catch = np.zeros(N)
    K = int(round((swing_time + 2 * (settle + hold)) / period))  # a bound; trials end on their own
    log: dict[str, list] = {"t": [], "X": [], "Vm": [], "mode": []}
    k = 0
    started = False
    modes = np.array([s.mode for s in sups], dtype=object)
    from sip_plant.model import pendulum_energy

    while True:
        t = k * period
        X = plant.X
        Y = measure(X)
        u_sw = np.broadcast_to(np.asarray(law(Y), dtype=float), (N,))
        u_st = np.broadcast_to(np.asarray(stabilizer(Y), dtype=float), (N,))
        # The supervisor core decides for every trial where one of its rules may fire (a fault,
        # a catch, a release, a non-finite command); elsewhere its mode stays and it forwards the
        # active controller's voltage, clamped, which is done here for all trials at once.
        ang = np.abs(Y[:, 1])
        swinging = modes == SWING_UP
        ask = (np.full(N, not started) | ~np.all(np.isfinite(Y), axis=1) | (np.abs(Y[:, 0]) > sup_config.soft_limit)
               | (swinging & (ang < sup_config.catch_angle)) | ((modes == BALANCE) & (ang > sup_config.release_angle))
               | ~np.isfinite(np.where(swinging, u_sw, u_st)))
        for i in np.flatnonzero(ask):
            s = sups[i]
            s.observe(t, Y[i])
            if not started:
                s.start()
            _, m, _ = s.command(float(u_sw[i]), float(u_st[i]))
            if m == BALANCE and modes[i] == SWING_UP:
                last_catch[i] = t
                if not np.isfinite(t_catch[i]):
                    t_catch[i] = t
                    E_catch[i] = float(pendulum_energy(X[i], plant_p if isinstance(plant_p.M, float)
                                                       else _row(plant_p, i)))
            modes[i] = m
        lim = sup_config.voltage_limit
        u = np.where(modes == SWING_UP, u_sw, np.where(modes == BALANCE, u_st, 0.0))
        u = np.clip(np.nan_to_num(u), -lim, lim)
        mode = modes.tolist()
        started = True
        Vm = np.clip(u, -limits.voltage, limits.voltage)
        x_max = np.maximum(x_max, np.abs(X[:, 0]))
        V_max = np.maximum(V_max, np.abs(Vm))
        in_hold = np.isfinite(t_catch) & (t >= last_catch + settle) & (t <= last_catch + settle + hold)
        alpha_hold = np.where(in_hold, np.maximum(alpha_hold, np.abs(_wrap(X[:, 1]))), alpha_hold)
        if keep_log:
            log["t"].append(t)
            log["X"].append(X.copy())
            log["Vm"].append(Vm.copy())
            log["mode"].append(mode)
        # a trial is finished once in fault, or held for the whole window, or never caught in time
        faulted = modes == "fault"
        held = np.isfinite(t_catch) & (t >= last_catch + settle + hold)
        lost = ~np.isfinite(t_catch) & (t >= swing_time)
        if k >= K or np.all(faulted | held | lost):
            break
        plant.advance(u, n)
        hit |= plant.at_stop
        k += 1
    if keep_log:
        log = {k2: np.array(v) for k2, v in log.items()}
    return Run(t_catch, x_max, V_max, E_catch, alpha_hold, hit, [s.transitions for s in sups], log)


def _row(ns: Any, i: int) -> SimpleNamespace:
    return SimpleNamespace(**{k: (v[i] if np.ndim(v) else v) for k, v in vars(ns).items()})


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
    parser.add_argument("--catch-voltage", type=float, default=20.0,
                        help="catch only where the stabilizer's own command is within this (V; inf: off)")
    parser.add_argument("--plot", metavar="PNG", help="with --table: plot the runs to this file")


def _stabilizer(name: str, p: Any) -> Callable:
    from sip_control.stabilizers import make_stabilizer

    return make_stabilizer(name, p, [800.0, 150.0, 1.0, 1.0], 0.1)


class PerRow:
    """Several laws over one batch: rows ``[starts[i], starts[i+1])`` use ``laws[i]``.

    Parameters
    ----------
    laws : sequence of callable
        ``(n, 4) -> (n,)`` voltages (V).
    counts : sequence of int
        Rows per law, in order.
    """

    def __init__(self, laws: list, counts: list[int]) -> None:
        self.laws = list(laws)
        self.bounds = np.concatenate([[0], np.cumsum(counts)]).astype(int)

    def __call__(self, Y: np.ndarray) -> np.ndarray:
        out = np.empty(Y.shape[0])
        for law, lo, hi in zip(self.laws, self.bounds[:-1], self.bounds[1:], strict=True):
            out[lo:hi] = law(Y[lo:hi])
        return out


def run(args: argparse.Namespace) -> int:
    from sip_control.swingup import SWINGUP_LAWS, make_swingup
    from sip_plant.params import load_limits, load_params

    p = load_params()
    limits = load_limits()
    laws = args.law or list(SWINGUP_LAWS)
    for name in laws:
        if name not in SWINGUP_LAWS:
            print(f"unknown law {name!r}; choose from {', '.join(SWINGUP_LAWS)}")
            return 2
    try:
        stab = _stabilizer(args.stabilizer, p)
    except ValueError as e:
        print(f"error: stabilizer {args.stabilizer!r}: {e}")
        return 2
    if args.table:
        return _table(laws, p, limits, stab, args.plot, args.catch_voltage)
    if args.trials < 1 or not 0 <= args.spread < 1:
        print("--trials must be >= 1 and --spread in [0, 1)")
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
    # one batch for all laws: rows [i N, (i + 1) N) belong to laws[i]
    plant_p = SimpleNamespace(**{k: np.concatenate([np.broadcast_to(getattr(pp, k), (N,)) for pp in plants])
                                 for k in vars(plants[0])})
    X0 = np.concatenate(X0s)
    measure = None if args.no_quantize else Encoders(2e-3)
    print(f"{N} trials per law, seed {args.seed}: plant's M, Mp, lp, Beq, Bp within +-{100 * args.spread:g}% of "
          f"the controllers' values; alpha0 in pi +- 0.2 rad, x0 in +-0.1 m; "
          f"{'true state' if args.no_quantize else 'encoder counts, filtered differences'}; "
          f"stabilizer {args.stabilizer}, catch also |u_stabilizer| < {args.catch_voltage:g} V")
    t0 = time.perf_counter()
    law = PerRow([make_swingup(name, p) for name in laws], [N] * len(laws))
    r = swing_and_catch(law, stab, X0, plant_p, limits=limits, measure=measure, catch_voltage=args.catch_voltage)
    el = time.perf_counter() - t0
    fails = r.failures(math.radians(1.0), 0.4)
    total_ok = 0
    for j, name in enumerate(laws):
        rows = slice(j * N, (j + 1) * N)
        f = fails[rows]
        ok = sum(x is None for x in f)
        total_ok += ok
        tc = r.t_catch[rows][np.isfinite(r.t_catch[rows])]
        good = np.array([x is None for x in f])
        hold = math.degrees(np.max(r.alpha_hold[rows][good])) if good.any() else math.nan
        print(f"{name:8s} success {ok}/{N} ({100.0 * ok / N:.0f}%);  catch time median "
              f"{np.median(tc) if tc.size else math.nan:.2f} s, max {tc.max() if tc.size else math.nan:.2f} s;"
              f"  |x|max {r.x_max[rows].max():.3f} m;  |Vm|max {r.V_max[rows].max():.2f} V;  "
              f"hold |alpha|max {hold:.3f} deg (successful trials)")
        for i, x in enumerate(f):
            if x is not None:
                errs = ", ".join(f"{k} {100 * (facs[j][k][i] - 1):+.1f}%" for k in PERTURBED)
                print(f"  trial {i}: {x}; x0 = {X0s[j][i, 0]:+.3f} m, alpha0 = {X0s[j][i, 1]:.3f} rad; {errs}")
    print(f"({el:.1f} s)")
    return 0 if total_ok == len(laws) * N else 1


def _table(laws: list[str], p: Any, limits: Any, stab: Callable, plot: str | None, catch_voltage: float) -> int:
    from sip_control.swingup import make_swingup

    objs = [make_swingup(name, p) for name in laws]
    X0 = np.tile([0.0, math.pi, 0.0, 0.0], (len(laws), 1))
    r = swing_and_catch(PerRow(objs, [1] * len(laws)), stab, X0, p, limits=limits, keep_log=plot is not None,
                        catch_voltage=catch_voltage)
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
