"""The stabilizing controllers of Chapter 3: LQR, three power-series laws, SDRE.

All laws act on the state ``X = [x, alpha, xdot, alphadot]`` (m, rad, m/s,
rad/s; ``alpha = 0`` upright) and return the motor voltage ``u = Vm`` (V),
before saturation. They minimize (or approximately minimize) the cost (3.4)

    J = int_0^inf (X^T Q X + R u^2) dt

for the model ``dX/dt = f(X) + B(X) u`` of :mod:`sip_plant.model`. With
``P`` the stabilizing solution of the algebraic Riccati equation (3.17) for
``(A0, B0, Q, R)``, ``K = R^-1 B0^T P`` and
``N = (A0^T - P B0 R^-1 B0^T)^-1``, the laws are (signs restored):

- ``lqr``: ``u = -K X``, the first term of the power series (3.16);
- ``power_series`` (3.32), constant ``B``:
  ``u = -R^-1 B0^T [P X - N P f3(X)]``;
- ``power_series_state_q`` (3.39), ``Q(X) = Q + Q2(X)``:
  ``u = -R^-1 B0^T [P X - N (P f3(X) + 1/2 Q2(X) X)]``;
- ``power_series_state_b`` (3.24), ``B(X) ~ B0 + B2(X)``:
  ``u = -R^-1 B(X)^T [P X + N (1/2 P B2 R^-1 B0^T P X + 1/2 P B0 R^-1 B2^T P X - P f3(X))]``;
- ``sdre``: ``u = -R^-1 B(X)^T P(X) X`` with ``P(X)`` solving the
  state-dependent Riccati equation for the SDC form ``A(X)`` of (3.2).

``f3``, ``B2`` and ``A(X)`` come from :func:`sip_plant.series.series`, which
derives them from the one model; nothing of the model is retyped here.

Every stabilizer validates its weights and precomputes its gains when it is
built; calling it is the fast path. ``stab(X)`` with ``X`` of shape ``(4,)``
returns a float, with shape ``(N, 4)`` an ndarray of shape ``(N,)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.linalg
import sympy as sp

from sip_plant import model
from sip_plant.params import PlantParams
from sip_plant.series import SYMBOLS, Series, series

__all__ = [
    "METHODS",
    "Q2_DEFAULT",
    "WeightError",
    "Stabilizer",
    "LQR",
    "PowerSeries",
    "PowerSeriesStateQ",
    "PowerSeriesStateB",
    "SDRE",
    "care_hamiltonian",
    "make_stabilizer",
    "validate_weights",
    "validate_q2",
    "solve_are",
]

METHODS = ("lqr", "power_series", "power_series_state_q", "power_series_state_b", "sdre")

#: The seed's Q2(X) = diag(5 x^2, 2 alpha^2, xdot^2, alphadot^2) (Fig. B.6).
Q2_DEFAULT = (5.0, 2.0, 1.0, 1.0)


class WeightError(ValueError):
    """The weights Q, R (or Q2) are unusable; the message says why."""


# ---------------------------------------------------------------- validation


def validate_weights(Q: Any, R: Any) -> tuple[np.ndarray, float]:
    """Check and normalize the weights of the cost (3.4).

    Parameters
    ----------
    Q : array_like, shape (4, 4) or (4,)
        State weight, or its diagonal; symmetric positive semidefinite.
    R : float or array_like of one element
        Input weight (1/V^2), a positive scalar.

    Returns
    -------
    Q : ndarray, shape (4, 4)
    R : float

    Raises
    ------
    WeightError
        Naming what is wrong: shape, non-finite entries, asymmetry,
        a negative eigenvalue, R not a positive scalar.
    """
    try:
        Qa = np.array(Q, dtype=float)
    except (TypeError, ValueError):
        raise WeightError(f"Q must be numeric (4x4 or its diagonal of 4), got {Q!r}") from None
    if Qa.shape == (4,):
        Qa = np.diag(Qa)
    elif Qa.shape != (4, 4):
        raise WeightError(f"Q must be 4x4 or its diagonal of 4 values, got shape {Qa.shape}")
    if not np.all(np.isfinite(Qa)):
        raise WeightError(f"Q has non-finite entries (NaN or inf): {Qa.tolist()}")
    scale = max(1.0, float(np.max(np.abs(Qa))))
    asym = float(np.max(np.abs(Qa - Qa.T)))
    if asym > 1e-10 * scale:
        raise WeightError(f"Q must be symmetric; max |Q - Q^T| = {asym:.3g}")
    Qa = 0.5 * (Qa + Qa.T)
    lam_min = float(np.min(np.linalg.eigvalsh(Qa)))
    if lam_min < -1e-10 * scale:
        raise WeightError(f"Q must be positive semidefinite; it has the eigenvalue {lam_min:.4g}")

    if isinstance(R, bool):
        raise WeightError(f"R must be a positive scalar, got {R!r}")
    try:
        Ra = np.array(R, dtype=float)
    except (TypeError, ValueError):
        raise WeightError(f"R must be a positive scalar, got {R!r}") from None
    if Ra.size != 1:
        raise WeightError(f"R must be a scalar (one input), got shape {Ra.shape}")
    r = float(Ra.reshape(()))
    if not math.isfinite(r):
        raise WeightError(f"R must be finite, got {r!r}")
    if r <= 0:
        raise WeightError(f"R must be > 0, got {r!r}")
    return Qa, r


def validate_q2(Q2: Any) -> np.ndarray:
    """Check the coefficients ``(q1, q2, q3, q4)`` of ``Q2(X)`` in (3.39).

    ``Q2(X) = diag(q1 x^2, q2 alpha^2, q3 xdot^2, q4 alphadot^2)``; the
    coefficients must be finite and >= 0 so that ``Q(X)`` stays positive
    semidefinite.

    Returns
    -------
    ndarray, shape (4,)

    Raises
    ------
    WeightError
    """
    if Q2 is None:
        return np.array(Q2_DEFAULT)
    try:
        q = np.array(Q2, dtype=float)
    except (TypeError, ValueError):
        raise WeightError(f"Q2 must be 4 numbers (q1, q2, q3, q4), got {Q2!r}") from None
    if q.shape != (4,):
        raise WeightError(f"Q2 must be 4 coefficients (q1, q2, q3, q4), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise WeightError(f"Q2 coefficients must be finite, got {q.tolist()}")
    if np.any(q < 0):
        raise WeightError(f"Q2 coefficients must be >= 0 (Q(X) positive semidefinite), got {q.tolist()}")
    return q


def _undetectable_modes(A: np.ndarray, Q: np.ndarray) -> list[complex]:
    """Eigenvalues of ``A`` with Re >= 0 that ``Q`` does not see (PBH test)."""
    bad = []
    for lam in np.linalg.eigvals(A):
        if lam.real < -1e-9:
            continue
        M = np.vstack([A - lam * np.eye(A.shape[0]), Q])
        if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.linalg.norm(M))) < A.shape[0]:
            bad.append(complex(lam))
    return bad


def solve_are(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray:
    """Stabilizing solution ``P`` of the ARE (3.17).

    ``P A + A^T P - P B R^-1 B^T P + Q = 0``.

    Parameters
    ----------
    A : ndarray, shape (4, 4)
    B : ndarray, shape (4,)
    Q : ndarray, shape (4, 4)
        Validated state weight.
    R : float
        Validated input weight.

    Returns
    -------
    ndarray, shape (4, 4)
        Symmetric, with ``A - B R^-1 B^T P`` Hurwitz.

    Raises
    ------
    WeightError
        If the pair ``(A, Q)`` is not detectable, or the solver fails, or its
        answer is not stabilizing.
    """
    bad = _undetectable_modes(A, Q)
    if bad:
        modes = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in bad)
        raise WeightError(
            "no stabilizing Riccati solution: the mode(s) "
            f"{modes} of A0 are not damped and not seen by Q (the pair (A0, Q) is not detectable)"
        )
    Bc = np.asarray(B, dtype=float).reshape(-1, 1)
    try:
        P = scipy.linalg.solve_continuous_are(A, Bc, Q, np.array([[R]]))
    except (np.linalg.LinAlgError, ValueError) as e:
        raise WeightError(f"no stabilizing Riccati solution for these Q, R: {e}") from None
    if not np.all(np.isfinite(P)):
        raise WeightError("no stabilizing Riccati solution for these Q, R: the solver returned non-finite P")
    P = 0.5 * (P + P.T)
    K = (Bc.T @ P / R).ravel()
    eig = np.linalg.eigvals(A - np.outer(Bc, K))
    if np.max(eig.real) >= 0:
        raise WeightError(
            "no stabilizing Riccati solution for these Q, R: closed-loop eigenvalue "
            f"{eig[np.argmax(eig.real)]:.4g} is not in the left half-plane"
        )
    return P


def _monomial_evaluator(expr: sp.Expr) -> Any:
    """Evaluate a polynomial in ``SYMBOLS`` on a batch ``X`` of shape (N, 4).

    The powers of each state are formed by repeated multiplication and shared
    between the monomials (numpy's ``**`` with an exponent above 2 is a
    general ``pow``, several times slower than a product).
    """
    terms = [(float(c), e) for e, c in sp.Poly(expr, *SYMBOLS).terms()]

    def evaluate(X: np.ndarray) -> np.ndarray:
        cols = [np.ascontiguousarray(X[:, i]) for i in range(4)]  # strided columns are slow
        powers: dict[tuple[int, int], np.ndarray] = {}

        def power(i: int, k: int) -> np.ndarray:
            if k == 1:
                return cols[i]
            if (i, k) not in powers:
                powers[(i, k)] = power(i, k - 1) * cols[i]
            return powers[(i, k)]

        total = np.zeros(X.shape[0])
        for c, e in terms:
            term = None
            for i, k in enumerate(e):
                if k:
                    term = power(i, k) if term is None else term * power(i, k)
            total += c * term if term is not None else c
        return total

    return evaluate


# --------------------------------------------------------------- the laws


class Stabilizer:
    """Base of the stabilizers: weights, Riccati solution, LQR gain.

    Parameters
    ----------
    p : PlantParams
    Q : array_like, shape (4, 4) or (4,)
        State weight of (3.4).
    R : float
        Input weight of (3.4) (1/V^2).

    Attributes
    ----------
    method : str
        One of :data:`METHODS`.
    Q : ndarray, shape (4, 4)
    R : float
    A0 : ndarray, shape (4, 4)
        Linearization (3.9).
    B0 : ndarray, shape (4,)
        Linear input vector (3.11) (m/s^2 / V and rad/s^2 / V).
    P : ndarray, shape (4, 4)
        Solution of the ARE (3.17).
    K : ndarray, shape (4,)
        LQR gain row, ``u_lqr = -K X`` (V per state unit).
    N : ndarray, shape (4, 4)
        ``(A0^T - P B0 R^-1 B0^T)^-1``, the factor of the higher-order terms.
    """

    method = ""

    def __init__(self, p: PlantParams, Q: Any, R: Any) -> None:
        self.p = p
        self.Q, self.R = validate_weights(Q, R)
        self.series: Series = series(p)
        self.A0 = self.series.A0
        self.B0 = self.series.B0
        self.P = solve_are(self.A0, self.B0, self.Q, self.R)
        self.K = self.B0 @ self.P / self.R
        self.N = np.linalg.inv(self.A0.T - np.outer(self.P @ self.B0, self.B0) / self.R)
        self._k = tuple(float(v) for v in self.K)

    def closed_loop_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of ``A0 - B0 K`` (1/s)."""
        return np.linalg.eigvals(self.A0 - np.outer(self.B0, self.K))

    def __call__(self, X: Any) -> float | np.ndarray:
        """The voltage for one state (float) or a batch ``(N, 4)`` (ndarray (N,)), in V."""
        X = np.asarray(X, dtype=float)
        if X.shape == (4,):
            x, a, v, w = X.tolist()
            return self._scalar(x, a, v, w)
        if X.ndim == 2 and X.shape[1] == 4:
            return self._batch(X)
        raise ValueError(f"state must have shape (4,) or (N, 4), got {X.shape}")

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        raise NotImplementedError

    def _batch(self, X: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        q = ", ".join(f"{v:g}" for v in np.diag(self.Q))
        return f"{type(self).__name__}(Q=diag({q}), R={self.R:g})"


class LQR(Stabilizer):
    """Linear quadratic regulator, ``u = -R^-1 B0^T P X = -K X`` ((3.5) with (3.16))."""

    method = "lqr"

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        k0, k1, k2, k3 = self._k
        return -(k0 * x + k1 * a + k2 * v + k3 * w)

    def _batch(self, X: np.ndarray) -> np.ndarray:
        return -(X @ self.K)


class PowerSeries(Stabilizer):
    """Power-series law with constant B, (3.32).

    ``u = -R^-1 B0^T [P X - N P f3(X)] = -K X + G f3(X)``, with the row
    ``G = R^-1 B0^T N P`` precomputed and ``G f3(X)`` expanded once into a
    single cubic polynomial of the state (from the symbolic ``f3`` of the
    model), evaluated with floats on one state and with numpy on a batch.
    """

    method = "power_series"

    def __init__(self, p: PlantParams, Q: Any, R: Any) -> None:
        super().__init__(p, Q, R)
        self.G = self.B0 @ self.N @ self.P / self.R
        # G f3(X) is one cubic polynomial of the state: build it once from the
        # symbolic f3 of the model and evaluate it without forming f3.
        cubic = sp.expand(sum(float(g) * fi for g, fi in zip(self.G, self.series.f3_expr, strict=True)))
        self._cubic_scalar = sp.lambdify(SYMBOLS, cubic, modules="math")
        self._cubic_batch = _monomial_evaluator(cubic)

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        k0, k1, k2, k3 = self._k
        return self._cubic_scalar(x, a, v, w) - (k0 * x + k1 * a + k2 * v + k3 * w)

    def _batch(self, X: np.ndarray) -> np.ndarray:
        return self._cubic_batch(X) - X @ self.K


class PowerSeriesStateQ(PowerSeries):
    """Power-series law with state-dependent Q, (3.39).

    ``Q(X) = Q + Q2(X)``, ``Q2(X) = diag(q1 x^2, q2 alpha^2, q3 xdot^2, q4 alphadot^2)``;
    ``u = -R^-1 B0^T [P X - N (P f3(X) + 1/2 Q2(X) X)]
        = -K X + G f3(X) + H [q1 x^3, q2 alpha^3, q3 xdot^3, q4 alphadot^3]``
    with ``G = R^-1 B0^T N P`` and ``H = 1/2 R^-1 B0^T N`` precomputed
    (``H`` already multiplied by the coefficients).

    Parameters
    ----------
    Q2 : sequence of 4 floats, optional
        ``(q1, q2, q3, q4)``, default the seed's ``(5, 2, 1, 1)``.
    """

    method = "power_series_state_q"

    def __init__(self, p: PlantParams, Q: Any, R: Any, Q2: Any = None) -> None:
        self.Q2 = validate_q2(Q2)
        super().__init__(p, Q, R)
        self.H = 0.5 * (self.B0 @ self.N / self.R) * self.Q2
        self._h = tuple(float(v) for v in self.H)

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        h0, h1, h2, h3 = self._h
        return super()._scalar(x, a, v, w) + h0 * x**3 + h1 * a**3 + h2 * v**3 + h3 * w**3

    def _batch(self, X: np.ndarray) -> np.ndarray:
        return super()._batch(X) + (X * X * X) @ self.H


class PowerSeriesStateB(Stabilizer):
    """Power-series law with state-dependent B, (3.24).

    With ``B(X) ~ B0 + B2(X)`` (the series of (3.10) to second order),
    ``y = P X``, ``s0 = R^-1 B0^T P X = K X`` and ``s2 = R^-1 B2^T P X``:

    ``u = -R^-1 (B0 + B2)^T [y + 1/2 s0 NP B2 + 1/2 s2 NP B0 - NP f3(X)]``,
    ``NP = N P`` precomputed (and ``NP B0``). The outer factor is ``B(X)^T``
    as in the seed's MATLAB expression of Fig. B.5, truncated to its series.
    """

    method = "power_series_state_b"

    def __init__(self, p: PlantParams, Q: Any, R: Any) -> None:
        super().__init__(p, Q, R)
        self.NP = self.N @ self.P
        self._NP = tuple(tuple(float(v) for v in row) for row in self.NP)
        self._NPB0 = tuple(float(v) for v in self.NP @ self.B0)
        self._P = tuple(tuple(float(v) for v in row) for row in self.P)
        self._B0 = tuple(float(v) for v in self.B0)
        self._f3 = self.series.f3_scalar
        self._B2 = self.series.B2_scalar

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        r = self.R
        y = [row[0] * x + row[1] * a + row[2] * v + row[3] * w for row in self._P]
        b2 = self._B2(x, a, v, w)
        f3 = self._f3(x, a, v, w)
        k0, k1, k2, k3 = self._k
        s0 = k0 * x + k1 * a + k2 * v + k3 * w
        s2 = (b2[0] * y[0] + b2[1] * y[1] + b2[2] * y[2] + b2[3] * y[3]) / r
        # c = 1/2 s0 B2 - f3, so that z = y + NP c + 1/2 s2 NP B0
        c = [0.5 * s0 * b2[i] - f3[i] for i in range(4)]
        u = 0.0
        for i in range(4):
            row = self._NP[i]
            zi = y[i] + row[0] * c[0] + row[1] * c[1] + row[2] * c[2] + row[3] * c[3]
            zi += 0.5 * s2 * self._NPB0[i]
            u += (self._B0[i] + b2[i]) * zi
        return -u / r

    def _batch(self, X: np.ndarray) -> np.ndarray:
        r = self.R
        y = X @ self.P  # P symmetric
        b2 = self.series.B2(X)
        f3 = self.series.f3(X)
        s0 = X @ self.K
        s2 = np.einsum("ni,ni->n", b2, y) / r
        c = 0.5 * s0[:, None] * b2 - f3
        z = y + c @ self.NP.T + 0.5 * s2[:, None] * (self.NP @ self.B0)
        return -np.einsum("ni,ni->n", self.B0 + b2, z) / r


def care_hamiltonian(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> np.ndarray | None:
    """Stabilizing ARE solution from the stable invariant subspace of the Hamiltonian.

    ``H = [[A, -B R^-1 B^T], [-Q, -A^T]]``; with ``[V1; V2]`` the eigenvectors
    of its 4 eigenvalues of negative real part, ``P = V2 V1^-1`` solves
    ``P A + A^T P - P B R^-1 B^T P + Q = 0`` (Laub's method with an
    eigendecomposition in place of the ordered Schur form: about ten times
    faster than :func:`scipy.linalg.solve_continuous_are` on a 4x4 problem).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,)
    Q : ndarray, shape (n, n)
    R : float

    Returns
    -------
    ndarray, shape (n, n), or None
        None when there is no stabilizing solution or it is ill-determined
        (Hamiltonian eigenvalues on the imaginary axis, singular ``V1``,
        a non-symmetric or non-finite result).
    """
    n = A.shape[0]
    H = np.empty((2 * n, 2 * n))
    H[:n, :n] = A
    H[:n, n:] = np.outer(B, B) / (-R)
    H[n:, :n] = -Q
    H[n:, n:] = -A.T
    try:
        w, V = np.linalg.eig(H)
    except np.linalg.LinAlgError:
        return None
    order = np.argsort(w.real)
    scale = max(1.0, float(np.max(np.abs(w))))
    if w.real[order[n - 1]] > -1e-9 * scale or w.real[order[n]] < 1e-9 * scale:
        return None
    stable = order[:n]
    V1, V2 = V[:n, stable], V[n:, stable]
    if np.linalg.cond(V1) > 1e10:
        return None
    P = np.linalg.solve(V1.T, V2.T).T
    if not np.all(np.isfinite(P)):
        return None
    P_real = P.real
    sym = float(np.max(np.abs(P_real - P_real.T)))
    big = float(np.max(np.abs(P_real)))
    if float(np.max(np.abs(P.imag))) > 1e-8 * big or sym > 1e-8 * big:
        return None
    return 0.5 * (P_real + P_real.T)


class SDRE(Stabilizer):
    """State-dependent Riccati equation controller.

    At every call, with ``A(X)`` the SDC form of (3.2) (``f(X) = A(X) X``,
    :attr:`sip_plant.series.Series.sdc`) and ``B(X)`` of (3.3)
    (:func:`sip_plant.model.B`), solve

    ``P A(X) + A(X)^T P - P B(X) R^-1 B(X)^T P + Q = 0``

    and apply ``u = -R^-1 B(X)^T P(X) X``. This is the method the seed calls
    computationally intense: one 4x4 Riccati solve per evaluation.

    The solve uses :func:`care_hamiltonian` (``solver="hamiltonian"``, the
    default) or :func:`scipy.linalg.solve_continuous_are`
    (``solver="scipy"``, Schur method with balancing, ~10x slower). If the
    solve fails at a state (no stabilizing or a non-finite solution), the
    law falls back to the constant LQR gain, ``u = -K X``, for that
    evaluation and counts it in :attr:`fallbacks`.

    Parameters
    ----------
    solver : {"hamiltonian", "scipy"}

    Attributes
    ----------
    fallbacks : int
        Number of evaluations that used the LQR gain instead.
    """

    method = "sdre"
    SOLVERS = ("hamiltonian", "scipy")

    def __init__(self, p: PlantParams, Q: Any, R: Any, solver: str = "hamiltonian") -> None:
        if solver not in self.SOLVERS:
            raise ValueError(f"unknown Riccati solver {solver!r}; choose one of {', '.join(self.SOLVERS)}")
        super().__init__(p, Q, R)
        self.solver = solver
        self.fallbacks = 0
        self._Rm = np.array([[self.R]])
        self._sdc = self.series.sdc

    def riccati(self, X: np.ndarray) -> np.ndarray | None:
        """``P(X)``, the stabilizing solution at the state ``X``, or None if there is none."""
        return self._solve(np.asarray(X, dtype=float))[0]

    def _solve(self, X: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        A = self._sdc(X)
        Bx = model.B(X, self.p)
        if self.solver == "hamiltonian":
            return care_hamiltonian(A, Bx, self.Q, self.R), Bx
        try:
            P = scipy.linalg.solve_continuous_are(A, Bx.reshape(4, 1), self.Q, self._Rm)
        except (np.linalg.LinAlgError, ValueError):
            return None, Bx
        return (P if np.all(np.isfinite(P)) else None), Bx

    def gain(self, X: np.ndarray) -> np.ndarray:
        """The state-dependent gain row ``R^-1 B(X)^T P(X)`` (or ``K`` on failure)."""
        P, Bx = self._solve(np.asarray(X, dtype=float))
        if P is None:
            self.fallbacks += 1
            return self.K
        return Bx @ P / self.R

    def _scalar(self, x: float, a: float, v: float, w: float) -> float:
        X = np.array((x, a, v, w))
        return -float(self.gain(X) @ X)

    def _batch(self, X: np.ndarray) -> np.ndarray:
        return np.array([-float(self.gain(Xi) @ Xi) for Xi in X])


_CLASSES = {
    "lqr": LQR,
    "power_series": PowerSeries,
    "power_series_state_q": PowerSeriesStateQ,
    "power_series_state_b": PowerSeriesStateB,
    "sdre": SDRE,
}


def make_stabilizer(method: str, p: PlantParams, Q: Any, R: Any, Q2: Any = None) -> Stabilizer:
    """Build a stabilizer by name.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    p : PlantParams
    Q : array_like, shape (4, 4) or (4,)
        State weight (or its diagonal) of (3.4).
    R : float
        Input weight of (3.4) (1/V^2).
    Q2 : sequence of 4 floats, optional
        Coefficients of ``Q2(X)`` for ``power_series_state_q`` (3.39);
        default ``(5, 2, 1, 1)``. Validated for every method, used by that one.

    Returns
    -------
    Stabilizer

    Raises
    ------
    WeightError
        Unknown method, or bad weights (see :func:`validate_weights`,
        :func:`validate_q2`, :func:`solve_are`).
    """
    if method not in _CLASSES:
        raise WeightError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    q2 = validate_q2(Q2)
    if method == "power_series_state_q":
        return PowerSeriesStateQ(p, Q, R, q2)
    return _CLASSES[method](p, Q, R)
