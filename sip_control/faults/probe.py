"""The probe: a node in this process that watches the running graph and injects faults.

Every message it receives is kept with its receive time on this process's
monotonic clock, from which :mod:`sip_control.faults` measures the time to a
safe state. rclpy is imported when a probe is made, not with this module.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from msg_adapters.joint_state import MessageError, decode_joint_state
from sip_control.supervisor import FAULT
from sip_plant.model import motor_voltage
from sip_plant.params import load_params

__all__ = ["Probe"]


class Probe:
    """A node in this process that watches the graph and injects faults; spun in a thread.

    Every message is kept with its receive time (``time.monotonic()``, s).

    Parameters
    ----------
    watch_only : bool
        Subscribe the 500 Hz topics (states, voltages) best effort
        (:data:`msg_adapters.ros.qos.WATCH_QOS`), as a viewer does: samples the
        probe misses are lost to it, and the loop's writers never resend them.
        For a run judged from the bag (``sip soak``); the fault scenarios, which
        judge the motor from the probe's own states, keep every sample
        (reliable, the default).
    """

    def __init__(self, watch_only: bool = False) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64, String

        from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS, LATCHED_QOS, WATCH_QOS

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("fault_probe", context=self.ctx)
        self.exe = EventsExecutor(context=self.ctx)  # the executor of the nodes (msg_adapters.ros.runtime)
        self.exe.add_node(self.node)
        self.modes: list[tuple[float, str]] = []
        self.voltages: list[tuple[float, float]] = []
        self.applied: list[tuple[float, float]] = []
        self.states: list[tuple[float, float, float]] = []   # (receive time, stamp, x) of the plant's states
        # (stamp as the probe's monotonic time, voltage applied in the period the state ends, x): what reached
        # the motor by the plant's own clock, from each state's effort (2.32) (see plant_sim, plant_bridge)
        self.stamped_applied: list[tuple[float, float, float]] = []
        self._p = load_params()
        self.controller: dict[str, list[float]] = {"stabilizer": [], "swingup": []}  # receive times
        self.diag: dict[str, dict[str, str]] = {}
        self.diag_text: dict[str, list[tuple[float, int, str]]] = {}
        n = self.node
        fast = WATCH_QOS if watch_only else CONTROL_QOS  # the 500 Hz topics
        n.create_subscription(String, "/sip/mode", lambda m: self.modes.append((time.monotonic(), m.data)),
                              LATCHED_QOS)
        n.create_subscription(Float64, "/sip/voltage", lambda m: self.voltages.append((time.monotonic(), m.data)),
                              fast)
        n.create_subscription(Float64, "/sip/applied_voltage",
                              lambda m: self.applied.append((time.monotonic(), m.data)), fast)
        n.create_subscription(JointState, "/sip/joint_states", self._on_state, fast)
        for c in self.controller:
            n.create_subscription(Float64, f"/sip/{c}/voltage", lambda m, c=c: self.controller[c].append(
                time.monotonic()), fast)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DIAGNOSTICS_QOS)
        self.pub_state = None   # a second publisher of states, opened for an injection (a fault of its own)
        self.pub_dist = n.create_publisher(Float64, "/sip/disturbance", CONTROL_QOS)
        self.rogue_u = None
        self.rogue_states = 0
        self.rogue_stamps: set[int] = set()
        self._run = True
        self.spin_errors = 0
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._run:
            try:
                self.exe.spin_once(timeout_sec=0.05)
            except Exception:  # an entity created or destroyed meanwhile, or the context shutting down
                if not self._run:
                    return
                self.spin_errors += 1

    def _on_state(self, m: Any) -> None:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if list(m.name) == ["cart", "pendulum"] and stamp not in self.rogue_stamps and len(m.position) == 2:
            self.states.append((time.monotonic(), stamp * 1e-9, m.position[0]))
            try:
                _, X, Fc = decode_joint_state(m, allow_nonfinite=True)
            except MessageError:
                return
            if math.isfinite(Fc) and math.isfinite(X[2]):
                V = float(motor_voltage(X[2], Fc, self._p))
                self.stamped_applied.append((self.monotonic(stamp * 1e-9), V, float(X[0])))

    def _on_diag(self, msg: Any) -> None:
        t = time.monotonic()
        for s in msg.status:
            self.diag[s.name] = {kv.key: kv.value for kv in s.values}
            self.diag_text.setdefault(s.name, []).append((t, s.level[0] if isinstance(s.level, bytes) else s.level,
                                                          s.message))

    # -- waiting and reading ------------------------------------------------------------------
    @staticmethod
    def wait(cond: Callable[[], bool], timeout: float) -> bool:
        """Poll ``cond`` until true or ``timeout`` (s)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            time.sleep(0.005)
        return bool(cond())

    @property
    def mode(self) -> str | None:
        return self.modes[-1][1] if self.modes else None

    def value(self, status: str, key: str, default: float = 0.0) -> float:
        """A numeric value of a diagnostic status (``default`` if absent)."""
        try:
            return float(self.diag.get(status, {}).get(key, default))
        except ValueError:
            return default

    def fault_time(self, t0: float) -> float | None:
        """Receive time of the first ``fault`` mode at or after ``t0``."""
        return next((t for t, m in list(self.modes) if t >= t0 and m == FAULT), None)

    def first_zero(self, series: list[tuple[float, float]], t0: float) -> float | None:
        """Receive time of the first exact 0 V at or after ``t0``."""
        return next((t for t, v in list(series) if t >= t0 and v == 0.0), None)

    def first_stamped_zero(self, t0: float, zero: float) -> float | None:
        """The plant's stamp (as this probe's monotonic time) of its first state at or after ``t0`` that carries
        0 V applied, within ``zero`` (V) (its effort; see ``stamped_applied``): the time of 0 V at the motor by
        the plant's clock."""
        return next((t for t, v, _ in list(self.stamped_applied) if t >= t0 and abs(v) <= zero), None)

    @staticmethod
    def monotonic(wall: float) -> float:
        """A wall-clock time (a stamp, the supervisor's ``fault_at``) as the probe's monotonic time."""
        return wall - (time.time() - time.monotonic())

    def stamped_safe_time(self, t0: float, need_voltage: bool = True) -> float | None:
        """Seconds from ``t0`` to the supervisor's safe state by its own clock: its diagnostics ``fault_at``
        (the fault) and ``zero_at`` (the first 0 V it sent in it), none before ``t0``; free of the probe's
        receive latency. None while the supervisor reports no such fault."""
        d = self.diag.get("sip/supervisor", {})
        try:
            fault = self.monotonic(float(d["fault_at"]))
            zero = self.monotonic(float(d["zero_at"])) if need_voltage else fault
        except (KeyError, ValueError):
            return None
        return None if fault < t0 or d.get("mode") != FAULT else max(fault, zero) - t0

    def safe_time(self, t0: float, applied: bool = False, need_mode: bool = True,
                  need_voltage: bool = True) -> float | None:
        """Seconds from ``t0`` to fault mode and 0 V: commanded, by the supervisor's clock
        (:meth:`stamped_safe_time`) where it reports it, else by the probe's receive times; or applied (by the
        plant, ``applied``), by the receive times of ``/sip/applied_voltage``."""
        if need_mode and not applied:
            stamped = self.stamped_safe_time(t0, need_voltage)
            if stamped is not None:
                return stamped
        tf = self.fault_time(t0) if need_mode else t0
        if tf is None:
            return None
        if not need_voltage:
            return tf - t0
        tz = self.first_zero(self.applied if applied else self.voltages, t0)
        return None if tz is None else max(tf, tz) - t0

    # -- services -----------------------------------------------------------------------------
    def _call(self, client: Any, request: Any, timeout: float = 10.0) -> Any:
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        fut = client.call_async(request)
        self.wait(fut.done, timeout)
        return fut.result() if fut.done() else None

    def trigger(self, name: str) -> tuple[bool, str]:
        """Call ``/sip/supervisor/<name>`` (std_srvs/Trigger)."""
        from std_srvs.srv import Trigger

        if not hasattr(self, "_trig"):
            self._trig = {}
        if name not in self._trig:
            self._trig[name] = self.node.create_client(Trigger, f"/sip/supervisor/{name}")
        r = self._call(self._trig[name], Trigger.Request())
        return (False, "no answer") if r is None else (bool(r.success), str(r.message))

    def home(self, timeout: float = 15.0) -> tuple[bool, str]:
        """Call ``home`` and wait until the supervisor is back in ``idle`` (the cart at the centre)."""
        t0 = time.monotonic()
        ok, text = self.trigger("home")
        return ok and self.wait(lambda: any(t > t0 and m == "idle" for t, m in list(self.modes)), timeout), text

    def get_params(self, node: str, *names: str) -> list[Any]:
        """``<node>/get_parameters`` (what ``ros2 param get`` calls): the values (None: no answer)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"/{node}/get_parameters")
        try:
            r = self._call(client, GetParameters.Request(names=list(names)))
            return [None] * len(names) if r is None else [parameter_value_to_python(v) for v in r.values]
        finally:
            self.node.destroy_client(client)

    def set_params(self, node: str, **values: Any) -> list[tuple[bool, str]]:
        """``<node>/set_parameters`` (what ``ros2 param set`` calls): ``[(successful, reason)]``."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        try:
            req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
            r = self._call(client, req)
            return [(False, "no answer")] if r is None else [(x.successful, x.reason) for x in r.results]
        finally:
            self.node.destroy_client(client)

    # -- injection ------------------------------------------------------------------------------
    def publish_state(self, names: Iterable[str] = ("cart", "pendulum"), position: Iterable[float] = (0.0, 0.0),
                      velocity: Iterable[float] = (0.0, 0.0), stamp: float | None = None) -> float:
        """Publish one rogue JointState; returns the monotonic time of publishing."""
        from sensor_msgs.msg import JointState

        from msg_adapters.joint_state import sec_to_stamp

        m = JointState(name=list(names), position=[float(v) for v in position],
                       velocity=[float(v) for v in velocity])
        m.header.stamp = sec_to_stamp(time.time() if stamp is None else stamp)
        self.rogue_stamps.add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
        t = time.monotonic()
        if self.pub_state is None:
            raise RuntimeError("publish_state: open_rogue_state() first")
        self.pub_state.publish(m)
        self.rogue_states += 1
        return t

    def _rogue_publisher(self, msg_type: Any, topic: str, readers: int, timeout: float) -> tuple[Any, float]:
        """A second publisher of ``topic``, once ``readers`` subscriptions have matched it (a message published
        before would reach no one); returns it and the monotonic time it was created."""
        from msg_adapters.ros.qos import CONTROL_QOS

        t = time.monotonic()
        pub = self.node.create_publisher(msg_type, topic, CONTROL_QOS)
        end = t + timeout
        while pub.get_subscription_count() < readers and time.monotonic() < end:
            time.sleep(0.005)
        return pub, t

    def _forget(self, pub: Any, wait: bool) -> None:
        """Destroy a rogue publisher; with ``wait``, until the graph no longer shows it (up to 5 s): until then
        the supervisor faults again at once after a reset."""
        topic = pub.topic_name
        self.node.destroy_publisher(pub)
        if wait:
            self.wait(lambda: self.node.count_publishers(topic) <= 1, 5.0)

    def open_rogue_state(self, readers: int = 3, timeout: float = 10.0) -> float:
        """A second publisher of ``/sip/joint_states``, once ``readers`` others have matched it (this probe's
        own reader of the states matches it too); returns the monotonic time it was created."""
        from sensor_msgs.msg import JointState

        self.pub_state, t = self._rogue_publisher(JointState, "/sip/joint_states", readers + 1, timeout)
        return t

    def close_rogue_state(self) -> None:
        """Destroy the second state publisher, and wait until the graph forgets it."""
        if self.pub_state is not None:
            self._forget(self.pub_state, wait=True)
            self.pub_state = None

    def open_rogue_command(self, topic: str = "/sip/voltage", readers: int = 0, timeout: float = 10.0) -> float:
        """A second publisher of Float64 on a command topic, once ``readers`` subscriptions have matched it
        (0: at once); returns the monotonic time it was created."""
        from std_msgs.msg import Float64

        self.rogue_u, t = self._rogue_publisher(Float64, topic, readers, timeout)
        return t

    def rogue_command(self, v: float) -> None:
        from std_msgs.msg import Float64

        self.rogue_u.publish(Float64(data=float(v)))

    def close_rogue_command(self, wait: bool = False) -> None:
        """Destroy the rogue commander; with ``wait``, until the graph forgets it."""
        if self.rogue_u is not None:
            self._forget(self.rogue_u, wait)
            self.rogue_u = None

    def disturb(self, v: float) -> float:
        from std_msgs.msg import Float64

        t = time.monotonic()
        self.pub_dist.publish(Float64(data=float(v)))
        return t

    def close(self) -> None:
        import rclpy

        self._run = False
        self._thread.join(timeout=5.0)
        self.exe.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
