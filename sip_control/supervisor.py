"""The supervisor's state machine: which controller drives the plant, and when to stop.

Pure Python (no ROS), so that the same object runs in-process (batch
simulation, tuning of the catch) and inside the ``supervisor`` node.

Modes
-----
``idle``
    0 V. The initial mode, and the mode after ``stop`` or ``reset``.
``swing_up``
    The swing-up controller's voltage is forwarded.
``balance``
    The stabilizer's voltage is forwarded.
``homing``
    The supervisor's own gentle position loop drives the cart back to the
    centre of the track, pendulum hanging (:meth:`Supervisor.homing_voltage`),
    then returns to ``idle``. Entered from ``idle`` by ``home``: the way out
    of a soft-limit fault, after which the cart may rest beyond the soft
    limit where ``start`` is refused. The soft limit does not apply; the
    cart moving further out than where homing began (plus
    ``home_margin``) is a fault, as are a stale or non-finite state.
``fault``
    0 V until ``reset``. Entered, while running (``swing_up`` or
    ``balance``), on a stale state (no state for ``state_timeout``), a
    non-finite state or command, or the cart beyond the soft limit
    ``|x| > soft_limit`` (short of the track's end stops).

Hand-over (the mode switch of the dissertation's Fig. B.11)
---------------------------------------------------
- ``start`` enters ``balance`` if the last state is already inside the catch
  window (and, with the certified rule, inside the catch region), otherwise
  ``swing_up`` (refused if swing-up is disabled).
- catch: ``swing_up -> balance`` when ``|alpha| < catch_angle``,
  ``|alphadot| < catch_rate`` and the catch rule agrees
  (:meth:`Supervisor.catchable`, the one implementation, used by the node
  and the batch trials alike):

  ``catch_rule = "certified"`` (default)
      the state lies in the verified catch region
      :class:`~sip_control.catch.CatchRegion`, ``X' P X <= c`` with ``P``
      the LQR's Riccati solution (``docs/swingup.md``, "The certified
      catch");
  ``catch_rule = "voltage"``
      the stabilizer's own (unsaturated) command for the state is within
      ``catch_voltage``: a heuristic (a far saturated answer means a state
      it cannot hold on the finite track);

  decided in :meth:`Supervisor.command`, which has the stabilizer's answer;
- release: ``balance -> swing_up`` when ``|alpha| > release_angle``
  (``balance -> fault`` if swing-up is disabled: the pendulum fell).

The forwarded voltage is clamped to ``[-voltage_limit, voltage_limit]``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from sip_control.defaults import SOFT_LIMIT, TIMEOUT
from sip_plant.model import wrap_angle

__all__ = ["IDLE", "SWING_UP", "BALANCE", "HOMING", "FAULT", "MODES", "CATCH_RULES", "SupervisorConfig",
           "Supervisor", "SAFETY_CEILINGS", "only_tightened", "CONFIG_DESCRIPTIONS"]

IDLE = "idle"
SWING_UP = "swing_up"
BALANCE = "balance"
HOMING = "homing"
FAULT = "fault"
MODES = (IDLE, SWING_UP, BALANCE, HOMING, FAULT)
RUNNING = (SWING_UP, BALANCE)
MOVING = (SWING_UP, BALANCE, HOMING)  # the modes that drive the motor
#: The catch rules: the verified region (default) or the stabilizer's voltage (the heuristic).
CATCH_RULES = ("certified", "voltage")


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds of the supervisor.

    Attributes
    ----------
    voltage_limit : float
        The forwarded voltage is clamped to ``+-voltage_limit`` (V).
    soft_limit : float
        Fault when ``|x|`` exceeds it while running (m); keep it short of the
        track's end stops.
    state_timeout : float
        Fault when no state arrived for this long while running (s).
    catch_angle : float
        Catch region: ``|alpha| < catch_angle`` (rad).
    catch_rate : float
        Catch region: ``|alphadot| < catch_rate`` (rad/s).
    catch_rule : str
        ``"certified"``: catch only inside the verified catch region
        (:mod:`sip_control.catch`); ``"voltage"``: catch only where the
        stabilizer's own command is within ``catch_voltage``.
    catch_voltage : float
        With ``catch_rule = "voltage"``: the bound on the stabilizer's
        command (V); ``inf``: the window alone decides.
    release_angle : float
        Release to swing-up when ``|alpha| > release_angle`` (rad); must be
        at least ``catch_angle`` so that catch and release do not chatter.
    swing_up : bool
        Whether a swing-up controller is available.
    home_gain : float
        Homing: ``Vm = -home_gain * x - home_damping * xdot`` (V/m).
    home_damping : float
        Homing: the damping term's gain (V s/m), on top of the motor's back EMF.
    home_voltage : float
        Homing: ``|Vm|`` at most this (V).
    home_tolerance : float
        Homing ends when ``|x| < home_tolerance`` (m) and ``|xdot| < home_rate``.
    home_rate : float
        Homing ends when ``|xdot| < home_rate`` (m/s) and the cart is within
        ``home_tolerance``. Not smaller: a swinging pendulum keeps the cart
        moving at the pendulum's frequency until its swing decays, which
        takes 10-16 s from a large swing (``test_supervisor``).
    home_margin : float
        Homing faults when ``|x|`` exceeds where it began by this (m).
    """

    voltage_limit: float = 10.0
    soft_limit: float = SOFT_LIMIT
    state_timeout: float = TIMEOUT
    catch_angle: float = 0.3
    catch_rate: float = 3.0
    release_angle: float = 0.6
    catch_voltage: float = 20.0
    catch_rule: str = "certified"
    swing_up: bool = True
    home_gain: float = 20.0
    home_damping: float = 2.0
    home_voltage: float = 2.0
    home_tolerance: float = 0.005
    home_rate: float = 0.1
    home_margin: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "catch_rule":
                if v not in CATCH_RULES:
                    raise ValueError(f"catch_rule: expected one of {', '.join(CATCH_RULES)}, got {v!r}")
                continue
            if f.name == "swing_up":
                if not isinstance(v, bool):
                    raise ValueError(f"swing_up: expected a bool, got {v!r}")
                continue
            if f.name == "catch_voltage" and v == math.inf:
                continue  # no voltage condition on the catch
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{f.name}: must be a finite number > 0, got {v!r}")
        if self.release_angle < self.catch_angle:
            raise ValueError(
                f"release_angle ({self.release_angle}) must be >= catch_angle ({self.catch_angle})"
            )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SupervisorConfig:
        """Build from ``{name: value}`` (unknown names are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown supervisor setting(s): {', '.join(unknown)}")
        kw = {k: (float(v) if type(v) is int else v) for k, v in values.items()}
        return cls(**kw)

    def replace(self, **changes: Any) -> SupervisorConfig:
        """A copy with some values changed (validated again)."""
        return replace(self, **changes)


#: What each field of :class:`SupervisorConfig` means, for the node's parameter descriptors.
CONFIG_DESCRIPTIONS = {
    "voltage_limit": "clamp of the forwarded voltage (V)",
    "soft_limit": "fault when |x| exceeds it while running (m)",
    "state_timeout": "fault when no JointState arrived for this long while running (s)",
    "catch_angle": "catch region |alpha| < catch_angle (rad)",
    "catch_rate": "catch region |alphadot| < catch_rate (rad/s)",
    "release_angle": "back to swing-up when |alpha| > release_angle (rad), >= catch_angle",
    "catch_rule": "certified: catch only inside the verified catch region (sip catch-region); voltage: catch_voltage",
    "catch_voltage": "catch_rule voltage: catch only when the stabilizer's command is within +-catch_voltage (V)",
    "swing_up": "a swing-up controller is running (else start needs the catch region)",
    "home_gain": "homing: Vm = -home_gain * x - home_damping * xdot (V/m)",
    "home_damping": "homing: the gain on xdot (V s/m)",
    "home_voltage": "homing: |Vm| at most this (V)",
    "home_tolerance": "homing ends when |x| is below this (m) and |xdot| below home_rate",
    "home_rate": "homing ends when |xdot| is below this (m/s) and |x| below home_tolerance",
    "home_margin": "homing faults when |x| exceeds where it began by this (m)",
}


class Supervisor:
    """The mode state machine; see the module docstring.

    Parameters
    ----------
    config : SupervisorConfig, optional
    catch_region : CatchRegion, optional
        The verified catch region of the certified rule; default
        :func:`sip_control.catch.default_catch_region` (loaded when first
        needed; built on first use if not cached).

    Attributes
    ----------
    mode : str
        One of :data:`MODES`.
    reason : str
        Why the supervisor is in its mode (the last transition's cause).
    transitions : list of tuple
        ``(t, from_mode, to_mode, reason)`` for every change of mode.
    """

    def __init__(self, config: SupervisorConfig | None = None, catch_region: Any = None) -> None:
        self.config = config or SupervisorConfig()
        self._catch_region = catch_region
        self.mode = IDLE
        self.reason = "initial"
        self.transitions: list[tuple[float, str, str, str]] = []
        self.t: float | None = None
        self.X: np.ndarray | None = None
        self.home_from = 0.0  # |x| where homing began (m)

    # -- operator commands ----------------------------------------------------
    def start(self) -> tuple[bool, str]:
        """Leave ``idle``: into ``balance`` if in the catch region, else ``swing_up``.

        Returns
        -------
        ok : bool
        message : str
        """
        if self.mode == FAULT:
            return False, f"in fault ({self.reason}): reset first"
        if self.mode in RUNNING:
            return False, f"already running ({self.mode})"
        if self.X is None:
            return False, "no state received yet"
        if not np.all(np.isfinite(self.X)):
            return False, "last state is not finite"
        if abs(self.X[0]) > self.config.soft_limit:
            return False, f"cart at x = {self.X[0]:.3f} m, beyond the soft limit {self.config.soft_limit} m"
        if self.in_catch_region(self.X) and (self.config.catch_rule != "certified"
                                             or self.catch_region.contains(self.X)):
            self._enter(BALANCE, "start: in the catch region")
        elif self.config.swing_up:
            self._enter(SWING_UP, "start: outside the catch region")
        else:
            a = float(wrap_angle(self.X[1]))
            return False, (
                f"alpha = {a:.3f} rad, alphadot = {self.X[3]:.3f} rad/s outside the catch region "
                f"(|alpha| < {self.config.catch_angle}, |alphadot| < {self.config.catch_rate}) "
                "and no swing-up controller"
            )
        return True, f"started in {self.mode}"

    def home(self) -> tuple[bool, str]:
        """From ``idle``: drive the cart back to the centre of the track (``homing``).

        Returns
        -------
        ok : bool
        message : str
        """
        if self.mode != IDLE:
            return False, f"in {self.mode}: home starts from idle" + (" (reset first)" if self.mode == FAULT else "")
        if self.X is None:
            return False, "no state received yet"
        if not np.all(np.isfinite(self.X)):
            return False, "last state is not finite"
        self.home_from = abs(float(self.X[0]))
        self._enter(HOMING, f"home: from x = {self.X[0]:.3f} m")
        return True, f"homing from x = {self.X[0]:.3f} m"

    def homing_voltage(self, X: np.ndarray) -> float:
        """The homing loop: ``Vm = -home_gain * x - home_damping * xdot``, clamped to ``+-home_voltage`` (V).

        A PD loop on the cart alone; the cart's viscous friction ``Beq`` and
        the back EMF of the motor force (2.32) add to its damping. The
        pendulum is left to swing: from the end of the track, with the
        pendulum hanging or swinging up to 3.1 rad, it ends in 2-4 s
        (``test_supervisor``), and the cart then stays within 5 cm of the
        centre at 0 V.
        """
        c = self.config
        lim = c.home_voltage
        return min(max(-c.home_gain * float(X[0]) - c.home_damping * float(X[2]), -lim), lim)

    def stop(self) -> tuple[bool, str]:
        """Back to ``idle`` (0 V); refused in ``fault`` (use :meth:`reset`)."""
        if self.mode == FAULT:
            return False, f"in fault ({self.reason}): reset to leave it"
        if self.mode == IDLE:
            return True, "already idle"
        self._enter(IDLE, "stop")
        return True, "stopped"

    def reset(self) -> tuple[bool, str]:
        """Clear a fault (or stop a run): back to ``idle``."""
        was = self.mode
        self._enter(IDLE, "reset")
        return True, f"reset from {was}"

    # -- the loop ---------------------------------------------------------------
    def in_catch_region(self, X: np.ndarray) -> bool:
        """Whether ``|alpha| < catch_angle`` and ``|alphadot| < catch_rate``."""
        return abs(float(wrap_angle(X[1]))) < self.config.catch_angle and abs(X[3]) < self.config.catch_rate

    @property
    def catch_region(self) -> Any:
        """The verified catch region (:class:`~sip_control.catch.CatchRegion`) of the certified rule."""
        if self._catch_region is None:
            from sip_control.catch import default_catch_region

            self._catch_region = default_catch_region()
        return self._catch_region

    def catchable(self, X: np.ndarray, u_stabilizer: float | None) -> tuple[bool, str]:
        """The catch rule: whether a swing-up in state ``X`` may be handed to the stabilizer.

        Parameters
        ----------
        X : array_like, shape (4,)
            The measured state.
        u_stabilizer : float or None
            The stabilizer's answer to ``X`` (V), used by ``catch_rule = "voltage"``.

        Returns
        -------
        ok : bool
            Inside the window (:meth:`in_catch_region`) and, by ``catch_rule``, inside the
            verified region ``X' P X <= c`` or ``|u_stabilizer| < catch_voltage``.
        why : str
            The figures that decided it.
        """
        if not self.in_catch_region(X):
            return False, "outside the catch window"
        a, ad = abs(float(wrap_angle(X[1]))), abs(float(X[3]))
        head = f"|alpha| = {a:.4f} rad, |alphadot| = {ad:.4f} rad/s"
        if self.config.catch_rule == "certified":
            r = self.catch_region
            v = r.value(X)
            return bool(r.contains(X)), f"{head}, X'PX = {v:.3f} (certified <= {r.c:.3f})"
        ok = u_stabilizer is not None and abs(u_stabilizer) < self.config.catch_voltage
        return ok, f"{head}, stabilizer " + ("no answer" if u_stabilizer is None else f"{u_stabilizer:.2f} V")

    @property
    def active(self) -> str | None:
        """The controller whose voltage is forwarded: ``"swingup"``, ``"stabilizer"`` or None."""
        return {SWING_UP: "swingup", BALANCE: "stabilizer"}.get(self.mode)

    def observe(self, t: float, X: np.ndarray) -> str:
        """Take a new state: check faults and release (the catch is in :meth:`command`).

        Parameters
        ----------
        t : float
            Time of the state (s), on the clock of :meth:`check_stale`.
        X : array_like, shape (4,)
            ``[x, alpha, xdot, alphadot]``.

        Returns
        -------
        str
            The mode for this state.
        """
        X = np.asarray(X, dtype=float)
        self.t, self.X = t, X
        if self.mode not in MOVING:
            return self.mode
        if not np.all(np.isfinite(X)):
            self._enter(FAULT, f"non-finite state {X.tolist()}")
            return self.mode
        if self.mode == HOMING:
            c = self.config
            if abs(X[0]) > max(self.home_from, c.soft_limit) + c.home_margin:
                self._enter(FAULT, f"homing: cart at x = {X[0]:.4f} m, moving away from the centre")
            elif abs(X[0]) < c.home_tolerance and abs(X[2]) < c.home_rate:
                self._enter(IDLE, f"homed: x = {X[0] * 1e3:.1f} mm")
            return self.mode
        if abs(X[0]) > self.config.soft_limit:
            self._enter(FAULT, f"cart at x = {X[0]:.4f} m beyond the soft limit {self.config.soft_limit} m")
            return self.mode
        a = abs(float(wrap_angle(X[1])))
        if self.mode == BALANCE and a > self.config.release_angle:
            if self.config.swing_up:
                self._enter(SWING_UP, f"release: |alpha| = {a:.4f} rad > {self.config.release_angle}")
            else:
                self._enter(FAULT, f"pendulum fell: |alpha| = {a:.4f} rad > {self.config.release_angle}")
        return self.mode

    def command(self, u_swingup: float | None, u_stabilizer: float | None) -> tuple[float, str, str]:
        """The voltage to forward for the last observed state.

        Parameters
        ----------
        u_swingup, u_stabilizer : float or None
            The controllers' voltages for that state (V); only the active
            one is forwarded, and None for it is a fault. In ``swing_up``
            inside the catch region, ``u_stabilizer`` decides the catch.

        Returns
        -------
        u : float
            Clamped voltage (V); 0 unless running.
        mode : str
        reason : str
        """
        if self.mode == SWING_UP and self.X is not None and self.in_catch_region(self.X):
            ok, why = self.catchable(self.X, u_stabilizer)
            if ok:
                self._enter(BALANCE, f"catch: {why}")
        if self.mode == HOMING:
            return self.homing_voltage(self.X), self.mode, self.reason
        if self.mode in RUNNING:
            name = self.active
            u = u_swingup if self.mode == SWING_UP else u_stabilizer
            if u is None or not math.isfinite(u):
                self._enter(FAULT, f"{name} command {u!r} is not a finite voltage")
            else:
                lim = self.config.voltage_limit
                return min(max(float(u), -lim), lim), self.mode, self.reason
        return 0.0, self.mode, self.reason

    def step(
        self, t: float, X: np.ndarray, u_swingup: float | None, u_stabilizer: float | None
    ) -> tuple[float, str, str]:
        """:meth:`observe` then :meth:`command`: one sample in-process."""
        self.observe(t, X)
        return self.command(u_swingup, u_stabilizer)

    def check_stale(self, now: float) -> bool:
        """Fault if running and the last state is older than ``state_timeout``.

        Parameters
        ----------
        now : float
            Current time (s), on the clock of the ``t`` given to :meth:`observe`.

        Returns
        -------
        bool
            True if this call entered the fault.
        """
        if self.mode not in MOVING or self.t is None:
            return False
        age = now - self.t
        if age > self.config.state_timeout:
            self._enter(FAULT, f"stale state: none for {age:.3f} s (> {self.config.state_timeout} s)")
            return True
        return False

    def fault(self, reason: str) -> None:
        """Enter ``fault`` for an external reason (e.g. a controller that does not answer)."""
        if self.mode != FAULT:
            self._enter(FAULT, reason)

    def _enter(self, mode: str, reason: str) -> None:
        self.transitions.append((self.t if self.t is not None else math.nan, self.mode, mode, reason))
        self.mode, self.reason = mode, reason


#: The thresholds that bound safety: at run time each may only be lowered (tightened) from its value at
#: the start (the params file's), never raised, so that no process can disarm the supervisor through its
#: parameter services. (The plant's envelope, read-only, stays beneath them whatever they are.)
SAFETY_CEILINGS = ("voltage_limit", "soft_limit", "state_timeout", "release_angle")


def only_tightened(new: SupervisorConfig, start: SupervisorConfig) -> SupervisorConfig:
    """``new`` if none of :data:`SAFETY_CEILINGS` exceeds its value in ``start``.

    Parameters
    ----------
    new : SupervisorConfig
        The configuration proposed at run time.
    start : SupervisorConfig
        The configuration the node started with.

    Returns
    -------
    SupervisorConfig
        ``new``.

    Raises
    ------
    ValueError
        Naming the first threshold that would be widened, and its ceiling.
    """
    for name in SAFETY_CEILINGS:
        v, ceiling = getattr(new, name), getattr(start, name)
        if v > ceiling:
            raise ValueError(f"{name}: {v!r} would widen a safety bound; at run time it may only be tightened "
                             f"(<= {ceiling!r}, its value at the start)")
    return new
