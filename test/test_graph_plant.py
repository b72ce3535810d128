"""plant_sim alone: end stops in /diagnostics, broken commands, lockstep answers, disturbance pulse, hold."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from graph_run import REPO, node_process
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from msg_adapters.answer import stamp_tag, state_tag, tag_answer
from msg_adapters.diagnostics import status_values
from msg_adapters.joint_state import msg_to_state, stamp_to_ns
from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS
from sip_plant.integrate import Plant
from sip_plant.params import load_amplifier, load_friction, load_limits, load_params

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _plant(env, *params: str) -> subprocess.Popen:
    # the probe commands the plant here (the plant applies the commands of this node only)
    return node_process(env, "sip_plant.nodes.plant_sim", "commander:=plant_probe", *params)


class Probe:
    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("plant_probe", context=self.ctx)
        self.exe = SingleThreadedExecutor(context=self.ctx)
        self.exe.add_node(self.node)
        self.states: list[tuple[float, np.ndarray]] = []
        self.clock: list[float] = []
        self.diag: dict[str, str] = {}
        n = self.node
        self.tag = 0  # the answer tag of the newest state (the plant takes only commands tagged with a recent one)
        self.respond = None   # the state's stamp (ns) -> the command sent at it (None: none)
        self.applied: list[float] = []
        n.create_subscription(Float64, "/sip/applied_voltage", lambda m: self.applied.append(m.data), CONTROL_QOS)
        n.create_subscription(JointState, "/sip/joint_states", self._on_state, CONTROL_QOS)
        n.create_subscription(Clock, "/clock", lambda m: self.clock.append(m.clock.sec + 1e-9 * m.clock.nanosec),
                              CONTROL_QOS)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, DIAGNOSTICS_QOS)
        self.pub_u = n.create_publisher(Float64, "/sip/voltage", CONTROL_QOS)
        self.pub_d = n.create_publisher(Float64, "/sip/disturbance", CONTROL_QOS)

    def _on_state(self, msg: JointState) -> None:
        self.states.append(msg_to_state(msg))
        self.tag = state_tag(msg)
        if self.respond is not None:
            self.pub_u.publish(Float64(data=self.respond(stamp_to_ns(msg.header.stamp))))

    def answer(self, u: float) -> None:
        """Command ``u`` (V) as an answer to the newest state (its tag in the low bits)."""
        self.pub_u.publish(Float64(data=tag_answer(u, self.tag)))

    def _on_diag(self, msg) -> None:
        v = status_values(msg, "sip/plant_sim")
        if v is not None:
            self.diag = v

    def wait(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            self.exe.spin_once(timeout_sec=0.02)
        return bool(cond())

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=20) == 0, proc.stderr.read()[-2000:]


def test_end_stop_disturbance_and_broken_commands(ros_env, tmp_path):
    stats = tmp_path / "stats.json"
    # cart heading for the end of the track at 1 m/s, no controller: it hits the stop (the plant's
    # soft limit with the 0 V rule: no command is 0 V anyway; braking would keep it off the stop)
    proc = _plant(ros_env, "initial_state:=[0.38,0.0,1.0,0.0]", "start_subscribers:=1",
                  f"stats_file:={stats}", "envelope.brake_voltage:=0.0")
    probe = Probe()
    try:
        assert probe.wait(lambda: int(probe.diag.get("end_stop_hits", 0)) >= 1, 60.0), probe.diag
        assert max(X[0] for _, X in probe.states) == pytest.approx(0.4)
        for _ in range(5):
            probe.pub_u.publish(Float64(data=math.nan))
        assert probe.wait(lambda: int(probe.diag.get("dropped", 0)) >= 5, 5.0), probe.diag
    finally:
        probe.close()
        _stop(proc)
    s = json.loads(stats.read_text())
    assert s["end_stop_hits"] >= 1 and s["dropped"] == 5 and s["commands"] == 0


def test_lockstep_waits_for_each_answer_then_holds_on_timeout(ros_env):
    proc = _plant(ros_env, "clock:=lockstep", "start_subscribers:=1", "start_settle:=0.2",
                  "lockstep_timeout:=1.0", "initial_state:=[0.0,0.1,0.0,0.0]")
    probe = Probe()
    try:
        assert probe.wait(lambda: len(probe.states) == 1, 60.0)
        # no answer: the plant waits (nothing new for well under its timeout)
        assert not probe.wait(lambda: len(probe.states) > 1, 0.5)
        for k in range(1, 6):
            probe.answer(1.0)
            assert probe.wait(lambda k=k: len(probe.states) == k + 1, 5.0)
        t = [s[0] for s in probe.states]
        # /clock is published before each state, but the two topics may reach the probe in either order
        assert probe.wait(lambda: len(probe.clock) >= len(t), 2.0)
        assert np.allclose(np.diff(t), 0.002, atol=1e-9) and probe.clock[: len(t)] == pytest.approx(t, abs=1e-9)
        # the disturbance pulse: an impulsive change of alpha before the next step
        probe.pub_d.publish(Float64(data=0.1))
        assert probe.wait(lambda: int(probe.diag.get("disturbances", 0)) == 1, 5.0), probe.diag
        probe.answer(-2.0)
        assert probe.wait(lambda: len(probe.states) == 7, 5.0)
        p, lim = load_params(), load_limits()
        # the node's plant has the config's dry friction and amplifier delay: the command applied
        # over a period is the one answered delay_samples states earlier (answers 1..5: 1 V, then -2 V)
        d = load_amplifier().delay_samples
        answers = [1.0] * 5 + [-2.0, -2.0]  # the last: the held command of the stale step
        ref = Plant(p, probe.states[5][1] + np.array([0.0, 0.1, 0.0, 0.0]), 1e-3, lim, friction=load_friction())
        np.testing.assert_allclose(probe.states[6][1], ref.advance(answers[5 - d], 2), rtol=0, atol=1e-12)
        # no answer within lockstep_timeout: one step with the held command, counted stale
        assert probe.wait(lambda: len(probe.states) == 8, 5.0)
        assert probe.wait(lambda: int(probe.diag.get("stale_steps", 0)) >= 1, 3.0), probe.diag
        ref.advance(answers[6 - d], 2)
        np.testing.assert_allclose(probe.states[7][1], ref.X, rtol=0, atol=1e-12)
        # a command that carries no state's tag (another process's) would answer its state at 0 V: below
    finally:
        probe.close()
        _stop(proc)


def test_only_commands_that_answer_a_recent_state_reach_the_motor(ros_env):
    """The plant's answer check (sip_plant.commander.AnswerCheck), from another process, shipped window.

    Commands from the one publisher the plant accepts, as a process that does not know the tags (a rogue
    whose writer the plant has not counted yet looks the same to it), as an answer to a state far older
    than the window, and as answers to each newest state: only the last reach /sip/applied_voltage. The first
    two carry none of the tags of the 40 states either side (the stamps are known ahead: origin + k periods),
    so the test does not depend on a tag's chance match.
    """
    period = 2_000_000  # ns, the shipped 500 Hz

    def near(ns: int) -> set[int]:  # the tags of the 40 states before and after the one stamped ns
        return {stamp_tag(ns + period * j) for j in range(-40, 41)}

    def foreign(ns: int) -> float:  # a value that carries no tag of a state near this one (not by chance)
        return tag_answer(1.0, next(t for t in range(1 << 16) if t not in near(ns)))

    def old(ns: int) -> float:      # an answer to a state 50 or more states back (its tag none of the near)
        return tag_answer(1.0, next(stamp_tag(ns - period * j) for j in range(50, 200)
                                    if stamp_tag(ns - period * j) not in near(ns)))

    proc = _plant(ros_env, "start_subscribers:=1")
    probe = Probe()
    try:
        assert probe.wait(lambda: len(probe.states) > 50, 60.0)
        for respond, what in ((foreign, "untagged"), (old, "an old tag")):
            probe.respond = respond
            n0 = len(probe.applied)
            assert probe.wait(lambda n0=n0: len(probe.applied) > n0 + 100, 10.0)
            assert max(abs(v) for v in probe.applied[n0:]) == 0.0, f"{what}: a command reached the motor"
        assert probe.wait(lambda: int(probe.diag.get("untagged", 0)) >= 150, 3.0), probe.diag
        probe.respond = lambda ns: tag_answer(1.0, stamp_tag(ns))
        n0 = len(probe.applied)
        assert probe.wait(lambda: sum(v == pytest.approx(1.0, abs=1e-9) for v in probe.applied[n0:]) > 50, 10.0)
    finally:
        probe.close()
        _stop(proc)


def test_stall_report_prints_where_the_loop_stood_still(ros_env, tmp_path):
    """``stall_report`` shorter than a period (1 ms at 500 Hz): every wait for the next tick is a 'stall'."""
    log = open(tmp_path / "plant.log", "w")
    argv = [sys.executable, "-m", "sip_plant.nodes.plant_sim", "--ros-args", "--params-file",
            str(REPO / "config" / "sip.yaml"), "-p", "start_subscribers:=1", "-p", "stall_report:=0.001",
            "-p", "commander:=plant_probe"]
    proc = subprocess.Popen(argv, cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)}, stdout=log,
                            stderr=subprocess.STDOUT)
    probe = Probe()
    try:
        assert probe.wait(lambda: len(probe.states) > 50, 60.0)
    finally:
        probe.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        log.close()
    text = (tmp_path / "plant.log").read_text()
    assert "stall: plant_sim has not ticked for" in text and "in spin_node" in text, text[-2000:]
    assert "Traceback" not in text
