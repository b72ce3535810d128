"""The host side of the link (pure), and plant_bridge as a ROS node against the emulator."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sip_plant.hardware import protocol as pr
from sip_plant.hardware.emulator import Device, make_emulator
from sip_plant.hardware.link import CART_RESOLUTION, PENDULUM_RESOLUTION, HostLink, VelocityEstimator
from sip_plant.params import Limits, PlantParams

REPO = Path(__file__).resolve().parent.parent


# -- velocity estimate ----------------------------------------------------------------


def test_velocity_of_a_ramp_is_exact_after_the_transient():
    est = VelocityEstimator(cutoff=30.0, n=1)
    for k in range(200):
        v = est.update(np.array([0.7 * k * 0.002]), k * 0.002)
    assert v[0] == pytest.approx(0.7, rel=1e-9)


def test_velocity_filter_is_first_order_with_the_given_cutoff():
    fc = 10.0
    est = VelocityEstimator(cutoff=fc, n=1)
    h = 1e-3
    tau = 1 / (2 * math.pi * fc)
    est.update(np.array([0.0]), 0.0)
    out = [est.update(np.array([k * h]), k * h)[0] for k in range(1, 400)]  # unit velocity from t = 0
    k_tau = int(round(tau / h))
    assert out[k_tau - 1] == pytest.approx(1 - math.exp(-1), abs=0.01)  # 63 % after one time constant


def test_velocity_restarts_after_a_gap():
    est = VelocityEstimator(cutoff=30.0, n=1)
    est.update(np.array([0.0]), 0.0)
    est.update(np.array([1.0]), 0.002)
    assert est.update(np.array([5.0]), 1.0)[0] == 0.0
    with pytest.raises(ValueError):
        VelocityEstimator(cutoff=0.0)


# -- HostLink on a fake clock ---------------------------------------------------------------


class Loop:
    """A HostLink wired to a Device on one fake clock."""

    def __init__(self, X0=None, **link_options):
        self.dev = Device(PlantParams(), Limits(), X0, now=0.0)
        self.link = HostLink(**link_options)
        self.t = 0.0
        self.samples = []
        self.truth = []
        self._to_host(self.dev.receive(self.link.open(self.t), self.t))

    def _to_host(self, frames):
        new = self.link.receive(b"".join(frames), self.t)
        self.samples += new
        self.truth += [self.dev.plant.X.copy() for _ in new]

    def run(self, seconds, voltage=None, lag=0.0):
        end = self.t + seconds
        while self.t < end - 1e-12:
            self.t += 0.0005
            if voltage is not None:
                self.dev.receive(self.link.command(voltage, self.t), self.t + lag)
            self._to_host(self.dev.step(self.t))
            hello = self.link.poll(self.t)
            if hello:
                self._to_host(self.dev.receive(hello, self.t))


def test_conversion_to_si_hanging_and_upright():
    loop = Loop([0.0, math.pi, 0, 0])
    loop.run(0.01)
    X = loop.samples[-1].X
    assert X[0] == 0.0 and abs(X[1]) == pytest.approx(math.pi)
    loop = Loop([0.05, 0.02, 0, 0])
    loop.run(0.004)
    X = loop.samples[0].X
    assert X[0] == pytest.approx(0.05, abs=CART_RESOLUTION)
    assert X[1] == pytest.approx(0.02, abs=PENDULUM_RESOLUTION)


def test_converted_state_follows_the_plant():
    loop = Loop([0.0, 0.1, 0, 0], cutoff=20.0)
    loop.run(0.3)
    est = np.array([s.X for s in loop.samples])
    true = np.array(loop.truth)
    true[:, 1] = (true[:, 1] + math.pi) % (2 * math.pi) - math.pi
    assert np.max(np.abs(est[:, 0] - true[:, 0])) <= CART_RESOLUTION / 2 + 1e-12
    assert np.max(np.abs(est[:, 1] - true[:, 1])) <= PENDULUM_RESOLUTION / 2 + 1e-12
    # the filtered rate of the falling pendulum: quantization noise and a small lag
    assert true[-1, 3] > 0.5
    err = est[20:, 3] - true[20:, 3]
    assert np.sqrt(np.mean(err**2)) < 0.15
    assert loop.link.phase == "streaming"


def test_balances_through_the_protocol_in_process():
    """Device, HostLink and the LQR of the dissertation on one fake clock at 500 Hz, no latency."""
    from sip_control.stabilizers import make_stabilizer

    ctrl = make_stabilizer("lqr", PlantParams(), [800, 150, 1, 1], 0.1)
    dev = Device(PlantParams(), Limits(), [0.0, math.radians(3.0), 0, 0], now=0.0)
    link = HostLink()
    t = 0.0
    link.receive(b"".join(dev.receive(link.open(t), t)), t)
    alpha, V = [], []
    while t < 6.0:
        t += 0.0005
        for s in link.receive(b"".join(dev.step(t)), t):
            dev.receive(link.command(float(ctrl(s.X)), t), t)
            alpha.append(dev.plant.X[1])
            V.append(dev.voltage)
    alpha, V = np.degrees(alpha[len(alpha) // 2 :]), np.array(V[len(V) // 2 :])
    assert len(V) > 1400
    assert np.max(np.abs(alpha)) < 0.5  # well inside the dissertation's 1 degree
    # The motor voltage is the encoders' quantization error passed through the velocity filter and the gains
    # (the pendulum rests within a few counts). Its bound: the largest voltage a quantization error of at most
    # half a count on each encoder can give, sum_k |K_pos d_k + K_vel h_k| q/2 (h: the filter's impulse
    # response from position to velocity). About 6 V here; measured 2.5 V rms (white noise would give 1.8).
    K = np.asarray(ctrl.K).ravel()
    est = VelocityEstimator(link.velocity.cutoff, 1)
    T = link.state_period_us * 1e-6
    h = np.array([est.update(np.array([float(k == 1)]), k * T)[0] for k in range(2000)])
    worst = sum(q / 2 * np.sum(np.abs(K[i] * (np.arange(h.size) == 1) + K[i + 2] * h))
                for i, q in ((0, CART_RESOLUTION), (1, PENDULUM_RESOLUTION)))
    assert np.std(V) <= worst, (np.std(V), worst)


@pytest.mark.slow
def test_swings_up_and_balances_through_the_protocol_in_process():
    """Supervisor (certified catch), the recommended swing-up (``approach``) and LQR on states decoded from
    the device's frames."""
    from sip_control.stabilizers import make_stabilizer
    from sip_control.supervisor import Supervisor, SupervisorConfig
    from sip_control.swingup import make_swingup

    p = PlantParams()
    stab = make_stabilizer("lqr", p, [800, 150, 1, 1], 0.1)
    swing = make_swingup("approach", p)
    sup = Supervisor(SupervisorConfig(voltage_limit=10.0, soft_limit=0.35, swing_up=True))
    dev = Device(p, Limits(), [0.0, math.pi, 0, 0], now=0.0)
    link = HostLink()
    t = 0.0
    link.receive(b"".join(dev.receive(link.open(t), t)), t)
    alpha = []
    while t < 10.0 and sup.mode != "fault":
        t += 0.001
        for s in link.receive(b"".join(dev.step(t)), t):
            sup.observe(t, s.X)
            if sup.mode == "idle":
                assert sup.start()[0]
            u, mode, _ = sup.command(float(swing(s.X)), float(stab(s.X)))
            dev.receive(link.command(u, t), t)
            alpha.append((t, (dev.plant.X[1] + math.pi) % (2 * math.pi) - math.pi))
    modes = [m for _, _, m, _ in sup.transitions]
    assert modes == ["swing_up", "balance"], sup.transitions
    a = np.array([a for tt, a in alpha if tt > 8.0])
    assert np.max(np.abs(a)) < math.radians(1.0)


def test_latency_from_the_echoed_sequence():
    loop = Loop()
    loop.run(0.2, voltage=1.0)
    lat = np.array(loop.link.latencies)
    assert lat.size > 50
    # a command waits for the next state frame: between 0 and one period
    assert 0.0 <= lat.min() and lat.max() <= 0.002 + 1e-9
    assert loop.link.figures(loop.t)["latency_median_ms"] <= 2.0


def test_drops_are_counted_from_sequence_gaps():
    loop = Loop()
    loop.dev.faults.drop = 0.3
    loop.run(1.0)
    f = loop.link.figures(loop.t)
    trailing = (loop.dev._tx.seq - 1 - loop.link._last_seq) & 0xFFFF  # lost after the last one received
    assert f["frames_dropped"] == loop.dev.stats.dropped - trailing > 50
    assert f["frames_received"] == loop.dev.stats.states


def test_host_watchdog_and_recovery():
    loop = Loop(state_timeout=0.05, hello_retry=0.2)
    loop.run(0.1)
    assert loop.link.health(loop.t)[0] in ("ok", "warn")
    loop.dev.faults.silent = True
    loop.run(0.06)
    level, text = loop.link.health(loop.t)
    assert level == "error" and "no state" in text
    assert loop.link.timeouts == 1
    n = len(loop.samples)
    loop.run(0.3)
    assert len(loop.samples) == n  # nothing to publish while the device is silent
    loop.dev.faults.silent = False
    loop.run(0.5)
    assert loop.link.phase == "streaming" and loop.link.handshakes >= 2
    assert len(loop.samples) > n


def test_version_mismatch_is_reported():
    link = HostLink()
    link.open(0.0)
    bad_ack = pr.encode_frame(pr.HelloAck(7, 1, 1e-5, 1e-3, 100, 2000, 10.0), 0)
    link.receive(bad_ack, 0.01)
    level, text = link.health(0.01)
    assert level == "error" and "version 7" in text
    assert link.command(1.0, 0.02) == b""


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        HostLink(cart_resolution=0.0)
    with pytest.raises(ValueError):
        HostLink(state_period_us=70_000)


# -- the node, against the emulator over a pty ----------------------------------------------


class Probe:
    """An in-process rclpy node that watches the bridge's topics and sends voltages."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bridge_probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.states: list[tuple[float, object]] = []
        self.applied: list[float] = []
        self.diags: list[tuple[float, object]] = []
        self.node.create_subscription(JointState, "/sip/joint_states",
                                      lambda m: self.states.append((time.monotonic(), m)), CONTROL_QOS)
        self.node.create_subscription(Float64, "/sip/applied_voltage", lambda m: self.applied.append(m.data),
                                      CONTROL_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, DIAGNOSTICS_QOS)
        self.pub = self.node.create_publisher(Float64, "/sip/voltage", CONTROL_QOS)
        self.Float64 = Float64

    def send(self, voltage: float) -> None:
        """Command ``voltage`` as an answer to the newest state (its tag: the bridge takes no other)."""
        from msg_adapters.answer import state_tag, tag_answer

        v = tag_answer(voltage, state_tag(self.states[-1][1])) if self.states else voltage
        self.pub.publish(self.Float64(data=v))

    def _diag(self, msg):
        for s in msg.status:
            if s.name == "sip/plant_bridge":
                self.diags.append((time.monotonic(), s))

    def spin(self, seconds: float, voltage: float | None = None, every: float = 0.005) -> None:
        end = time.monotonic() + seconds
        next_pub = time.monotonic()
        while time.monotonic() < end:
            if voltage is not None and time.monotonic() >= next_pub:
                self.send(voltage)
                next_pub += every
            self.ex.spin_once(timeout_sec=0.002)

    def wait_for(self, cond, timeout: float, voltage: float | None = None) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.spin(0.05, voltage)
        return cond()

    def last_diag(self, since: float = 0.0):
        ds = [s for t, s in self.diags if t >= since]
        return ds[-1] if ds else None

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def _bridge(env, port: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "sip_plant.nodes.plant_bridge", "--ros-args", "-p", f"port:={port}",
         "-p", "reconnect_period:=0.3", "-p", "start_subscribers:=1", "-p", "commander:=bridge_probe", *extra],
        cwd=REPO, env={**env, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _stop(proc: subprocess.Popen) -> tuple[int, str]:
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"plant_bridge did not stop on SIGINT: {err}") from None
    return proc.returncode, err


@pytest.mark.ros
@pytest.mark.realtime
def test_bridge_node_against_the_emulator(ros_env, tmp_path):
    link = str(tmp_path / "board")
    emu = make_emulator(link=link).start()
    bridge = _bridge(ros_env, link)
    probe = Probe()
    try:
        # states flow: names, hanging pendulum, effort [Fc, 0]
        assert probe.wait_for(lambda: len(probe.states) > 50, 30), "no JointState from plant_bridge"
        m = probe.states[-1][1]
        assert list(m.name) == ["cart", "pendulum"]
        assert abs(m.position[1]) == pytest.approx(math.pi, abs=1e-9)
        assert len(m.effort) == 2 and m.effort[1] == 0.0

        # voltage is forwarded; the device applies it and the bridge reports it
        t0 = time.monotonic()
        probe.spin(0.6, voltage=2.0)
        snap = emu.snapshot()
        applied = [h[1] for h in list(emu.device.history) if h[0] > t0 + 0.2]
        assert np.mean(np.array(applied) == np.float32(2.0)) > 0.5  # (a loaded machine may trip the watchdog)
        assert snap["stats"]["commands"] > 10
        assert probe.applied and probe.applied[-1] == pytest.approx(2.0)
        m = probe.states[-1][1]
        assert m.position[0] > 0.001 and m.velocity[0] > 0.01
        assert m.effort[0] != 0.0

        # a broken message is dropped, not forwarded
        probe.send(math.nan)

        # commands stop: the device watchdog cuts the motor within its time
        dev = emu.device
        # (on a loaded machine, commands published earlier may still be on their way)
        assert probe.wait_for(lambda: time.monotonic() - dev._last_cmd > 0.3, 10)
        t_last = dev._last_cmd
        hist = [h for h in list(dev.history) if h[0] > t_last]
        driven = [h[0] for h in hist if h[1] != 0.0]
        assert hist[-1][0] > t_last + 0.2 and hist[-1][1] == 0.0
        assert not driven or driven[-1] - t_last < 0.100 + 0.002  # cut at the first period past 100 ms
        assert emu.snapshot()["stats"]["rejected"] == 0  # the NaN never reached the device

        # link quality in /diagnostics
        t0 = time.monotonic()
        assert probe.wait_for(lambda: probe.last_diag(t0) is not None and "watchdog" in probe.last_diag(t0).message,
                              4), "the bridge did not report the device's watchdog"
        d = probe.last_diag(t0)
        v = _values(d)
        assert int(v["frames_received"]) > 200
        # over a pty a frame is lost only when the reader falls behind and the buffer overflows
        assert int(v["frames_dropped"]) <= emu.snapshot()["tx_overflow"]
        assert int(v["bad_crc"]) == 0 and float(v["latency_median_ms"]) > 0
        assert int(v["bad_commands"]) == 1
        assert d.level == bytes([1])  # WARN: the device cut the motor

        # faults on the line are counted
        v = _values(probe.last_diag(t0))
        dropped0, bad0 = int(v["frames_dropped"]), int(v["bad_crc"]) + int(v["bad_cobs"]) + int(v["bad_length"])
        over0 = emu.snapshot()["tx_overflow"]
        with emu.lock:
            dev.faults.drop = 0.2
            dev.faults.corrupt = 0.2
        probe.spin(1.0, voltage=0.5)
        with emu.lock:
            dev.faults.drop = dev.faults.corrupt = 0.0
            lost, damaged = dev.stats.dropped, dev.stats.corrupted
        assert lost > 0 and damaged > 0
        t0 = time.monotonic() + 0.3  # a report made after later frames revealed the last gaps
        assert probe.wait_for(lambda: probe.last_diag(t0) is not None, 4)
        v = _values(probe.last_diag(t0))
        over = emu.snapshot()["tx_overflow"] - over0
        # every damaged frame is a bad frame, and every frame not received, lost or
        # damaged, a gap in the sequence (a frame cut short by a full pty buffer too)
        bad = int(v["bad_crc"]) + int(v["bad_cobs"]) + int(v["bad_length"]) - bad0
        assert damaged <= bad <= damaged + over
        assert lost + damaged <= int(v["frames_dropped"]) - dropped0 <= lost + damaged + over

        # a second publisher on /sip/voltage: whose command is it? the motor is kept off
        second = probe.node.create_publisher(probe.Float64, "/sip/voltage", 10)
        t0 = time.monotonic()
        assert probe.wait_for(lambda: probe.last_diag(t0) is not None
                              and "publishers on /sip/voltage" in probe.last_diag(t0).message, 6, voltage=2.0)
        probe.spin(0.3, voltage=2.0)
        snap = emu.snapshot()
        assert snap["voltage"] == 0.0 and not snap["status"] & pr.Status.MOTOR_ENABLED
        probe.node.destroy_publisher(second)
        assert probe.wait_for(lambda: emu.snapshot()["voltage"] == np.float32(2.0), 6, voltage=2.0)

        # the device stops sending: no more states, an error in /diagnostics
        dev.faults.silent = True
        t0 = time.monotonic()
        assert probe.wait_for(lambda: (probe.last_diag(t0) is not None
                                       and probe.last_diag(t0).level == bytes([2])), 4)
        d = probe.last_diag(t0)
        assert "no state" in d.message
        n = len(probe.states)
        probe.spin(0.5)
        assert len(probe.states) == n

        # it comes back: a new handshake, states again
        dev.faults.silent = False
        assert probe.wait_for(lambda: len(probe.states) > n + 50, 5)

        # the port disappears and comes back: reported, retried, reconnected
        emu.stop()
        t0 = time.monotonic()
        assert probe.wait_for(lambda: (probe.last_diag(t0) is not None
                                       and probe.last_diag(t0).level == bytes([2])), 5)
        emu = make_emulator(link=link).start()
        n = len(probe.states)
        assert probe.wait_for(lambda: len(probe.states) > n + 50, 10), "no reconnection"
        code, err = _stop(bridge)
        assert code == 0, err
        assert "Traceback" not in err
        assert "lost" in err or "cannot open" in err
    finally:
        probe.close()
        if bridge.poll() is None:
            bridge.kill()
        emu.stop()


@pytest.mark.ros
def test_bridge_without_a_port_reports_and_exits_cleanly(ros_env, tmp_path):
    bridge = _bridge(ros_env, str(tmp_path / "nothing"))
    probe = Probe()
    try:
        assert probe.wait_for(lambda: probe.last_diag() is not None, 20)
        d = probe.last_diag()
        assert d.level == bytes([2]) and "cannot open" in d.message
        assert bridge.poll() is None  # still running, retrying
    finally:
        probe.close()
        code, err = _stop(bridge)
    assert code == 0 and "Traceback" not in err


@pytest.mark.ros
def test_bench_bridge_prints_its_figures(ros_env):
    out = subprocess.run(
        [sys.executable, "-m", "sip_control.cli", "bench-bridge", "--duration", "1", "--warmup", "0.5"],
        cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)}, capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    for name in ("state path", "command path", "loop"):
        line = next(ln for ln in out.stdout.splitlines() if ln.startswith(name))
        assert "median" in line and "p99" in line and "no samples" not in line
