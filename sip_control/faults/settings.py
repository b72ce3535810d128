"""The suite's bounds and goal, and the settings of a run (the nodes' detection timeout, the plant's rate)."""

from __future__ import annotations

from dataclasses import dataclass

from sip_control.defaults import TIMEOUT
from sip_control.graph.spec import NODES, GraphOptions

__all__ = ["BOUND", "LOSS_BOUND", "GOAL", "TIMEOUT", "GRAPH_NODES", "MARGIN", "RECOVERY_HOLD", "timeouts", "Settings",
           "GraphStartTimeout"]

#: How long the harness waits for an outcome (s); the time to the safe state is asserted against
#: :meth:`Settings.safe_bound`, not against this.
BOUND = 3.0
#: Added to the detection timeout and two plant periods in :meth:`Settings.safe_bound` (s): the supervisor's
#: check timer (10 ms) and the probe's own receive latency of the mode and the 0 V (about 10 ms on a loaded
#: machine, docs/faults.md).
MARGIN = 0.020
#: After a reset and start the mode must stay running and the applied voltage follow the commands this long (s).
RECOVERY_HOLD = 1.0
#: Share of the plant's states the recorder may miss under load (its subscription and the
#: publisher's history bound the backlog; a reader stalled beyond it loses the oldest).
LOSS_BOUND = 0.002
#: The goal for the worst time to a safe state (s), at 500 Hz in real time.
GOAL = 0.050
#: The nodes of the graph the suite starts (with the simulated plant): those of
#: :data:`sip_control.graph.spec.NODES` but the bridge to the hardware and the Foxglove server
#: (a viewer, started only with ``--foxglove``).
GRAPH_NODES = tuple(n for n in NODES if n not in ("plant_bridge", "foxglove_bridge"))


class GraphStartTimeout(TimeoutError):
    """The graph never came up (no state and no mode reached the probe): a failure of the middleware, before any
    fault was injected (the test suite reruns it, see pyproject.toml)."""


def timeouts(t: float) -> dict[str, dict[str, float]]:
    """The nodes' detection timeouts for a timeout of ``t`` seconds.

    The plant's watchdog gets at most 0.2 s: while it waits, the plant holds the
    last command, which in swing-up drives the cart a long way; a spurious trip
    only holds 0 V until the next command.
    """
    return {"supervisor": {"controller_timeout": t, "state_timeout": t},
            "plant_sim": {"command_timeout": min(t, 0.2)}}


@dataclass(frozen=True)
class Settings:
    """The settings of one run: given to a :class:`~sip_control.faults.session.Session`, to the
    scenario groups and to :func:`~sip_control.faults.results.summary`.

    Attributes
    ----------
    timeout : float
        The nodes' detection timeout (s), see :func:`timeouts`.
    rate : float
        The plant's sample rate (Hz); by default the graph's.
    rt_priority : int
        SCHED_FIFO priority of the loop's nodes (0: normal scheduling), as ``sip launch --rt-priority``.
    """

    timeout: float = TIMEOUT
    rate: float = GraphOptions.rate
    rt_priority: int = GraphOptions.rt_priority

    @property
    def period(self) -> float:
        """The plant's sample period (s)."""
        return 1.0 / self.rate

    def safe_bound(self, timeout: float | None = None) -> float:
        """The asserted bound on the time to a safe state (s): the detection timeout that applies (default
        :attr:`timeout`), two plant periods (the state that shows the fault, the command that answers it) and
        :data:`MARGIN`."""
        return (self.timeout if timeout is None else timeout) + 2 * self.period + MARGIN
