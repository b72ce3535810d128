"""Energy-based swing-up of the pendulum on a finite track (Chapter 4).

Three laws (and a fourth built on them), rebuilt from what survives of the dissertation's Chapter 4 (its text
stops after (4.2)); ``docs/swingup.md`` derives each with its Lyapunov
argument. All three compute a voltage ``Vm`` from the state
``X = [x, alpha, xdot, alphadot]`` through the model of
:mod:`sip_plant.model`, with the DC motor, ``Beq`` and back-EMF:

``"energy"`` (4.17)
    Astrom-Furuta energy control with ``V = 1/2 (Ep - E_ref)^2``: the cart
    acceleration ``a = min(mu |Ep - E_ref| / (Mp lp), a_max) sg(X)``, where
    ``sg(X)`` is the energy-pumping sign on the free part of the track and
    brakes the cart (at ``a_max``) when it would otherwise stop beyond
    ``eta * track`` (Fig. 4.1); the acceleration is turned into a voltage
    by inverting the model (section 4.1.2).
``"robust"`` (4.28)
    A modified Lyapunov function ``V = 1/2 e^2 + 1/2 kappa z^2`` with
    ``e = (Ep - E_ref) / (Mp lp)`` and ``z`` the distance by which the
    cart's stopping point lies beyond ``eta * track``: the track is a term
    of ``V``, and one switching function ``sign(w)`` trades energy against
    track, instead of the override of ``sg``.
``"damped"`` (4.42)
    The law of (4.17) with the pendulum's viscous damping ``Bp`` compensated
    in ``dEp/dt`` and a proportional-derivative pull of the cart to the
    centre.
``"approach"`` ((4.42) with a catch approach)
    (4.42), and near upright the LQR's own law ``-K X`` where its Lyapunov
    function ``X' P X`` is moderate, so that the state enters the certified
    catch region of :mod:`sip_control.catch`.

The gains are constructor parameters, validated; the dissertation's values are the
defaults where they apply. Every law takes one state ``(4,)`` (returns a
float) or a batch ``(N, 4)`` (returns an ``(N,)`` array).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from sip_control.defaults import SOFT_LIMIT
from sip_control.swingup.track import as_result, outer_zone, sg, sign, voltage_for_acceleration
from sip_plant.model import pendulum_energy
from sip_plant.params import PlantParams

__all__ = [
    "SWINGUP_LAWS",
    "DEFAULT_GAINS",
    "EnergySwingup",
    "RobustSwingup",
    "DampedSwingup",
    "ApproachSwingup",
    "make_swingup",
    "check_gains",
    "sg",
    "voltage_for_acceleration",
]


@dataclass(frozen=True)
class _Gain:
    """What one gain may be: its default, bounds and unit (for messages and docs)."""

    default: float
    unit: str
    meaning: str
    low: float = 0.0
    high: float = math.inf
    low_open: bool = True   # gain > low (True) or gain >= low (False)
    high_open: bool = True  # gain < high (True) or gain <= high (False)

    def check(self, name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected a number, got {value!r}")
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {value!r}")
        if v < self.low or (self.low_open and v == self.low):
            raise ValueError(f"{name}: must be {'>' if self.low_open else '>='} {self.low:g}, got {v:g}")
        if v > self.high or (self.high_open and v == self.high):
            raise ValueError(f"{name}: must be {'<' if self.high_open else '<='} {self.high:g}, got {v:g}")
        return v


_TRACK = _Gain(SOFT_LIMIT, "m", "usable half length of the track (the supervisor's soft limit)")


class _Law:
    """Common part of the three laws: gains, validation, batching."""

    name: ClassVar[str]
    equation: ClassVar[str]
    GAINS: ClassVar[dict[str, _Gain]]

    def __init__(self, p: PlantParams, **gains: float) -> None:
        self.p = p
        values = self.check(gains)
        for k, v in values.items():
            setattr(self, k, v)
        self.gains = values
        self._adapt_state: tuple[np.ndarray, ...] | None = None

    @classmethod
    def check(cls, gains: dict[str, Any]) -> dict[str, float]:
        """Validate gains; return the full set with defaults filled in.

        Raises
        ------
        ValueError
            Naming the gain that is unknown, not a number or out of range.
        """
        allowed = dict(cls.GAINS, track=_TRACK)
        unknown = sorted(set(gains) - set(allowed))
        if unknown:
            raise ValueError(
                f"law {cls.name!r}: unknown gain(s) {', '.join(unknown)}; "
                f"its gains are {', '.join(allowed)}"
            )
        out = {k: g.default for k, g in allowed.items()}
        for k, v in gains.items():
            out[k] = allowed[k].check(k, v)
        return out

    def voltage(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def target(self, X: np.ndarray) -> np.ndarray | float:
        """The energy target for the state(s) ``X`` (J); adapted once per swing if ``adapt > 0``.

        With ``adapt = 0`` it is ``E_ref``. Otherwise the law keeps, per
        trajectory, a target that starts at ``E_ref`` and is corrected from
        what the pendulum does, so that an error of the model's ``lp`` or
        ``Mp`` (which shifts the true energy at a given computed ``Ep``)
        does not leave it short of the top or passing it too fast:

        - a turning point in the upper half (``cos alpha > 0``,
          ``alphadot`` changes sign) after a passage through the bottom
          (``cos alpha < -0.9``) with ``Ep`` within ``0.05 J`` of the target
          means the pendulum fell short by the potential energy
          ``Mp lp g (1 - cos alpha)``: the target rises by ``adapt`` times that;
        - a passage through upright faster than ``1.5 sqrt(2 E_ref / Jp)``
          means it has too much: the target falls by ``adapt`` times
          ``1/2 Jp alphadot^2 - E_ref``.

        One correction per swing (the pendulum must pass the bottom at the
        target energy in between); the target stays within
        ``E_ref +- 0.3 J``. The law is then stateful: call it with the
        states of one run in order (as the node and the simulations do); a
        batch of a new shape starts afresh.
        """
        if self.adapt == 0.0:
            return self.E_ref
        p = self.p
        al, ad = X[..., 1], X[..., 3]
        c = np.cos(al)
        st = self._adapt_state
        if st is None or st[0].shape != np.shape(al):
            st = (np.full(np.shape(al), self.E_ref), np.array(ad, dtype=float), np.array(np.sin(al)),
                  np.zeros(np.shape(al), dtype=bool))
        Et, ad_prev, s_prev, armed = st
        s = np.sin(al)
        Ep = pendulum_energy(X, p)
        bottom = c < -0.9
        armed = np.where(bottom, np.abs(Ep - Et) < 0.05, armed)
        short = armed & (c > 0) & (ad * ad_prev < 0)
        fast_rate = 1.5 * math.sqrt(2.0 * max(self.E_ref, 1e-3) / p.Jp)
        over = armed & (c > 0) & (s * s_prev < 0) & (np.abs(ad) > fast_rate)
        Et = np.where(short, Et + self.adapt * p.Mp * p.lp * p.g * (1.0 - c), Et)
        Et = np.where(over, Et - self.adapt * (0.5 * p.Jp * ad**2 - self.E_ref), Et)
        Et = np.clip(Et, self.E_ref - 0.3, self.E_ref + 0.3)
        armed = armed & ~(short | over)
        self._adapt_state = (Et, np.array(ad, dtype=float), s, armed)
        return Et if np.ndim(Et) else float(Et)

    def __call__(self, X: np.ndarray) -> np.ndarray | float:
        """Motor voltage (V) for a state ``(4,)`` or a batch ``(N, 4)``; not saturated."""
        X = np.asarray(X, dtype=float)
        if X.shape[-1] != 4:
            raise ValueError(f"state must have 4 components [x, alpha, xdot, alphadot], got shape {X.shape}")
        return as_result(self.voltage(X))

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={v:g}" for k, v in self.gains.items())
        return f"{type(self).__name__}({g})"


class EnergySwingup(_Law):
    """Astrom-Furuta energy control on a finite track, (4.17).

    ``a = A(X) sg(X)`` with ``A = min(mu |Ep - E_ref| / (Mp lp), a_max)`` on
    the free track and ``A = a_max`` where :func:`outer_zone` brakes;
    ``Vm = (a - a0(X)) / b(alpha)`` (:func:`voltage_for_acceleration`).

    Parameters
    ----------
    p : PlantParams
        The parameters the controller assumes.
    mu : float
        Energy gain (-), > 0: ``mu |Ep| / (Mp lp)`` is an acceleration.
    E_ref : float
        Energy the pendulum is brought to (J), in (-1, 1); 0 is upright at rest.
    eta : float
        Fraction of the usable track the cart may use (-), in (0, 1).
    a_max : float
        Largest acceleration asked for, and the braking one (m/s^2), > 0.
    rho : float
        The stopping point is computed for a braking of ``rho a_max`` (-),
        in (0, 1]: the margin for model error and delays.
    track : float
        Usable half length of the track (m); default the supervisor's soft limit.
    """

    name = "energy"
    equation = "(4.17)"
    GAINS = {
        "mu": _Gain(4.0, "-", "energy gain, per Mp lp"),
        "E_ref": _Gain(0.0, "J", "energy the pendulum is brought to", -1.0, 1.0),
        "adapt": _Gain(0.0, "-", "correction of the energy target per swing (0: fixed E_ref)", 0.0, 1.0,
                       low_open=False, high_open=False),
        "eta": _Gain(0.9, "-", "fraction of the usable track in sg(X)", 0.0, 1.0),
        "a_max": _Gain(3.0, "m/s^2", "largest cart acceleration asked for; the braking in sg(X)"),
        "rho": _Gain(0.5, "-", "braking assumed for the stopping point, fraction of a_max", 0.0, 1.0,
                     high_open=False),
    }

    def acceleration(self, X: np.ndarray) -> np.ndarray:
        """The cart acceleration the law asks for (m/s^2)."""
        Ep = pendulum_energy(X, self.p) - self.target(X)
        aE = np.minimum(self.mu * np.abs(Ep) / (self.p.Mp * self.p.lp), self.a_max)
        brake = self.rho * self.a_max
        A = np.where(outer_zone(X, self.track, self.eta, brake), self.a_max, aE)
        return A * sg(X, Ep, self.track, self.eta, brake)

    def voltage(self, X: np.ndarray) -> np.ndarray:
        return voltage_for_acceleration(X, self.acceleration(X), self.p)


class DampedSwingup(_Law):
    """Energy control with the pendulum's damping ``Bp`` compensated, (4.42).

    ``a = A(X) sg(X) - mu2 xdot - mu3 x`` with, on the free track,
    ``A = min(mu1 |Ep - E_ref| / (Mp lp), a_max) + Bp |alphadot| / (Mp lp max(|cos alpha|, c_min))``:
    the energy term of (4.17) plus the acceleration that cancels the loss
    ``Bp alphadot^2`` in ``dEp/dt`` (exactly where ``|cos alpha| >= c_min``),
    and a proportional-derivative pull of the cart to the centre;
    ``A = a_max`` where :func:`outer_zone` brakes.

    Parameters
    ----------
    p : PlantParams
    mu1 : float
        Energy gain (-), > 0.
    E_ref : float
        Energy the pendulum is brought to (J), in (-1, 1).
    mu2 : float
        Cart velocity feedback (1/s), >= 0.
    mu3 : float
        Cart position feedback (1/s^2), >= 0.
    eta : float
        Free fraction of the track for ``sg`` (-), in (0, 1).
    c_min : float
        Floor of ``|cos alpha|`` in the damping compensation (-), in (0, 1].
    a_max, rho, track : float
        As for :class:`EnergySwingup`.
    """

    name = "damped"
    equation = "(4.42)"
    GAINS = {
        "mu1": _Gain(4.8, "-", "energy gain, per Mp lp"),
        "E_ref": _Gain(0.05, "J", "energy the pendulum is brought to", -1.0, 1.0),
        "adapt": _Gain(0.5, "-", "correction of the energy target per swing (0: fixed E_ref)", 0.0, 1.0,
                       low_open=False, high_open=False),
        "mu2": _Gain(0.6, "1/s", "cart velocity feedback", 0.0, low_open=False),
        "mu3": _Gain(0.5, "1/s^2", "cart position feedback (the dissertation: 0.0115)", 0.0, low_open=False),
        "eta": _Gain(0.6, "-", "free fraction of the track in sg(X)", 0.0, 1.0),
        "c_min": _Gain(0.2, "-", "floor of |cos alpha| in the Bp compensation", 0.0, 1.0, high_open=False),
        "a_max": _Gain(3.0, "m/s^2", "largest energy-pumping acceleration; the braking in sg(X)"),
        "rho": _Gain(0.5, "-", "braking assumed for the stopping point, fraction of a_max", 0.0, 1.0,
                     high_open=False),
    }

    def acceleration(self, X: np.ndarray) -> np.ndarray:
        """The cart acceleration the law asks for (m/s^2)."""
        p = self.p
        Ep = pendulum_energy(X, p) - self.target(X)
        x, al, xd, ad = X[..., 0], X[..., 1], X[..., 2], X[..., 3]
        loss = p.Bp * np.abs(ad) / (p.Mp * p.lp * np.maximum(np.abs(np.cos(al)), self.c_min))
        aE = np.minimum(self.mu1 * np.abs(Ep) / (p.Mp * p.lp), self.a_max) + loss
        brake = self.rho * self.a_max
        A = np.where(outer_zone(X, self.track, self.eta, brake), self.a_max, aE)
        return A * sg(X, Ep, self.track, self.eta, brake) - self.mu2 * xd - self.mu3 * x

    def voltage(self, X: np.ndarray) -> np.ndarray:
        return voltage_for_acceleration(X, self.acceleration(X), self.p)


class RobustSwingup(_Law):
    """Swing-up from a modified Lyapunov function, (4.28).

    With ``e = (Ep - E_ref) / (Mp lp)`` (m/s^2), the cart's stopping point
    under the braking ``beta = rho a_max``,
    ``sigma = x + xdot |xdot| / (2 beta)`` (m), and its excess over the
    free track ``z = max(|sigma| - eta track, 0)`` (m),
    ``V = 1/2 e^2 + 1/2 kappa z^2``. For a cart acceleration ``a``,
    ``dV/dt = a w + kappa z sign(sigma) xdot`` (when ``Bp = 0``), with
    ``w = e cos(alpha) alphadot + kappa z sign(sigma) |xdot| / beta``.
    The law is ``a = -A sign(w)``, ``A = min(mu |e|, a_max)`` where
    ``z = 0`` and ``A = a_max`` where ``z > 0``; then ``dV/dt = -A |w| <= 0``
    on the free track, and ``dV/dt < 0`` in the penalty zone wherever
    ``(1 - rho) kappa z |xdot| / beta > |e cos(alpha) alphadot|``.

    Parameters
    ----------
    p : PlantParams
    mu : float
        Energy gain (-), > 0.
    E_ref : float
        Energy the pendulum is brought to (J), in (-1, 1).
    eta : float
        Free fraction of the usable track (-), in (0, 1).
    kappa : float
        Weight of the track penalty in ``V`` (1/s^4), > 0.
    rho : float
        Braking assumed for the stopping point, fraction of ``a_max`` (-),
        in (0, 1).
    a_max : float
        Largest cart acceleration asked for (m/s^2), > 0.
    track : float
        Usable half length of the track (m).
    """

    name = "robust"
    equation = "(4.28)"
    GAINS = {
        "mu": _Gain(4.0, "-", "energy gain, per Mp lp"),
        "E_ref": _Gain(0.05, "J", "energy the pendulum is brought to", -1.0, 1.0),
        "adapt": _Gain(0.5, "-", "correction of the energy target per swing (0: fixed E_ref)", 0.0, 1.0,
                       low_open=False, high_open=False),
        "eta": _Gain(0.9, "-", "free fraction of the usable track", 0.0, 1.0),
        "kappa": _Gain(1e4, "1/s^4", "weight of the track penalty in V"),
        "rho": _Gain(0.5, "-", "braking assumed for the stopping point, fraction of a_max", 0.0, 1.0),
        "a_max": _Gain(3.0, "m/s^2", "largest cart acceleration asked for"),
    }

    def _terms(self, X: np.ndarray, Et: np.ndarray | float | None = None) -> tuple[np.ndarray, ...]:
        Et = self.E_ref if Et is None else Et
        e = (pendulum_energy(X, self.p) - Et) / (self.p.Mp * self.p.lp)
        x, xd = X[..., 0], X[..., 2]
        brake = self.rho * self.a_max
        sigma = x + xd * np.abs(xd) / (2.0 * brake)
        z = np.maximum(np.abs(sigma) - self.eta * self.track, 0.0)
        return e, z, sigma, brake

    def lyapunov(self, X: np.ndarray) -> np.ndarray:
        """``V`` of (4.28) (m^2/s^4)."""
        e, z, _, _ = self._terms(X)
        return 0.5 * (e**2 + self.kappa * z**2)

    def acceleration(self, X: np.ndarray) -> np.ndarray:
        """The cart acceleration the law asks for (m/s^2)."""
        e, z, sigma, brake = self._terms(X, self.target(X))
        al, xd, ad = X[..., 1], X[..., 2], X[..., 3]
        w = e * np.cos(al) * ad + self.kappa * z * sign(sigma) * np.abs(xd) / brake
        A = np.where(z > 0.0, self.a_max, np.minimum(self.mu * np.abs(e), self.a_max))
        return -A * sign(w)

    def voltage(self, X: np.ndarray) -> np.ndarray:
        return voltage_for_acceleration(X, self.acceleration(X), self.p)


class ApproachSwingup(DampedSwingup):
    """(4.42) with a catch approach: the LQR's own law near upright, so that the certified region is entered.

    Where the pendulum is within ``band`` of upright and the LQR's Lyapunov
    function ``X' P X`` (``P`` of (3.17) with the stabilizer's default
    weights, :func:`sip_control.catch.lyapunov_matrix`) is at most
    ``level``, the law answers with the LQR's voltage ``-K X`` (3.16);
    elsewhere with (4.42) (:class:`DampedSwingup`). Along the linearized
    closed loop ``X' P X`` decreases, so from such a state the approach
    drives the state toward the certified catch region ``X' P X <= c``
    (``c < level``), where the supervisor hands over to the same law. If
    the approach fails (the state leaves the band), the energy law resumes
    and the pendulum comes again. Where the cart would stop beyond
    ``eta * track`` the energy law's braking wins (:func:`outer_zone`).

    Parameters
    ----------
    p : PlantParams
    band : float
        Largest ``|alpha|`` of the approach (rad), in (0, pi/2).
    level : float
        Largest ``X' P X`` of the approach (-), > 0.
    mu1, E_ref, adapt, mu2, mu3, eta, c_min, a_max, rho, track : float
        As for :class:`DampedSwingup`.
    """

    name = "approach"
    equation = "(4.42) + approach"
    GAINS = dict(
        DampedSwingup.GAINS,
        E_ref=_Gain(0.02, "J", "energy the pendulum is brought to", -1.0, 1.0),
        eta=_Gain(0.65, "-", "free fraction of the track in sg(X)", 0.0, 1.0),
        band=_Gain(0.7, "rad", "largest abs(alpha) of the catch approach", 0.0, math.pi / 2),
        level=_Gain(60.0, "-", "largest X'PX of the catch approach"),
    )

    def __init__(self, p: PlantParams, **gains: float) -> None:
        from sip_control.catch import lyapunov_matrix

        super().__init__(p, **gains)
        self.P, self.K = lyapunov_matrix(p)

    def voltage(self, X: np.ndarray) -> np.ndarray:
        u = super().voltage(X)
        Xw = np.array(X, dtype=float)
        Xw[..., 1] = np.mod(Xw[..., 1] + math.pi, 2 * math.pi) - math.pi
        V = np.einsum("...i,ij,...j->...", Xw, self.P, Xw)
        near = (np.abs(Xw[..., 1]) < self.band) & (V <= self.level)
        near &= ~outer_zone(X, self.track, self.eta, self.rho * self.a_max)
        return np.where(near, -(Xw @ self.K), u)


_LAWS: dict[str, type[_Law]] = {c.name: c for c in (EnergySwingup, RobustSwingup, DampedSwingup,
                                                               ApproachSwingup)}
SWINGUP_LAWS: tuple[str, ...] = tuple(_LAWS)
DEFAULT_GAINS: dict[str, dict[str, float]] = {
    n: {k: g.default for k, g in dict(c.GAINS, track=_TRACK).items()} for n, c in _LAWS.items()
}


def check_gains(law: str, gains: dict[str, Any]) -> dict[str, float]:
    """Validate a law's name and gains without building it.

    Returns
    -------
    dict
        All the law's gains, defaults filled in.

    Raises
    ------
    ValueError
        With the reason.
    """
    if law not in _LAWS:
        raise ValueError(f"unknown swing-up law {law!r}; choose one of {', '.join(SWINGUP_LAWS)}")
    return _LAWS[law].check(gains)


def make_swingup(law: str, p: PlantParams, **gains: float) -> Callable[[np.ndarray], np.ndarray | float]:
    """Build a swing-up law.

    Parameters
    ----------
    law : str
        One of :data:`SWINGUP_LAWS`: ``"energy"`` (4.17), ``"robust"``
        (4.28), ``"damped"`` (4.42).
    p : PlantParams
        The parameters the controller assumes.
    **gains : float
        The law's gains (see its class); missing ones take the defaults.

    Returns
    -------
    callable
        ``law(X) -> Vm`` (V), for ``X`` of shape ``(4,)`` (float) or
        ``(N, 4)`` (array); not saturated.

    Raises
    ------
    ValueError
        For an unknown law or a bad gain, with the reason.
    """
    if law not in _LAWS:
        raise ValueError(f"unknown swing-up law {law!r}; choose one of {', '.join(SWINGUP_LAWS)}")
    return _LAWS[law](p, **gains)
