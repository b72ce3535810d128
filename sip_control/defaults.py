"""The defaults of the control laws, in one place (no heavy imports: the CLI reads them at parse time).

The stabilizer node, the commands and the experiments take their weights
and the list of methods from here.
"""

from __future__ import annotations

import math

from sip_plant.envelope import TIMEOUT

__all__ = ["TIMEOUT", "RT_PRIORITY", "METHODS", "STABILIZER_DEFAULT", "Q_DEFAULT", "R_DEFAULT", "Q2_DEFAULT",
           "SOFT_LIMIT", "INITIAL_STATE_BOUNDS"]

#: SCHED_FIFO priority, in real time, of the loop's nodes (plant, controllers, supervisor; the recorder one
#: below) by default, where the user may have it (root, CAP_SYS_NICE or an rtprio limit: README, "Real-time
#: priority"); else normal scheduling, said in one line. The shipped :data:`TIMEOUT` needs it on a loaded host.
RT_PRIORITY = 10
#: The stabilizing laws: Chapter 3's five and the optimal third-order law ``albrekht`` (see
#: :mod:`sip_control.stabilizers`).
METHODS = ("lqr", "power_series", "power_series_state_q", "power_series_state_b", "sdre", "albrekht")
#: The stabilizer every command and node uses when none is chosen (``--stabilizer``).
STABILIZER_DEFAULT = "lqr"
#: State weight of (3.4), its diagonal: Table 3.1's third pair, the Q0 of (3.39).
Q_DEFAULT = (800.0, 150.0, 1.0, 1.0)
#: Input weight of (3.4) (1/V^2).
R_DEFAULT = 0.1
#: Coefficients of Q2(X) = diag(q1 x^2, q2 alpha^2, q3 xdot^2, q4 alphadot^2) of (3.39).
Q2_DEFAULT = (5.0, 2.0, 1.0, 1.0)
#: The usable half length of the track (m): the supervisor's soft limit, and the track the
#: swing-up laws plan for; short of the end stops at +-0.4 m (config/sip.yaml, ``limits.track``).
SOFT_LIMIT = 0.35
#: Bounds of a plausible initial state, SI: |x| (m: the track's end stops), |alpha| (rad), |xdot| (m/s),
#: |alphadot| (rad/s); what a cart and a pendulum can have. ``sip launch``, ``sip simulate``, ``sip emulate``
#: refuse an initial state beyond them.
INITIAL_STATE_BOUNDS = (0.4, 2 * math.pi, 5.0, 50.0)
