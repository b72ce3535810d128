"""Swing-up and catch in-process, as a batch: randomized trials of the swing-up laws.

The loop is that of the node graph: plant (RK4, 1 ms, end stops,
saturation), controllers sampled at 500 Hz, the supervisor core of
:mod:`sip_control.supervisor` choosing between the swing-up law and the
stabilizer, with its catch rule. All trials of all laws run as one batch (one
vectorized plant, one :class:`~sip_control.supervisor.Supervisor` per trial).
By default the batch runs in the compiled kernel of :mod:`sip_control.swingup.kernel`,
which computes the same numbers; this module's numpy loop (``engine="numpy"``) is the
reference. ``sip swingup-robustness`` is the command line over it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from sip_plant.model import wrap_angle
from sip_plant.params import PlantParams
from sip_plant.sensing import Encoders

__all__ = ["PERTURBED", "Encoders", "Run", "PerRow", "catch_stabilizer", "perturbed_params", "swing_and_catch",
           "trial_chunk", "clopper_pearson_upper"]

PERTURBED = ("M", "Mp", "lp", "Beq", "Bp")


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
    ns.Jp = PlantParams.Jp.fget(ns)  # the uniform rod of (4.2), over the batch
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

    @classmethod
    def concat(cls, runs: list[Run]) -> Run:
        """The runs of several batches as one, in order (the logs are dropped)."""
        cat = {k: np.concatenate([getattr(r, k) for r in runs])
               for k in ("t_catch", "x_max", "V_max", "E_catch", "alpha_hold", "end_stop")}
        return cls(**cat, modes=[m for r in runs for m in r.modes])

    def failures(self, hold_tol: float, soft_limit: float, swing_time: float = math.inf) -> list[str | None]:
        """Per trial None (success) or the cause of the failure.

        Parameters
        ----------
        hold_tol : float
            Largest ``|alpha|`` while holding (rad).
        soft_limit : float
            ``|x|`` must stay below it (m).
        swing_time : float
            A first catch later than this (s) is a failure: whether a batch runs that long depends on
            the other trials in it.
        """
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
            elif self.t_catch[i] > swing_time:
                out.append(f"caught only at t = {self.t_catch[i]:.2f} s, after {swing_time:g} s")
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
    catch_region: Any = None,
    engine: str = "kernel",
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
        Overrides the supervisor's ``catch_voltage`` (V): with
        ``catch_rule = "voltage"``, the catch waits until the stabilizer's
        own command is within it.
    catch_region : CatchRegion, optional
        The verified region of the certified catch rule (default: the
        supervisor's default, :func:`sip_control.catch.default_catch_region`).
    engine : str
        ``"kernel"`` (default): the compiled kernel of :mod:`sip_control.swingup.kernel`, or this
        function's numpy loop where the kernel cannot express the configuration (another law, a
        measurement other than noise-free :class:`Encoders`, a stabilizer that is not a polynomial);
        ``"numpy"``: the numpy loop, the reference.

    Returns
    -------
    Run
    """
    from sip_control.supervisor import BALANCE, SWING_UP, Supervisor, SupervisorConfig
    from sip_plant.integrate import Plant, steps_per_sample
    from sip_plant.params import Limits

    if engine not in ("kernel", "numpy"):
        raise ValueError(f"engine must be 'kernel' or 'numpy', got {engine!r}")
    limits = limits or Limits()
    sup_config = sup_config or SupervisorConfig(voltage_limit=limits.voltage)
    if catch_voltage is not None:
        sup_config = sup_config.replace(catch_voltage=catch_voltage)
    X0 = np.atleast_2d(np.asarray(X0, dtype=float))
    N = X0.shape[0]
    n = steps_per_sample(period, dt)
    plant = Plant(plant_p, X0, dt, limits, end_stops=True)
    if catch_region is None and sup_config.catch_rule == "certified":
        from sip_control.catch import default_catch_region

        catch_region = default_catch_region()
    if engine == "kernel":
        from sip_control.swingup.kernel import KernelUnsupported, kernel_swing_and_catch

        try:
            return kernel_swing_and_catch(law, stabilizer, X0, plant_p, sup_config, catch_region, swing_time,
                                          settle, hold, dt, period, limits, measure, keep_log)
        except KernelUnsupported:
            pass  # the numpy loop below
    sups = [Supervisor(sup_config, catch_region) for _ in range(N)]
    certified = sup_config.catch_rule == "certified"
    measure = measure or (lambda X: np.concatenate([X[..., :1], wrap_angle(X[..., 1:2]), X[..., 2:]], axis=-1))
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

    while True:
        t = k * period
        X = plant.X
        Y = measure(X)
        u_sw = np.broadcast_to(np.asarray(law(Y), dtype=float), (N,))
        u_st = np.broadcast_to(np.asarray(stabilizer(Y), dtype=float), (N,))
        # The supervisor core decides for every trial where one of its rules may fire (a fault,
        # a catch, a release, a non-finite command); elsewhere its mode stays and it forwards the
        # active controller's voltage, clamped, which is done here for all trials at once.
        # (With the certified rule a catch needs the state in the region: a vectorized test of that
        # necessary condition leaves the decision to the supervisor core.)
        ang = np.abs(Y[:, 1])
        swinging = modes == SWING_UP
        window = swinging & (ang < sup_config.catch_angle)
        if certified and window.any():
            window[window] = catch_region.contains(Y[window])
        ask = (np.full(N, not started) | ~np.all(np.isfinite(Y), axis=1) | (np.abs(Y[:, 0]) > sup_config.soft_limit)
               | window | ((modes == BALANCE) & (ang > sup_config.release_angle))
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
                    E_catch[i] = energy_at(X[i], plant_p, i)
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
        alpha_hold = np.where(in_hold, np.maximum(alpha_hold, np.abs(wrap_angle(X[:, 1]))), alpha_hold)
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


def energy_at(X: np.ndarray, plant_p: Any, i: int) -> float:
    """The pendulum energy (4.1) of trial ``i``'s true state ``X`` (4,), with that trial's parameters (J)."""
    from sip_plant.model import pendulum_energy

    return float(pendulum_energy(X, plant_p if isinstance(plant_p.M, float) else _row(plant_p, i)))


def catch_stabilizer(name: str, p: Any) -> Callable:
    """The stabilizer after the catch, with the stabilizer node's default weights."""
    from sip_control.stabilizers import Q_DEFAULT, R_DEFAULT, make_stabilizer

    return make_stabilizer(name, p, list(Q_DEFAULT), R_DEFAULT)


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




def trial_chunk(job: dict) -> Run:
    """One batch of swing-up trials from a plain description (a job of :func:`sip_control.batch.map_jobs`).

    Parameters
    ----------
    job : dict
        ``p`` the controllers' parameters (dict); ``limits`` (dict); ``laws`` and ``counts``: the law of
        each consecutive group of rows (:class:`PerRow`); ``gains`` per law name (dict of dicts,
        optional); ``plant`` ``{name: (N,) array}`` the plants' parameters (``Jp`` included); ``X0``
        (N, 4); ``stabilizer`` (method name); ``supervisor`` the :class:`SupervisorConfig` as a dict;
        ``region`` the catch region as JSON (or None: the default); ``encoders`` (bool); ``period`` (s);
        ``engine`` (``"kernel"``, the default, or ``"numpy"``: see :func:`swing_and_catch`).

    Returns
    -------
    Run
    """
    from sip_control.catch import CatchRegion
    from sip_control.supervisor import SupervisorConfig
    from sip_control.swingup.laws import make_swingup
    from sip_plant.params import Limits

    p = PlantParams(**job["p"])
    limits = Limits(**job["limits"])
    gains = job.get("gains") or {}
    law = PerRow([make_swingup(name, p, **gains.get(name, {})) for name in job["laws"]], job["counts"])
    stab = catch_stabilizer(job["stabilizer"], p)
    plant_p = SimpleNamespace(**job["plant"])
    period = job.get("period", 2e-3)
    measure = Encoders(period) if job.get("encoders", True) else None
    region = CatchRegion.from_json(job["region"]) if job.get("region") else None
    cfg = SupervisorConfig.from_mapping(job["supervisor"])
    return swing_and_catch(law, stab, np.asarray(job["X0"], dtype=float), plant_p, cfg, period=period,
                           limits=limits, measure=measure, catch_region=region, engine=job.get("engine", "kernel"))


def clopper_pearson_upper(failures: int, n: int, confidence: float = 0.95) -> float:
    """The one-sided upper confidence bound of a failure rate (Clopper-Pearson).

    The exact binomial bound: the rate ``p`` at which ``k`` or fewer failures in ``n`` trials have
    probability ``1 - confidence``, i.e. the ``confidence`` quantile of ``Beta(k + 1, n - k)``;
    ``1 - (1 - confidence)^(1/n)`` for ``k = 0`` (``0.30 %`` at ``n = 1000``, 95 %: the "rule of
    three", about 3/n). The true rate is below it with probability ``confidence``. (The upper end
    of the two-sided 95 % interval is the one-sided 97.5 % bound: 0.37 % at ``n = 1000``.)

    Parameters
    ----------
    failures : int
        ``k``, failed trials.
    n : int
        Trials, ``n >= 1``.
    confidence : float
        Of the bound (-), in (0, 1).

    Returns
    -------
    float
        The bound on the failure probability (-), in (0, 1].
    """
    from scipy.stats import beta

    if not 0 <= failures <= n or n < 1:
        raise ValueError(f"need 0 <= failures <= n and n >= 1, got {failures}, {n}")
    a = 1.0 - confidence
    if failures == n:
        return 1.0
    if failures == 0:
        return 1.0 - a ** (1.0 / n)
    return float(beta.ppf(confidence, failures + 1, n - failures))
