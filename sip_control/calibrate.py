"""Fit model parameters to a recorded run, as section 2.3 compares model and apparatus.

Method: multiple shooting. The record is cut into segments; each segment is
simulated with the model from its own initial state under the recorded
applied voltage (held between samples, as the plant holds it), and the
simulated cart position and pendulum angle are compared with the measured
ones. The unknowns are the chosen parameters (``Beq`` and ``Bp`` by default)
and the initial state of every segment; :func:`scipy.optimize.least_squares`
minimizes the weighted residuals. Only positions enter the residuals: they
are what the encoders measure; the rates of a bag are estimates.

Short segments keep the fit well posed for an unstable or lightly damped
system (a single long simulation would diverge from the record whatever the
parameters); the segments' states are free, so no velocity estimate biases
the result. The confidence of each parameter comes from the Jacobian at the
solution: ``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from sip_plant.integrate import rk4_step
from sip_plant.params import ParameterError, PlantParams

__all__ = ["CalibrationResult", "calibrate", "calibrate_bag", "excitation_run", "FITTABLE"]

FITTABLE = tuple(f.name for f in fields(PlantParams) if f.name != "g")


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    names : list of str
        Fitted parameters.
    values, std : ndarray
        Estimates and their standard deviations (SI units of each parameter).
    nominal : ndarray
        The starting values (from the parameter file).
    rms_x, rms_alpha : float
        RMS residuals of cart position (m) and pendulum angle (rad).
    segments : int
        Number of shooting segments.
    samples : int
        Samples used.
    success : bool
    message : str
    t, x_res, alpha_res : ndarray
        Residuals at the solution per sample, for the residual plot.
    """

    names: list[str]
    values: np.ndarray
    std: np.ndarray
    nominal: np.ndarray
    rms_x: float
    rms_alpha: float
    segments: int
    samples: int
    success: bool
    message: str
    t: np.ndarray = field(repr=False)
    x_res: np.ndarray = field(repr=False)
    alpha_res: np.ndarray = field(repr=False)
    x_sim: np.ndarray = field(repr=False)
    alpha_sim: np.ndarray = field(repr=False)

    def as_dict(self) -> dict:
        return {
            "parameters": {
                n: {
                    "value": float(v),
                    "std": float(s),
                    "ci95": [float(v - 1.96 * s), float(v + 1.96 * s)],
                    "nominal": float(n0),
                }
                for n, v, s, n0 in zip(self.names, self.values, self.std, self.nominal, strict=True)
            },
            "rms_x_m": self.rms_x,
            "rms_alpha_rad": self.rms_alpha,
            "segments": self.segments,
            "samples": self.samples,
            "success": self.success,
            "message": self.message,
        }


#: Longest step (s) a fitted segment may contain: over a shorter one (a loaded loop that published
#: late, or states lost) the voltage is taken as held, as the plant holds it; a longer one is a gap.
MAX_GAP = 0.25


def _unwrap_angle(alpha: np.ndarray) -> np.ndarray:
    return np.unwrap(alpha)


def calibrate(
    t: np.ndarray,
    X: np.ndarray,
    Vm: np.ndarray,
    p0: PlantParams,
    names: tuple[str, ...] = ("Beq", "Bp"),
    segment: float = 1.0,
    substeps: int = 2,
    sigma_x: float = 2.275e-5,
    sigma_alpha: float = 2 * np.pi / 4096,
) -> CalibrationResult:
    """Least-squares fit of model parameters to a record.

    Parameters
    ----------
    t : ndarray, shape (K,)
        Sample times (s). Real-time records are fine: the steps may vary
        (jitter), a duplicated state is dropped, and a segment across a gap
        longer than :data:`MAX_GAP` is left out of the fit; shorter late or
        lost samples are integrated over their own length.
    X : ndarray, shape (K, 4)
        Measured states; ``x`` (m) and ``alpha`` (rad) are fitted, the rates
        only seed the segments' initial states.
    Vm : ndarray, shape (K,)
        Applied voltage held from ``t[k]`` to ``t[k+1]`` (V).
    p0 : PlantParams
        Starting values; the parameters not in ``names`` stay fixed.
    names : tuple of str
        Parameters to fit, from :data:`FITTABLE`.
    segment : float
        Length of a shooting segment (s).
    substeps : int
        RK4 steps per sample.
    sigma_x, sigma_alpha : float
        Residual scales (m, rad): one encoder count by default.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ValueError
        For unknown parameter names, inconsistent arrays or too short a record.
    """
    t = np.asarray(t, float)
    X = np.asarray(X, float)
    Vm = np.asarray(Vm, float)
    K = len(t)
    if X.shape != (K, 4) or Vm.shape != (K,):
        raise ValueError(f"t, X, Vm must have shapes (K,), (K, 4), (K,); got {t.shape}, {X.shape}, {Vm.shape}")
    bad = [n for n in names if n not in FITTABLE]
    if bad or not names:
        raise ValueError(f"cannot fit {', '.join(bad) or 'nothing'}; choose from {', '.join(FITTABLE)}")
    if not (np.all(np.isfinite(X[:, :2])) and np.all(np.isfinite(Vm))):
        raise ValueError("the record holds non-finite positions or voltages")
    order = np.argsort(t, kind="stable")
    t, X, Vm = t[order], X[order], Vm[order]
    keep = np.concatenate([[True], np.diff(t) > 1e-9])  # a state received twice counts once
    t, X, Vm = t[keep], X[keep], Vm[keep]
    K = len(t)
    steps = np.diff(t)
    Ts = float(np.median(steps)) if K > 1 else 0.0
    if not Ts > 0:
        raise ValueError("the record's times do not advance")
    L = max(2, int(round(segment / Ts)))
    starts = np.arange((K - 1) // L) * L
    idx = starts[:, None] + np.arange(L + 1)[None, :]  # (S, L+1) sample indices
    # a segment across a gap of dropped states would integrate a voltage that was not held: left out
    idx = idx[np.max(steps[idx[:, :-1]], axis=1) <= MAX_GAP] if len(idx) else idx
    S = len(idx)
    if S < 1:
        raise ValueError(f"record too short: {K} samples for segments of {L} without a gap")
    h = Ts / substeps  # the integration step, at most
    n_sub = np.maximum(1, np.ceil(np.max(steps[idx[:, :-1]], axis=0) / h * (1 - 1e-9)).astype(int))  # (L,)
    dt = steps[idx[:, :-1]] / n_sub  # (S, L): each sample's own step, in n_sub[k] RK4 steps
    alpha = _unwrap_angle(X[:, 1])
    x_meas, a_meas, u_seg = X[idx, 0], alpha[idx], Vm[idx[:, :-1]]
    nominal = np.array([getattr(p0, n) for n in names])
    scale = np.where(nominal != 0, np.abs(nominal), 1.0)
    state_scale = np.array([0.01, 0.01, 0.1, 0.5])

    def simulate(theta: np.ndarray, Z0: np.ndarray) -> np.ndarray:
        try:
            p = p0.replace(**{n: float(v) for n, v in zip(names, theta * scale, strict=True)})
        except ParameterError:
            return np.full((S, L + 1, 2), 1e3)
        Z = Z0.copy()
        out = np.empty((S, L + 1, 2))
        out[:, 0] = Z[:, :2]
        with np.errstate(over="ignore", invalid="ignore"):
            for k in range(L):
                for _ in range(n_sub[k]):
                    Z = rk4_step(Z, u_seg[:, k], dt[:, k], p)
                out[:, k + 1] = Z[:, :2]
        return np.nan_to_num(out, nan=1e3, posinf=1e3, neginf=-1e3)

    def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return z[: len(names)], z[len(names) :].reshape(S, 4) * state_scale

    def residuals(z: np.ndarray) -> np.ndarray:
        theta, Z0 = unpack(z)
        sim = simulate(theta, Z0)
        r = np.stack([(sim[..., 0] - x_meas) / sigma_x, (sim[..., 1] - a_meas) / sigma_alpha], axis=-1)
        return r.ravel()

    Z0 = X[idx[:, 0]].copy()
    Z0[:, 1] = alpha[idx[:, 0]]
    z0 = np.concatenate([nominal / scale, (Z0 / state_scale).ravel()])
    # sparsity: a segment's residuals depend on the parameters and on its own state
    n_res = S * (L + 1) * 2
    sparsity = lil_matrix((n_res, len(z0)), dtype=int)
    sparsity[:, : len(names)] = 1
    for s in range(S):
        rows = slice(s * (L + 1) * 2, (s + 1) * (L + 1) * 2)
        sparsity[rows, len(names) + 4 * s : len(names) + 4 * s + 4] = 1
    sol = least_squares(residuals, z0, jac_sparsity=sparsity, x_scale="jac", method="trf")
    theta, Zf = unpack(sol.x)
    dof = max(1, n_res - len(z0))
    s2 = 2 * sol.cost / dof
    J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
        std = np.sqrt(np.clip(np.diag(cov)[: len(names)], 0, None)) * scale
    except np.linalg.LinAlgError:
        std = np.full(len(names), np.nan)
    sim = simulate(theta, Zf)
    xr = (sim[..., 0] - x_meas)[:, 1:].ravel()
    ar = (sim[..., 1] - a_meas)[:, 1:].ravel()
    return CalibrationResult(
        names=list(names),
        values=theta * scale,
        std=std,
        nominal=nominal,
        rms_x=float(np.sqrt(np.mean(xr**2))),
        rms_alpha=float(np.sqrt(np.mean(ar**2))),
        segments=S,
        samples=S * L + 1,
        success=bool(sol.success),
        message=str(sol.message),
        t=t[idx[:, 1:]].ravel(),
        x_res=xr,
        alpha_res=ar,
        x_sim=sim[..., 0].ravel(),
        alpha_sim=sim[..., 1].ravel(),
    )


def calibrate_bag(
    path: str,
    p0: PlantParams,
    names: tuple[str, ...] = ("Beq", "Bp"),
    segment: float = 1.0,
    window: tuple[float, float] | None = None,
) -> CalibrationResult:
    """:func:`calibrate` on a recorded run: its states and the voltage the plant applied.

    Parameters
    ----------
    path : str
        The bag (see :func:`msg_adapters.bag.read_run`).
    p0, names, segment
        As :func:`calibrate`.
    window : (float, float), optional
        Only the samples with ``t0 <= t <= t1`` (s, the run's time).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    msg_adapters.bag.BagError
        The bag cannot be read.
    ValueError
        The bag has no ``/sip/applied_voltage`` (the input is unknown), or too
        few samples to fit.
    """
    from msg_adapters.bag import read_run

    run = read_run(path)
    if len(run.applied) == 0:
        raise ValueError("the bag has no /sip/applied_voltage: the input is unknown")
    t, X = run.t, run.X
    Vm = run.applied.hold(t)
    # the fit integrates over the steps between the stamps: from the exact (integer ns) stamps, since the
    # first state, not from float seconds since the epoch (about 0.2 us resolution, 1e-4 of a 2 ms step)
    elapsed = run.elapsed()
    if window is not None:
        keep = (t >= window[0]) & (t <= window[1])
        X, Vm, elapsed = X[keep], Vm[keep], elapsed[keep]
    return calibrate(elapsed, X, Vm, p0, names=names, segment=segment)


def excitation_run(
    p: PlantParams,
    duration: float = 20.0,
    rate: float = 500.0,
    dt: float = 1e-3,
    amplitude: float = 1.5,
    seed: int = 0,
    counts: tuple[float, float] | None = (2.275e-5, 2 * np.pi / 4096),
    noise_counts: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A calibration experiment on the simulated plant.

    The pendulum hangs and starts with a swing; the cart is driven by a
    multisine voltage (0.3-3 Hz, random phases) for the first half and left
    free for the second, so that both the cart's damping (forced response)
    and the pendulum's (free decay) show in the record.

    Parameters
    ----------
    p : PlantParams
        The "true" plant.
    duration, rate, dt : float
        Record length (s), sample rate (Hz), integration step (s).
    amplitude : float
        Peak of each sine (V).
    seed : int
    counts : (float, float) or None
        Encoder resolutions of cart (m) and pendulum (rad); None for exact.
    noise_counts : float
        Standard deviation of added measurement noise, in counts.

    Returns
    -------
    t, X_meas, Vm : ndarray
        Times, measured states (quantized positions; rates by differences of
        the measured positions), and applied voltage per sample.
    """
    from sip_plant.integrate import Plant, steps_per_sample
    from sip_plant.params import Limits

    rng = np.random.default_rng(seed)
    Ts = 1.0 / rate
    n = steps_per_sample(Ts, dt)
    K = int(round(duration * rate)) + 1
    t = np.arange(K) * Ts
    freqs = np.array([0.3, 0.55, 0.8, 1.3, 2.0, 3.0])
    phases = rng.uniform(0, 2 * np.pi, len(freqs))
    Vm = amplitude * np.sin(2 * np.pi * freqs[None, :] * t[:, None] + phases).sum(axis=1) / 2.0
    Vm[t > duration / 2] = 0.0
    plant = Plant(p, np.array([0.0, np.pi - 0.6, 0.0, 0.0]), dt, Limits())
    X = np.empty((K, 4))
    for k in range(K):
        X[k] = plant.X
        plant.advance(Vm[k], n)
    Vm = np.asarray(plant.saturate(Vm))
    Xm = X.copy()
    if counts is not None:
        for i, c in enumerate(counts):
            Xm[:, i] = c * np.round((X[:, i] + noise_counts * c * rng.standard_normal(K)) / c)
    Xm[1:, 2:] = np.diff(Xm[:, :2], axis=0) / Ts
    Xm[0, 2:] = Xm[1, 2:]
    Xm[:, 1] = (Xm[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return t, Xm, Vm
