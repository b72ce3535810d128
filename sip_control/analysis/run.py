"""Metrics of one recorded run over a window: Tables 3.1-3.4, swing-up, modes.

Definitions: the metrics of the window are those of
:func:`sip_control.metrics.response` (peaks, time averages, the integral of
the held voltage), over the samples of the window, with ``Vm`` the voltage
driving the plant from each state on (the applied voltage if recorded, else
the commanded one, held until the next command) and ``alpha`` measured from
upright;

- swing-up: from the first entry into ``swing_up`` to the catch (the change
  to ``balance`` that follows it): time to catch, ``|x|max`` during the swing,
  and the pendulum energy (4.1) at the catch
  (:func:`sip_plant.model.pendulum_energy`).

The default window is the balance phase: from the first change to
``balance`` to the next change of mode (or the end of the run); the whole
run if there is no mode topic or no balance phase.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from sip_control.analysis.pairing import PairingAudit, audit_answers
from sip_plant.model import pendulum_energy, wrap_angle
from sip_plant.params import PlantParams

__all__ = [
    "Phase",
    "WindowMetrics",
    "SwingUpMetrics",
    "RunReport",
    "normalize_mode",
    "phases",
    "parse_window",
    "select_window",
    "window_metrics",
    "swingup_metrics",
    "analyze_run",
    "answer_audits",
]

STATE_NAMES = ("x", "alpha", "xdot", "alphadot")
SWING_UP, BALANCE, FAULT, HOMING = "swing_up", "balance", "fault", "homing"


def normalize_mode(mode: str) -> str:
    """The supervisor's mode name, whatever its spelling (``Swing-Up`` -> ``swing_up``)."""
    m = mode.strip().lower().replace("-", "_").replace(" ", "_")
    return SWING_UP if m == "swingup" else m


@dataclass(frozen=True)
class Phase:
    """A stretch of the run in one mode, ``[t0, t1)`` (s, run time)."""

    mode: str
    t0: float
    t1: float

    @property
    def duration(self) -> float:
        return self.t1 - self.t0


def phases(modes: list[tuple[float, str]], t_end: float) -> list[Phase]:
    """The mode phases from the mode messages (repeated modes merged).

    Parameters
    ----------
    modes : list of (float, str)
        ``(t, mode)`` as recorded on ``/sip/mode`` (s).
    t_end : float
        End of the run (s); the last phase ends there.

    Returns
    -------
    list of Phase
    """
    out: list[Phase] = []
    for t, m in sorted(modes, key=lambda tm: tm[0]):
        m = normalize_mode(m)
        if out and out[-1].mode == m:
            continue
        if out:
            out[-1] = Phase(out[-1].mode, out[-1].t0, t)
        out.append(Phase(m, t, max(t, t_end)))
    return out


@dataclass(frozen=True)
class WindowMetrics:
    """Tables 3.1-3.2 over a window (SI units: m, rad, m/s, rad/s, V, V s).

    A view of :class:`sip_control.metrics.Response`, which computes them.

    Attributes
    ----------
    t0, t1 : float
        The window's first and last sample (s, run time).
    samples : int
        States in the window.
    max, avg : dict
        ``|q|max`` and time-averaged ``|q|avg`` for q in x, alpha, xdot,
        alphadot; alpha measured from upright (wrapped to (-pi, pi]).
    Vmax, Vavg, Vint : float
        ``max |Vm|`` (V), time-averaged ``|Vm|`` (V), ``int |Vm| dt`` (V s),
        the voltage held from each sample to the next.
    settling_time : float
        Until ``|alpha| < 0.1 deg`` for good, from the window's start (s).
    left_track : bool
        Whether the cart reached the end of the track in the window.
    """

    t0: float
    t1: float
    samples: int
    max: dict[str, float]
    avg: dict[str, float]
    Vmax: float
    Vavg: float
    Vint: float
    settling_time: float
    left_track: bool


def window_metrics(t: np.ndarray, X: np.ndarray, Vm: np.ndarray, track: float = math.inf) -> WindowMetrics:
    """Tables 3.1-3.2 of the samples given, by :func:`sip_control.metrics.response`.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Times (s), increasing.
    X : ndarray, shape (K, 4)
        States (m, rad, m/s, rad/s); the angle is wrapped before measuring.
    Vm : ndarray, shape (K,)
        Voltage from each sample on (V).
    track : float
        Half length of the track (m), for ``left_track``.

    Returns
    -------
    WindowMetrics

    Raises
    ------
    ValueError
        No sample, or shapes that do not match.
    """
    from sip_control.metrics import response

    t, X, Vm = np.asarray(t, float), np.asarray(X, float), np.asarray(Vm, float)
    K = t.shape[0]
    if K == 0:
        raise ValueError("the window holds no state sample")
    if X.shape != (K, 4) or Vm.shape != (K,):
        raise ValueError(f"shapes t {t.shape}, X {X.shape}, Vm {Vm.shape} do not match")
    Xw = X.copy()
    Xw[:, 1] = wrap_angle(X[:, 1])  # distance from upright, whatever the turns
    r = response(t, Xw, Vm, track=track)
    return WindowMetrics(
        t0=float(t[0]),
        t1=float(t[-1]),
        samples=K,
        max={n: float(getattr(r, f"{n}_max")) for n in STATE_NAMES},
        avg={n: float(getattr(r, f"{n}_avg")) for n in STATE_NAMES},
        Vmax=r.V_max,
        Vavg=r.V_avg,
        Vint=r.V_integral,
        settling_time=r.settling_time,
        left_track=r.left_track,
    )


@dataclass(frozen=True)
class SwingUpMetrics:
    """The swing-up of a run.

    Attributes
    ----------
    t_start : float
        Entry into swing_up (s).
    caught : bool
        Whether balance followed.
    time_to_catch : float or None
        From entry into swing_up to the catch (s).
    x_max : float
        ``max |x|`` from the start to the catch, or to the end of the swing (m).
    E_start, E_catch : float or None
        Pendulum energy (4.1) at the start and at the catch (J); 0 upright at rest.
    X_catch : list of float or None
        The first state at or after the catch.
    """

    t_start: float
    caught: bool
    time_to_catch: float | None
    x_max: float
    E_start: float
    E_catch: float | None
    X_catch: list[float] | None


def _state_at(t: np.ndarray, X: np.ndarray, when: float) -> np.ndarray:
    i = min(int(np.searchsorted(t, when - 1e-12, side="left")), len(t) - 1)
    return X[i]


def swingup_metrics(
    t: np.ndarray, X: np.ndarray, run_phases: list[Phase], p: PlantParams
) -> SwingUpMetrics | None:
    """Swing-up metrics of the first swing_up phase, or None if there is none.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Times (s).
    X : ndarray, shape (K, 4)
        States.
    run_phases : list of Phase
        From :func:`phases`.
    p : PlantParams
        For the pendulum energy (4.1).
    """
    for i, ph in enumerate(run_phases):
        if ph.mode != SWING_UP:
            continue
        nxt = run_phases[i + 1] if i + 1 < len(run_phases) else None
        caught = nxt is not None and nxt.mode == BALANCE
        sel = (t >= ph.t0) & (t <= ph.t1)
        x_max = float(np.abs(X[sel, 0]).max()) if sel.any() else math.nan
        E_start = float(pendulum_energy(_state_at(t, X, ph.t0), p))
        if not caught:
            return SwingUpMetrics(ph.t0, False, None, x_max, E_start, None, None)
        Xc = _state_at(t, X, ph.t1)
        return SwingUpMetrics(
            ph.t0, True, ph.t1 - ph.t0, x_max, E_start, float(pendulum_energy(Xc, p)), [float(v) for v in Xc]
        )
    return None


def parse_window(spec: str) -> tuple[str, float | None, float | None]:
    """Parse ``balance``, ``all`` or ``T0:T1`` (s from the start; either may be empty).

    Raises
    ------
    ValueError
        With the reason.
    """
    s = spec.strip().lower()
    if s in ("balance", "all"):
        return s, None, None
    if ":" not in s:
        raise ValueError(f"window must be balance, all or T0:T1 (seconds), got {spec!r}")
    a, b = s.split(":", 1)
    try:
        t0 = float(a) if a.strip() else None
        t1 = float(b) if b.strip() else None
    except ValueError:
        raise ValueError(f"window {spec!r}: T0 and T1 must be numbers of seconds") from None
    for v in (t0, t1):
        if v is not None and not math.isfinite(v):
            raise ValueError(f"window {spec!r}: T0 and T1 must be finite")
    if t0 is not None and t1 is not None and t1 <= t0:
        raise ValueError(f"window {spec!r}: T1 must be after T0")
    return "range", t0, t1


def select_window(
    t: np.ndarray, run_phases: list[Phase], spec: str
) -> tuple[float, float, str]:
    """The window ``[t0, t1]`` (s, run time) and how it was chosen.

    ``T0:T1`` counts from the first state; ``balance`` is the first balance
    phase, or the whole run (said so in the label) if there is none.
    """
    kind, a, b = parse_window(spec)
    start, end = float(t[0]), float(t[-1])
    if kind == "all":
        return start, end, "all"
    if kind == "range":
        t0 = start + (a if a is not None else 0.0)
        t1 = start + b if b is not None else end
        if t0 > end:
            raise ValueError(f"window {spec!r} starts after the run's end ({end - start:.3f} s)")
        return t0, min(t1, end), f"{t0 - start:g}:{min(t1, end) - start:g} s"
    bal = [ph for ph in run_phases if ph.mode == BALANCE]
    if not bal:
        why = "no mode topic" if not run_phases else "no balance phase"
        return start, end, f"all ({why})"
    ph = bal[0]
    return ph.t0, min(ph.t1, end), "balance"


@dataclass
class RunReport:
    """What ``sip analyze`` reports; :meth:`to_dict` is its ``--json``."""

    window: dict[str, Any]
    metrics: WindowMetrics
    swingup: SwingUpMetrics | None
    phases: list[Phase]
    faults: list[dict[str, Any]]
    counts: dict[str, int]
    undecodable: dict[str, int]
    storage: str
    recovered: bool
    warnings: list[str] = field(default_factory=list)
    t_start: float = 0.0
    disturbances: list[tuple[float, float]] = field(default_factory=list)
    param_changes: list[dict[str, Any]] = field(default_factory=list)
    pairing: list[PairingAudit] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, SI units; times relative to the first state (s)."""
        s = self.t_start

        def rel(v: float | None) -> float | None:
            return None if v is None else v - s

        m = asdict(self.metrics)
        m["t0"], m["t1"] = rel(m["t0"]), rel(m["t1"])
        sw = None
        if self.swingup is not None:
            sw = asdict(self.swingup)
            sw["t_start"] = rel(sw["t_start"])
        return {
            "window": self.window,
            "metrics": m,
            "units": {"x": "m", "alpha": "rad", "xdot": "m/s", "alphadot": "rad/s",
                      "Vmax": "V", "Vavg": "V", "Vint": "V s"},
            "swingup": sw,
            "phases": [{"mode": p.mode, "t0": rel(p.t0), "t1": rel(p.t1)} for p in self.phases],
            "faults": [{**f, "t": rel(f["t"])} for f in self.faults],
            "disturbances": [{"t": rel(t), "value": v} for t, v in self.disturbances],
            "param_changes": [{**c, "t": rel(c["t"])} for c in self.param_changes],
            "pairing": [{**asdict(a), "lags": {str(d): n for d, n in a.lags.items()}} for a in self.pairing],
            "counts": self.counts,
            "undecodable": self.undecodable,
            "storage": self.storage,
            "recovered": self.recovered,
            "warnings": self.warnings,
            "t_start": s,
        }

    def format_table(self) -> str:
        """A readable summary in the dissertation's units (mm, deg, mm/s, deg/s, V)."""
        m, s = self.metrics, self.t_start
        deg = 180.0 / math.pi
        scale = {"x": (1e3, "mm"), "alpha": (deg, "deg"), "xdot": (1e3, "mm/s"), "alphadot": (deg, "deg/s")}
        lines = [
            f"window: {self.window['label']}, {m.t0 - s:.3f} s to {m.t1 - s:.3f} s ({m.samples} states)",
            "",
            f"{'':10}{'max':>12}{'avg':>12}",
        ]
        for n in STATE_NAMES:
            k, unit = scale[n]
            lines.append(f"{'|' + n + '|':10}{m.max[n] * k:>12.4g}{m.avg[n] * k:>12.4g}  {unit}")
        lines += [
            f"{'|Vm|':10}{m.Vmax:>12.4g}{m.Vavg:>12.4g}  V",
            f"{'int|Vm|dt':10}{m.Vint:>12.4g}{'':>12}  V s",
            f"settling time of alpha (0.1 deg): {m.settling_time:.3f} s"
            + ("; the cart reached the end of the track" if m.left_track else ""),
            "",
        ]
        sw = self.swingup
        if sw is None:
            lines.append("swing-up: none in this run")
        elif not sw.caught:
            lines.append(f"swing-up: from {sw.t_start - s:.3f} s, not caught; |x|max {sw.x_max * 1e3:.4g} mm")
        else:
            lines.append(
                f"swing-up: from {sw.t_start - s:.3f} s, caught after {sw.time_to_catch:.3f} s; "
                f"|x|max {sw.x_max * 1e3:.4g} mm; energy {sw.E_start:.4g} J at start, {sw.E_catch:.4g} J at catch"
            )
        lines.append("modes: " + (", ".join(f"{p.mode} at {p.t0 - s:.3f} s" for p in self.phases) or "none recorded"))
        if self.disturbances:
            lines.append("disturbances (/sip/disturbance): " + ", ".join(
                f"{v:.4g} at {t - s:.3f} s" for t, v in self.disturbances))
        if self.param_changes:
            lines.append("parameter changes (/parameter_events):")
            lines += [f"  {c['t'] - s:.3f} s  {c['node']} {c['name']} = {c['value']}" for c in self.param_changes]
        else:
            lines.append("parameter changes: none")
        if self.faults:
            lines.append("faults:")
            lines += [f"  {f['t'] - s:.3f} s  {f['name']}: {f['message']}" for f in self.faults]
        else:
            lines.append("faults: none")
        if self.pairing:
            lines.append("answers (the tag of the state each carries, docs/nodes.md \"Pairing\"):")
            lines += [f"  {a.format_line()}" for a in self.pairing]
        lines.append(
            f"bag: {self.storage}{' (recovered)' if self.recovered else ''}, "
            + ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()))
        )
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def answer_audits(run: Any, run_phases: list[Phase], voltage_limit: float) -> list[PairingAudit]:
    """:func:`sip_control.analysis.pairing.audit_answers` of the controllers' topics and of ``/sip/voltage``.

    On ``/sip/voltage`` the supervisor's own values are exact zeros, and, untagged (a bag from before the
    supervisor tagged them), values at ``voltage_limit`` (clamped) and the commands of homing phases. Empty for
    a bag without state stamps or without answers.
    """
    stamps, recv = getattr(run, "stamp_ns", None), getattr(run, "recv_ns", None)
    if stamps is None or len(stamps) != len(run.t) or recv is None:
        return []
    out = []
    for topic, series in (("/sip/stabilizer/voltage", run.stabilizer), ("/sip/swingup/voltage", run.swingup),
                          ("/sip/voltage", run.command)):
        if not len(series):
            continue
        own = None
        if topic == "/sip/voltage":
            v = series.value
            own = (v == 0.0) | (np.abs(v) >= voltage_limit)
            for q in run_phases:
                if q.mode == HOMING:
                    own |= (series.t >= q.t0) & (series.t < q.t1)
        out.append(audit_answers(topic, series.value, series.recv_ns, stamps, recv, own))
    return out


def analyze_run(
    run: Any, window: str = "balance", p: PlantParams | None = None, track: float | None = None
) -> RunReport:
    """Everything ``sip analyze`` reports about a :class:`msg_adapters.bag.Run`.

    Parameters
    ----------
    run : msg_adapters.bag.Run
    window : str
        ``balance``, ``all`` or ``T0:T1`` (s from the first state).
    p : PlantParams, optional
        For the swing-up energy; default the config file's.
    track : float, optional
        Half length of the track (m); default the config file's.

    Raises
    ------
    ValueError
        A bad window, or a window without samples.
    """
    if p is None:
        from sip_plant.params import load_params

        p = load_params()
    t, X = run.t, run.X
    ph = phases(run.modes, float(t[-1]))
    t0, t1, label = select_window(t, ph, window)
    sel = (t >= t0) & (t <= t1)
    if not sel.any():
        raise ValueError(f"window {window!r} ({t0 - t[0]:.3f} s to {t1 - t[0]:.3f} s) holds no state")
    Vm = run.Vm()
    from sip_plant.params import load_limits

    limits = load_limits()
    if track is None:
        track = limits.track
    metrics = window_metrics(t[sel], X[sel], Vm[sel], track)
    faults = [{"t": f.t, "name": f.name, "message": f.message} for f in run.faults]
    for q in ph:
        if q.mode == FAULT and not any(abs(f["t"] - q.t0) < 0.1 for f in faults):
            faults.append({"t": q.t0, "name": "mode", "message": "supervisor entered fault"})
    faults.sort(key=lambda f: f["t"])
    return RunReport(
        window={"label": label, "spec": window, "t0": t0 - t[0], "t1": t1 - t[0]},
        metrics=metrics,
        swingup=swingup_metrics(t, X, ph, p),
        phases=ph,
        faults=faults,
        counts=dict(run.counts),
        undecodable=dict(run.undecodable),
        storage=run.storage,
        recovered=run.recovered,
        warnings=list(run.warnings),
        t_start=float(t[0]),
        disturbances=[(float(a), float(b)) for a, b in zip(run.disturbance.t, run.disturbance.value, strict=True)],
        param_changes=[{"t": c.t, "node": c.node, "name": c.name, "value": c.value}
                       for c in getattr(run, "param_changes", [])],
        pairing=answer_audits(run, ph, limits.voltage),
    )
