"""The plant's safety envelope, pure: what may reach the motor whatever is commanded.

Shared by ``plant_sim`` and ``plant_bridge`` (and tested without ROS): the
plant node feeds it every command it receives and asks it, at every sample,
for the voltage to apply. It is the plant's equivalent of a hardware
watchdog and limit switches: nothing above the plant can switch it off (its
parameters are read-only at run time, ``docs/safety.md``).

Rules, in the order they are applied:

1. **Bad commands.** NaN, +-inf and ``|u| > max_command`` (absurd, e.g. 1e39)
   are rejected: the held command becomes 0 V, the rejection is counted, and
   the command does not feed the watchdog. A command from a source the plant
   does not accept (:mod:`sip_plant.commander`) is refused the same way.
2. **Voltage limit.** Accepted commands are clipped to ``+-voltage_limit``.
3. **Watchdog.** Real time: no accepted command for ``command_timeout`` ->
   0 V, latched (``watchdog`` true, a trip counted) until a fresh accepted
   command arrives.
4. **Maximum command age.** Real time: a command is held at most
   ``min(max_command_age, command_timeout)``; after it, 0 V until the next
   one (counted as aged samples; not latched, no error: the watchdog is the
   latched one).
5. **Soft limit.** Beyond ``|x| > soft_limit``, the plant never pushes
   outward. Moving outward (``x * xdot > 0``) the command is replaced by a
   braking voltage toward the centre, ``-sign(x) * brake_voltage`` (clipped
   to the voltage limit); at rest or moving inward an outward command is
   applied as 0 V and an inward one passes (homing drives the cart back).

Why brake rather than 0 V: at 0 V the cart's only deceleration is the
viscous and back-EMF damping, ``Beq + Kg^2 Kt Km / (Rm rmp^2)`` = about
13 N s/m on an effective mass of about 1.3 kg, a time constant of 0.1 s: a
cart crossing the soft limit at v m/s coasts about 0.1 v m further, so at
0.5 m/s it reaches the end stops 3 cm beyond the default soft limit (0.37 m,
track 0.4 m). Full voltage toward the centre adds about 17 N of motor force
(13 m/s^2), which halves the distance at 1 m/s. The pendulum is lost either
way (the supervisor has faulted at its own, tighter soft limit first); the
track and the end stops are what the brake saves. ``brake_voltage = 0``
selects the 0 V rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Envelope", "EnvelopeCounts", "TIMEOUT"]

#: The shipped detection timeout of silence (s): the plant's ``command_timeout`` (its watchdog) and the
#: supervisor's ``controller_timeout`` and ``state_timeout``. 30 ms, so that a silent node brings 0 V and a
#: latched fault within 50 ms at 500 Hz (the timeout, up to a timer period, the answer); it holds on a host
#: that gives the loop its processor time (SCHED_FIFO, ``--rt-priority``: ``docs/faults.md``).
TIMEOUT = 0.03


@dataclass
class EnvelopeCounts:
    """What the envelope did, for ``/diagnostics`` and the stats file."""

    accepted: int = 0        #: commands taken (clipped or not)
    clipped: int = 0         #: accepted commands beyond the voltage limit
    nonfinite: int = 0       #: NaN or inf commands rejected
    absurd: int = 0          #: commands beyond max_command rejected
    refused: int = 0         #: commands from a source not accepted
    watchdog_trips: int = 0  #: times the watchdog latched
    aged: int = 0            #: samples at 0 V because the held command was too old
    braked: int = 0          #: samples braking beyond the soft limit
    blocked: int = 0         #: samples with an outward command applied as 0 V beyond the soft limit
    stalls: int = 0          #: times the caller's loop stood still longer than the hold limit
    stale: int = 0           #: commands refused just after such a stall (queued during it)


class Envelope:
    """The envelope of one plant; see the module docstring.

    Parameters
    ----------
    voltage_limit : float
        ``limits.voltage`` (V).
    soft_limit : float
        m.
    brake_voltage : float
        V, 0 = the 0 V rule.
    command_timeout : float
        Watchdog time (wall s, > 0).
    max_command_age : float
        Longest hold of a command (wall s, > 0).
    max_command : float
        Commands beyond this magnitude are rejected (V).

    Attributes
    ----------
    watchdog : bool
        Latched: no command for ``command_timeout``; cleared by the next accepted command.
    reason : str
        Why the last :meth:`output` differs from the held command ("" when it does not).
    counts : EnvelopeCounts
    """

    def __init__(self, voltage_limit: float, soft_limit: float, brake_voltage: float, command_timeout: float,
                 max_command_age: float, max_command: float) -> None:
        for name, v in (("voltage_limit", voltage_limit), ("soft_limit", soft_limit),
                        ("command_timeout", command_timeout), ("max_command_age", max_command_age),
                        ("max_command", max_command)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(brake_voltage) and brake_voltage >= 0):
            raise ValueError(f"brake_voltage must be a finite number >= 0, got {brake_voltage!r}")
        if max_command < voltage_limit:
            raise ValueError(f"max_command ({max_command:g} V) must be at least voltage_limit ({voltage_limit:g} V)")
        self.voltage_limit = float(voltage_limit)
        self.soft_limit = float(soft_limit)
        self.brake = min(float(brake_voltage), self.voltage_limit)
        self.command_timeout = float(command_timeout)
        self.hold_limit = min(float(max_command_age), self.command_timeout)
        self.max_command = float(max_command)
        self.u = 0.0                  # held command, clipped (V)
        self.t_command: float | None = None  # clock of the last accepted command (None: none yet)
        self.watchdog = False
        self.reason = ""
        self.counts = EnvelopeCounts()
        self.settle_until: float | None = None  # after a stall: commands received before this are stale

    # -- input -------------------------------------------------------------------
    def command(self, u: object, now: float | None = None) -> bool:
        """A command received (V) at ``now`` (s, the caller's clock; None in lockstep).

        Returns
        -------
        bool
            True if taken; False if rejected (the held command is then 0 V).
        """
        c = self.counts
        try:
            v = float(u)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            v = math.nan
        if not math.isfinite(v):
            c.nonfinite += 1
            self.u = 0.0
            return False
        if abs(v) > self.max_command:
            c.absurd += 1
            self.u = 0.0
            return False
        if abs(v) > self.voltage_limit:
            c.clipped += 1
            v = math.copysign(self.voltage_limit, v)
        c.accepted += 1
        self.u = v
        self.t_command = now
        self.watchdog = False
        return True

    def stalled(self, now: float, settle: float) -> None:
        """The caller's loop stood still longer than the hold limit (not scheduled, or stopped) and runs again at
        ``now``: the held command and those received in the next ``settle`` seconds were queued during the stall
        and answer states older than the hold limit. 0 V, and :meth:`settling` refuses them."""
        self.u = 0.0
        self.settle_until = now + settle
        self.counts.stalls += 1

    def settling(self, now: float | None) -> bool:
        """Whether a command received at ``now`` comes just after a stall (see :meth:`stalled`): to be refused."""
        if now is None or self.settle_until is None or now >= self.settle_until:
            return False
        self.counts.stale += 1
        return True

    def refuse(self) -> None:
        """A command from a source not accepted: 0 V held, counted; it does not feed the watchdog."""
        self.counts.refused += 1
        self.u = 0.0

    def hold_zero(self) -> None:
        """Hold 0 V (e.g. while an unknown publisher is in the graph) until the next accepted command."""
        self.u = 0.0

    # -- output ------------------------------------------------------------------
    def output(self, x: float, xdot: float, now: float | None = None, samples: int = 1) -> float:
        """The voltage to apply from now on, given the cart's position and velocity.

        Parameters
        ----------
        x, xdot : float
            Cart position (m) and velocity (m/s) now.
        now : float, optional
            The caller's clock (s); None (lockstep) skips the watchdog and the age rule.
        samples : int
            How many samples this voltage is applied over (for the counts).
        """
        c = self.counts
        u, self.reason = self.u, ""
        if now is not None and self.t_command is not None:
            age = now - self.t_command
            if age > self.command_timeout:
                if not self.watchdog:
                    self.watchdog = True
                    c.watchdog_trips += 1
                self.u = u = 0.0
                self.reason = f"watchdog: no command for {self.command_timeout:g} s"
            elif age > self.hold_limit and u != 0.0:
                u = 0.0
                c.aged += samples
                self.reason = f"command older than {self.hold_limit:g} s"
        elif self.watchdog:
            u = 0.0
        if not (math.isfinite(x) and math.isfinite(xdot)):
            c.blocked += samples
            self.reason = "non-finite cart state"
            return 0.0
        if abs(x) > self.soft_limit:
            out = 1.0 if x > 0 else -1.0
            if xdot * out > 0:
                u = -out * self.brake
                c.braked += samples
                self.reason = f"beyond the soft limit ({self.soft_limit:g} m) moving outward: braking"
            elif u * out > 0:
                u = 0.0
                c.blocked += samples
                self.reason = f"beyond the soft limit ({self.soft_limit:g} m): outward command applied as 0 V"
        return u

    def figures(self) -> dict[str, object]:
        """Counts and state, for ``/diagnostics``."""
        c = self.counts
        return {"envelope_accepted": c.accepted, "envelope_clipped": c.clipped, "envelope_nonfinite": c.nonfinite,
                "envelope_absurd": c.absurd, "envelope_refused": c.refused, "envelope_aged": c.aged,
                "envelope_braked": c.braked, "envelope_blocked": c.blocked, "envelope_stalls": c.stalls,
                "envelope_stale": c.stale, "watchdog": self.watchdog,
                "watchdog_trips": c.watchdog_trips}
