"""The supervisor node in a running graph: services, mode, faults, dropped messages.

plant_sim (real time), stabilizer and supervisor run as separate processes;
this test is a node of its own that calls the Trigger services, listens to
/sip/mode, /sip/voltage and /diagnostics, and injects broken messages.
"""

from __future__ import annotations

import math
import signal
import subprocess
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from graph_run import node_process as _node
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from msg_adapters.diagnostics import status_values
from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS, LATCHED_QOS
from sip_control.graph.process import teardown_cut

pytestmark = [pytest.mark.ros, pytest.mark.slow]


class Probe:
    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("supervisor_probe", context=self.ctx)
        self.exe = SingleThreadedExecutor(context=self.ctx)
        self.exe.add_node(self.node)
        self.modes: list[str] = []
        self.voltages: list[tuple[int, float]] = []  # (number of modes seen, value)
        self.diag: dict[str, str] = {}
        n = self.node
        self.events: list[tuple[float, str, object]] = []  # (receive time, topic, value), for a failure's report
        n.create_subscription(String, "/sip/mode", self._on_mode, LATCHED_QOS)
        n.create_subscription(Float64, "/sip/voltage", self._on_voltage, CONTROL_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DIAGNOSTICS_QOS)
        self.pub_state = None  # a second publisher of states, made when the test needs it (a fault of its own)
        self.pub_stab = None  # a second publisher on the stabilizer's topic, made when the test needs it
        self.srv = {s: n.create_client(Trigger, f"/sip/supervisor/{s}") for s in ("start", "stop", "reset")}

    def _on_mode(self, msg) -> None:
        self.modes.append(msg.data)
        self.events.append((time.monotonic(), "mode", msg.data))

    def _on_voltage(self, msg) -> None:
        self.voltages.append((len(self.modes), msg.data))
        self.events.append((time.monotonic(), "voltage", msg.data))

    def around(self, i_mode: int, before: int = 15, after: int = 40) -> str:
        """The events around the ``i_mode``-th mode message received, one per line."""
        idx = [j for j, e in enumerate(self.events) if e[1] == "mode"][i_mode]
        t0 = self.events[idx][0]
        return "\n".join(f"{1e3 * (t - t0):+9.2f} ms {k:8s} {v}" for t, k, v in self.events[max(0, idx - before):
                                                                                           idx + after])

    def _on_diag(self, msg) -> None:
        v = status_values(msg, "sip/supervisor")
        if v is not None:
            self.diag = v

    def wait(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            self.exe.spin_once(timeout_sec=0.02)
        return bool(cond())

    def trigger(self, name: str) -> Trigger.Response:
        assert self.srv[name].wait_for_service(timeout_sec=30.0)
        fut = self.srv[name].call_async(Trigger.Request())
        assert self.wait(fut.done, 10.0)
        return fut.result()

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _graph(ros_env) -> dict:
    # the pendulum upright at rest (the cart off centre): at 0 V it stays there while the graph comes up and
    # the test asks to start (from a tilt, it fell out of the catch region first when that took 0.3 s)
    return {
        "supervisor": _node(ros_env, "sip_control.nodes.supervisor", "autostart:=false"),
        "stabilizer": _node(ros_env, "sip_control.nodes.stabilizer"),
        "plant_sim": _node(ros_env, "sip_plant.nodes.plant_sim", "initial_state:=[0.01,0.0,0.0,0.0]",
                           "start_subscribers:=2"),
    }


def _stop(procs: dict) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for name, p in procs.items():
        try:
            rc = p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            rc = None
        err = p.stderr.read()
        # a teardown cut short after a clean run (the middleware hung in destroy_node: status 1 from
        # faulthandler) counts as the run's 0, as in sip launch (sip_control.graph.process.teardown_cut)
        assert rc == 0 or (rc == 1 and teardown_cut(err)), f"{name}: exit {rc}\n{err[-2000:]}"


@pytest.mark.realtime
def test_the_plant_going_away_is_a_stale_state_fault(ros_env):
    procs = _graph(ros_env)
    probe = Probe()
    try:
        assert probe.wait(lambda: probe.modes[-1:] == ["idle"], 60.0), "no latched mode"
        assert probe.wait(lambda: len(probe.voltages) > 20, 60.0), "no commands"
        assert probe.trigger("start").success
        assert probe.wait(lambda: probe.modes[-1] == "balance", 5.0)
        procs["plant_sim"].send_signal(signal.SIGINT)
        assert procs["plant_sim"].wait(timeout=20) == 0
        assert probe.wait(lambda: probe.modes[-1] == "fault", 5.0), probe.modes
        assert probe.wait(lambda: "stale" in probe.diag.get("reason", ""), 3.0), probe.diag
    finally:
        probe.close()
        _stop(procs)


@pytest.mark.realtime
def _start_again(probe: Probe) -> bool:
    """``start`` after the pendulum was left at 0 V (stop, fault): balance again if it is still within the
    catch region; refused, naming it, if it fell meanwhile (a loaded machine can take a second). True: balancing."""
    r = probe.trigger("start")
    if not r.success:
        assert "outside the catch region" in r.message, r.message
        return False
    assert probe.wait(lambda: probe.modes[-1] == "balance", 5.0), f"{r.message} {probe.modes[-5:]} {probe.diag}"
    return True


def test_supervisor_services_faults_and_drops(ros_env):
    procs = _graph(ros_env)
    probe = Probe()
    try:
        assert probe.wait(lambda: probe.modes[-1:] == ["idle"], 60.0), "no latched mode"
        assert probe.wait(lambda: len(probe.voltages) > 20, 60.0), "no commands"
        assert all(v == 0.0 for _, v in probe.voltages), "idle must command 0 V"

        r = probe.trigger("start")
        assert r.success, r.message
        assert probe.wait(lambda: probe.modes[-1] == "balance", 5.0)
        r = probe.trigger("start")
        assert not r.success and "already" in r.message

        assert probe.trigger("stop").success
        assert probe.wait(lambda: probe.modes[-1] == "idle", 5.0)
        if not _start_again(probe):
            pytest.skip("the pendulum fell during stop/start (a loaded machine): the fault part needs balance")

        # non-finite commands on the stabilizer's topic are a fault: 0 V until reset. They come from a second
        # publisher, which the supervisor notices too (its answers cannot be paired): either reason faults
        probe.pub_stab = probe.node.create_publisher(Float64, "/sip/stabilizer/voltage", CONTROL_QOS)

        def flood() -> bool:
            probe.pub_stab.publish(Float64(data=math.nan))
            return probe.modes[-1] == "fault"
        assert probe.wait(flood, 10.0), probe.modes
        reasons = ("finite", "out of step", "publisher")
        assert probe.wait(lambda: any(r in probe.diag.get("reason", "") for r in reasons), 3.0), probe.diag
        probe.node.destroy_publisher(probe.pub_stab)
        n_fault = len(probe.modes)
        assert probe.wait(lambda: sum(1 for n, _ in probe.voltages if n == n_fault) > 20, 5.0)
        # 0 V from the fault on. The commands received after the mode may begin with some published just
        # before the fault (two topics: this probe's executor may take the mode first): a prefix, of at
        # most 50 ms at 500 Hz; once 0 V, never anything else
        after = [v for n, v in probe.voltages if n == n_fault]
        z = next((i for i, v in enumerate(after) if v == 0.0), len(after))
        assert z <= 25 and all(v == 0.0 for v in after[z:]), probe.around(n_fault - 1)
        r = probe.trigger("start")
        assert not r.success and "reset" in r.message
        assert probe.trigger("reset").success
        assert probe.wait(lambda: probe.modes[-1] == "idle", 5.0)
        _start_again(probe)
        # a second publisher of states is a fault (the plant must be the only one); its broken states are
        # dropped and counted; 0 V from the fault on
        n_before = len(probe.modes)   # the fault may come as the publisher is matched, before its first state
        probe.pub_state = probe.node.create_publisher(JointState, "/sip/joint_states", CONTROL_QOS)
        assert probe.wait(lambda: probe.pub_state.get_subscription_count() >= 2, 10.0)  # supervisor, stabilizer
        for _ in range(5):
            probe.pub_state.publish(JointState(name=["cart"], position=[0.0], velocity=[0.0]))
        assert probe.wait(lambda: int(probe.diag.get("dropped", 0)) >= 5, 5.0), probe.diag
        assert probe.wait(lambda: probe.modes[-1] == "fault", 5.0), probe.modes
        assert "publishers on /sip/joint_states" in probe.diag.get("reason", ""), probe.diag
        assert probe.wait(lambda: sum(1 for n, _ in probe.voltages if n > n_before) > 20, 5.0), probe.modes
        after = [v for n, v in probe.voltages if n > n_before]
        z = next((i for i, v in enumerate(after) if v == 0.0), len(after))
        assert z <= 25 and all(v == 0.0 for v in after[z:]), probe.around(n_before)
        probe.node.destroy_publisher(probe.pub_state)
        probe.wait(lambda: False, 0.5)   # the graph forgets the publisher
        resyncs = int(probe.diag.get("stabilizer_resyncs", 0))
        assert probe.trigger("reset").success
        assert probe.wait(lambda: probe.modes[-1] == "idle", 5.0)
        # its states may have parted the counts of the supervisor and the stabilizer: the reset unpairs the
        # controllers and the start waits for the re-pairing (or is refused: the pendulum fell during the
        # fault). The re-pairing is by the stabilizer's first tagged answer, 2 ms after the reset: when it
        # came before the start, the start is taken at once, and the re-pairing must show in the counts.
        r = probe.trigger("start")
        if r.success and r.message.startswith("started"):
            assert probe.wait(lambda: int(probe.diag.get("stabilizer_resyncs", 0)) > resyncs, 3.0), \
                (r.message, probe.diag)
        else:
            assert (r.success and "paired with the states again" in r.message
                    or "outside the catch region" in r.message), r.message
    finally:
        probe.close()
        _stop(procs)
