"""The nonlinear model of the cart, its DC motor and the pendulum.

This is the one definition of the physics; linearization, Taylor terms,
energy, the simulators and the controllers all derive from it.

State ``X = [x, alpha, xdot, alphadot]`` (m, rad, m/s, rad/s), ``alpha = 0``
upright, counter-clockwise positive; input ``u = Vm`` (V). The system is
written as in (3.1),

    dX/dt = f(X) + B(X) u,

with the accelerations of (2.33)-(2.34) (signs restored as in the reference
model). Every function accepts one state of shape ``(4,)`` or a batch of
shape ``(N, 4)`` (any leading shape ``(..., 4)``), and returns arrays of the
matching leading shape.

The core :func:`accelerations` is written once over a ``sin``/``cos`` pair so
that the same lines evaluate with numpy, with :mod:`math` on floats, or with
sympy for the symbolic derivations of :mod:`sip_plant.series`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .params import PlantParams

__all__ = [
    "accelerations",
    "force_accelerations",
    "f",
    "B",
    "xdot",
    "motor_force",
    "motor_voltage",
    "pendulum_energy",
    "mechanical_energy",
    "wrap_angle",
]


def _coefficients(p: PlantParams) -> tuple[float, float]:
    """``E`` and ``C`` of (2.33)-(2.34)."""
    E = p.M * p.rmp**2 + p.Mp * p.rmp**2 + p.Jm * p.Kg**2
    C = (p.Rm * p.rmp**2 * p.Beq + p.Kg**2 * p.Kt * p.Km) / p.Rm
    return E, C


def accelerations(
    alpha: Any,
    xd: Any,
    ad: Any,
    Vm: Any,
    p: PlantParams,
    sin: Callable = np.sin,
    cos: Callable = np.cos,
) -> tuple[Any, Any]:
    """Cart and pendulum accelerations, (2.33)-(2.34).

    Parameters
    ----------
    alpha : float, array or sympy expression
        Pendulum angle (rad), 0 upright.
    xd, ad : same kind as ``alpha``
        Cart velocity (m/s) and pendulum angular velocity (rad/s).
    Vm : same kind as ``alpha``
        Motor voltage (V).
    p : PlantParams
        Physical parameters.
    sin, cos : callable
        The trigonometric functions of the algebra in use (numpy by
        default; ``math.sin`` for floats, ``sympy.sin`` for symbols).

    Returns
    -------
    xdd, add : same kind as ``alpha``
        ``d2x/dt2`` (m/s^2) and ``d2alpha/dt2`` (rad/s^2).
    """
    s = sin(alpha)
    c = cos(alpha)
    E, C = _coefficients(p)
    r2 = p.rmp**2
    drive = p.rmp * p.Kg * p.Kt / p.Rm  # force per volt times rmp
    # constant factors first, so that on arrays each term costs few operations
    D = (4 * p.M * r2 + p.Mp * r2 + 4 * p.Jm * p.Kg**2) + (3 * p.Mp * r2) * s**2
    ad2 = ad**2
    cs = c * s
    xdd = (
        (-3 * r2 * p.Bp / p.lp) * c * ad
        + (-4 * p.Mp * p.lp * r2) * s * ad2
        + (-4 * C) * xd
        + (3 * p.Mp * r2 * p.g) * cs
        + (4 * drive) * Vm
    ) / D
    add = (
        (-3 * E * p.Bp / (p.Mp * p.lp**2)) * ad
        + (-3 * p.Mp * r2) * cs * ad2
        + (-3 * C / p.lp) * c * xd
        + (3 * E * p.g / p.lp) * s
        + (3 * drive / p.lp) * c * Vm
    ) / D
    return xdd, add


def force_accelerations(
    alpha: Any,
    F: Any,
    tau: Any,
    p: PlantParams,
    cos: Callable = np.cos,
    sin: Callable = np.sin,
) -> tuple[Any, Any]:
    """Accelerations caused by an extra force on the cart and torque at the pendulum axis.

    The right-hand sides of (2.33)-(2.34) are affine in the generalized
    forces: a force ``F`` on the cart enters where the motor's force and the
    viscous ``-Beq xdot`` do, a torque ``tau`` at the pendulum axis (acting
    between cart and pendulum, positive in the sense of ``alpha``) where the
    viscous ``-Bp alphadot`` does. With ``F = -Beq xdot`` and
    ``tau = -Bp alphadot`` added to a model whose ``Beq`` and ``Bp`` are
    zero, :func:`accelerations` plus these terms equals :func:`accelerations`
    of the damped model (the test of this function). Used for the simulated
    plant's dry friction (:mod:`sip_plant.friction`), which the controllers'
    model does not have.

    Parameters
    ----------
    alpha : float or array
        Pendulum angle (rad), 0 upright.
    F : float or array
        Force on the cart along ``x`` (N).
    tau : float or array
        Torque at the pendulum axis (N m).
    p : PlantParams
    cos, sin : callable
        As in :func:`accelerations`.

    Returns
    -------
    dxdd, dadd : float or array
        The added ``d2x/dt2`` (m/s^2) and ``d2alpha/dt2`` (rad/s^2).
    """
    s = sin(alpha)
    c = cos(alpha)
    E, _ = _coefficients(p)
    r2 = p.rmp**2
    D = (4 * p.M * r2 + p.Mp * r2 + 4 * p.Jm * p.Kg**2) + (3 * p.Mp * r2) * s**2
    dxdd = ((4 * r2) * F + (3 * r2 / p.lp) * c * tau) / D
    dadd = ((3 * r2 / p.lp) * c * F + (3 * E / (p.Mp * p.lp**2)) * tau) / D
    return dxdd, dadd


def _split(X: np.ndarray) -> tuple[np.ndarray, ...]:
    X = np.asarray(X, dtype=float)
    if X.shape[-1] != 4:
        raise ValueError(f"state must have 4 components [x, alpha, xdot, alphadot], got shape {X.shape}")
    return X[..., 0], X[..., 1], X[..., 2], X[..., 3]


def xdot(X: np.ndarray, u: np.ndarray | float, p: PlantParams) -> np.ndarray:
    """Right-hand side ``f(X) + B(X) u`` of (3.1).

    Parameters
    ----------
    X : array_like, shape (..., 4)
        State(s).
    u : float or array_like, shape (...)
        Motor voltage(s) (V), one per state.
    p : PlantParams

    Returns
    -------
    ndarray, shape (..., 4)
    """
    _, a, xd, ad = _split(X)
    xdd, add = accelerations(a, xd, ad, np.asarray(u, dtype=float), p)
    return np.stack(np.broadcast_arrays(xd, ad, xdd, add), axis=-1)


def f(X: np.ndarray, p: PlantParams) -> np.ndarray:
    """Drift ``f(X)`` of (3.1): the right-hand side at ``u = 0``.

    Returns
    -------
    ndarray, shape (..., 4)
    """
    return xdot(X, 0.0, p)


def B(X: np.ndarray, p: PlantParams) -> np.ndarray:
    """Input vector ``B(X)`` of (3.1), (3.3) (per volt).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    _, a, _, _ = _split(X)
    zero = np.zeros_like(a)
    bx, ba = accelerations(a, zero, zero, 1.0, p)
    # accelerations at u = 1 V minus those at u = 0 isolate the input column
    gx, ga = accelerations(a, zero, zero, 0.0, p)
    return np.stack([zero, zero, bx - gx, ba - ga], axis=-1)


def motor_force(xd: np.ndarray | float, Vm: np.ndarray | float, p: PlantParams) -> np.ndarray | float:
    """Force of the motor on the cart, (2.32) (N).

    ``Fc = -Kg^2 Kt Km xd / (Rm rmp^2) + Kg Kt Vm / (Rm rmp)``
    """
    return -(p.Kg**2) * p.Kt * p.Km * xd / (p.Rm * p.rmp**2) + p.Kg * p.Kt * Vm / (p.Rm * p.rmp)


def motor_voltage(xd: np.ndarray | float, Fc: np.ndarray | float, p: PlantParams) -> np.ndarray | float:
    """The voltage ``Vm`` (V) at which the motor pushes the cart with ``Fc`` (N) at speed ``xd`` (m/s):
    (2.32) solved for ``Vm``, the inverse of :func:`motor_force`."""
    return (Fc + (p.Kg**2) * p.Kt * p.Km * xd / (p.Rm * p.rmp**2)) * p.Rm * p.rmp / (p.Kg * p.Kt)


def pendulum_energy(X: np.ndarray, p: PlantParams) -> np.ndarray:
    """Energy of the pendulum about its hinge, (4.1) (J).

    ``Ep = 1/2 Jp alphadot^2 + Mp lp g (cos alpha - 1)``: zero upright at
    rest, ``-2 Mp lp g`` hanging at rest.
    """
    _, a, _, ad = _split(X)
    return 0.5 * p.Jp * ad**2 + p.Mp * p.lp * p.g * (np.cos(a) - 1.0)


def mechanical_energy(X: np.ndarray, p: PlantParams) -> np.ndarray:
    """Total mechanical energy of cart, motor rotor and pendulum (J).

    Kinetic energy of the cart, of the rotor turning at ``Kg xd / rmp``, and
    of the pendulum (translation of its centre of gravity
    ``(x - lp sin alpha, lp cos alpha)`` and rotation about it), plus the
    pendulum's potential energy, zero at the hinge height. Conserved by the
    model when ``Beq = Bp = Km = 0`` and ``Vm = 0``.
    """
    _, a, xd, ad = _split(X)
    vpx = xd - p.lp * np.cos(a) * ad
    vpy = -p.lp * np.sin(a) * ad
    T = (
        0.5 * p.M * xd**2
        + 0.5 * p.Jm * (p.Kg * xd / p.rmp) ** 2
        + 0.5 * p.Mp * (vpx**2 + vpy**2)
        + 0.5 * p.Ip * ad**2
    )
    return T + p.Mp * p.g * p.lp * np.cos(a)


def wrap_angle(alpha: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle to (-pi, pi] (rad)."""
    w = np.pi - np.mod(np.pi - np.asarray(alpha, dtype=float), 2 * np.pi)
    return float(w) if np.ndim(w) == 0 else w


def scalar_accelerations(p: PlantParams) -> Callable[[float, float, float, float], tuple[float, float]]:
    """The accelerations on Python floats, for the fast single-state paths."""

    def acc(alpha: float, xd: float, ad: float, Vm: float) -> tuple[float, float]:
        return accelerations(alpha, xd, ad, Vm, p, math.sin, math.cos)

    return acc
