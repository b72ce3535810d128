"""The QoS profiles of the project's topics.

Control topics are reliable so that lockstep loses no message (a reliable
publisher also serves best-effort subscribers), with a history deep enough
(2000 samples: 4 s at 500 Hz, and about 1 s of a lockstep run, which goes as
fast as the nodes answer) that a reader stalled by a busy machine, the
recorder above all, still receives every sample (at 200, a lockstep run at
load average 8 lost up to a third of its states in the bag); the mode is latched
(transient local) so that a late subscriber learns the current mode.

A reader that only watches a control topic (``sip watch``, the Foxglove
bridge, ``sip soak``'s probe) subscribes best effort with a history of one
(``WATCH_QOS``): a reliable writer sends it each sample once and never repairs
its gaps, so a viewer starved by a busy machine loses samples of its own and
costs the loop nothing (a reliable reader that falls behind makes the loop's
writers resend at every heartbeat, in the loop's real-time threads).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["CONTROL_QOS", "LATCHED_QOS", "DIAGNOSTICS_QOS", "WATCH_QOS"]

CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=2000,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
WATCH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
)
