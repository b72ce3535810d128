"""The ROS side of ``sip watch``: subscriptions to the graph's status and the supervisor's Trigger services.

:class:`GraphWatch` hangs off a :class:`~msg_adapters.ros.client.GraphClient`
and hands plain values (no messages) to callbacks, so that the screen's model
(:mod:`sip_control.watch`) stays free of rclpy. It never blocks: the screen
calls :meth:`GraphWatch.poll` once per refresh, which runs the callbacks that
are ready within a small time budget, and :meth:`GraphWatch.trigger` sends a
request whose answer arrives through a later poll.

The high-rate topics (the state and the voltages, 500 Hz) are subscribed
best effort with a history of one (``msg_adapters.ros.qos.WATCH_QOS``): a poll takes the latest message of each and
DDS drops the rest, so the watch costs little however fast the loop runs.
``/sip/mode`` is reliable and transient local, ten deep (every transition
between two polls, and the current mode at once); ``/diagnostics`` as the
nodes publish it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from msg_adapters import topics as T
from msg_adapters.joint_state import try_msg_to_state
from msg_adapters.ros.client import GraphClient, NotFound
from msg_adapters.ros.qos import DIAGNOSTICS_QOS, WATCH_QOS
from msg_adapters.scalar import msg_to_mode

__all__ = ["GraphWatch", "SUPERVISOR_SERVICE", "VOLTAGE_TOPICS", "MODE_QOS"]

#: The supervisor's Trigger services: ``/sip/supervisor/<operation>`` (start, stop, reset, home).
SUPERVISOR_SERVICE = "/sip/supervisor/{}"
#: The voltages shown, by the names of :class:`sip_control.watch.WatchState`.
VOLTAGE_TOPICS = {"stabilizer": T.STABILIZER_VOLTAGE, "swingup": T.SWINGUP_VOLTAGE, "command": T.VOLTAGE,
                  "applied": T.APPLIED_VOLTAGE}
#: Every mode transition, and the current mode from the latched publisher.
MODE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _level(level: object) -> int:
    return level[0] if isinstance(level, (bytes, bytearray)) and level else int(level)  # type: ignore[call-overload]


class GraphWatch:
    """Subscriptions and service clients of one watch.

    Parameters
    ----------
    client : GraphClient
    on_state : callable(stamp, X)
        A decoded state (s; ``[x, alpha, xdot, alphadot]``).
    on_voltage : callable(which, volts)
        ``which`` a key of :data:`VOLTAGE_TOPICS`.
    on_mode : callable(mode)
    on_diagnostic : callable(name, level, message, values)
        One status of a ``/diagnostics`` array (``level`` an int, ``values`` a dict of strings).
    operations : sequence of str
        The supervisor's operations to have clients for.
    """

    def __init__(self, client: GraphClient, on_state: Callable[[float, tuple], None],
                 on_voltage: Callable[[str, float], None], on_mode: Callable[[str], None],
                 on_diagnostic: Callable[[str, int, str, Mapping[str, str]], None],
                 operations: tuple[str, ...] = ("start", "stop", "reset", "home")) -> None:
        self.client = client
        self.node = client.node
        self.handled = 0
        self._cb = (on_state, on_voltage, on_mode, on_diagnostic)
        node = self.node
        node.create_subscription(JointState, T.STATE, self._state, WATCH_QOS)
        for which, topic in VOLTAGE_TOPICS.items():
            node.create_subscription(Float64, topic, lambda m, w=which: self._voltage(w, m), WATCH_QOS)
        node.create_subscription(String, T.MODE, self._mode, MODE_QOS)
        node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._diagnostics, DIAGNOSTICS_QOS)
        self.services = {op: node.create_client(Trigger, SUPERVISOR_SERVICE.format(op)) for op in operations}
        self._pending: dict[str, tuple[object, float, Callable[[bool, str], None], Callable[[str], None]]] = {}

    # -- callbacks ------------------------------------------------------------------------

    def _state(self, msg: JointState) -> None:
        self.handled += 1
        decoded = try_msg_to_state(msg, allow_nonfinite=True)
        if decoded is not None:
            self._cb[0](decoded[0], tuple(float(v) for v in decoded[1]))

    def _voltage(self, which: str, msg: Float64) -> None:
        self.handled += 1
        self._cb[1](which, float(msg.data))

    def _mode(self, msg: String) -> None:
        self.handled += 1
        self._cb[2](msg_to_mode(msg))

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        self.handled += 1
        for s in msg.status:
            self._cb[3](s.name, _level(s.level), s.message, {kv.key: kv.value for kv in s.values})

    # -- the graph ------------------------------------------------------------------------

    def wait_for_graph(self, timeout: float) -> None:
        """Return once a supervisor publishes ``/sip/mode``; :class:`NotFound` after ``timeout``."""
        if not self.client.spin_until(lambda: self.node.count_publishers(T.MODE) > 0, timeout):
            raise NotFound(f"no running graph: nothing publishes {T.MODE} (waited {timeout:g} s)")

    def poll(self, budget: float = 0.03) -> int:
        """Run the callbacks that are ready, for at most ``budget`` seconds; how many ran."""
        start = self.handled
        end = time.monotonic() + budget
        while time.monotonic() < end:
            before = self.handled
            self.client.executor.spin_once(timeout_sec=0.0)
            if self.handled == before:
                break
        return self.handled - start

    # -- the supervisor's services ----------------------------------------------------------

    def trigger(self, operation: str, done: Callable[[bool, str], None], failed: Callable[[str], None],
                timeout: float) -> bool:
        """Call ``/sip/supervisor/<operation>``; ``done(success, message)`` from a later :meth:`poll`.

        ``failed(text)`` when the service is not in the graph (at once, and False is returned)
        or does not answer within ``timeout`` (from :meth:`expire`).
        """
        srv = self.services[operation]
        if not srv.service_is_ready():
            failed(f"service {SUPERVISOR_SERVICE.format(operation)} not available")
            return False
        if operation in self._pending:
            self._drop(operation)
        future = srv.call_async(Trigger.Request())
        self._pending[operation] = (future, time.monotonic() + timeout, done, failed)

        def answered(f, op=operation) -> None:
            self.handled += 1
            entry = self._pending.pop(op, None)
            if entry is None or entry[0] is not f or f.cancelled():
                return
            r = f.result()
            if r is None:
                entry[3]("no response")
            else:
                entry[2](bool(r.success), str(r.message))

        future.add_done_callback(answered)
        return True

    def expire(self) -> None:
        """Give up on the requests older than their timeout (their ``failed`` is called)."""
        now = time.monotonic()
        for op, (_, deadline, _, failed) in list(self._pending.items()):
            if now >= deadline:
                self._drop(op)
                failed(f"{SUPERVISOR_SERVICE.format(op)} did not answer")

    def _drop(self, operation: str) -> None:
        future, *_ = self._pending.pop(operation)
        self.services[operation].remove_pending_request(future)
