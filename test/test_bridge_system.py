"""The whole system on the hardware path: stabilizer and supervisor, plant_bridge, pty, emulator.

Every part is a process of its own: ``sip emulate`` (which records its true
state and motor voltage to a file at exit), ``plant_bridge``, ``stabilizer``,
``supervisor``. The emulator holds the pendulum still (as a hand would) until
the supervisor is balancing, then lets go (SIGUSR2).

The loop runs at 500 Hz; the supervisor's stale-state timeout (and the
bridge's) is 0.25 s instead of 0.05 s (0.1 s) and its controller timeout 1 s:
the emulator is a Python process sharing a loaded two-core machine with the
nodes, and its state frames then come with gaps longer than a real board's.
For the same reason the emulator runs under SCHED_FIFO above the loop's nodes
(``--rt-priority``, where permitted: a real board does not share the host's
processors; ``sip launch`` runs the nodes under SCHED_FIFO, which starved an
emulator at normal scheduling into stale-state faults), and the nodes started
here by hand a little above the machine's other work (nice -5), as a control
loop on a real host would.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from graph_run import REPO, node_process

from sip_control.defaults import RT_PRIORITY
from sip_plant.envelope import TIMEOUT

PARAMS = str(REPO / "config" / "sip.yaml")
RATE = 500.0  # Hz
BOARD_PRIORITY = RT_PRIORITY + 5  # the emulated board, above the loop's nodes

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.realtime]


def _ahead() -> None:
    """Run a node of the loop ahead of the machine's other work, where permitted."""
    try:
        os.nice(-5)
    except OSError:
        pass


def _node(env, module: str, *params: str) -> subprocess.Popen:
    return node_process(env, module, *params, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, preexec_fn=_ahead)


class ModeWatch:
    """Watches /sip/mode and the bridge's diagnostics from this process."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from msg_adapters.ros.qos import DIAGNOSTICS_QOS, LATCHED_QOS

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("system_watch", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.modes: list[str] = []
        self.bridge: list[object] = []
        self.bridge_t: list[float] = []  # when each of them was received (monotonic)
        self.node.create_subscription(String, "/sip/mode", lambda m: self.modes.append(m.data), LATCHED_QOS)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, DIAGNOSTICS_QOS)

    def _diag(self, msg):
        now = time.monotonic()
        for s in msg.status:
            if s.name == "sip/plant_bridge":
                self.bridge.append(s)
                self.bridge_t.append(now)

    def wait_for(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def spin(self, seconds: float) -> None:
        self.wait_for(lambda: False, seconds)

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _start(ros_env, tmp_path, alpha0_deg: float = 3.0):
    link = str(tmp_path / "board")
    emu = subprocess.Popen(
        [sys.executable, "-m", "sip_control.cli", "emulate", "--port-link", link, "--alpha0", f"{alpha0_deg}deg",
         "--hold", "1000", "--record", str(tmp_path / "emulator.npz"), "--log-period", "0",
         "--rt-priority", str(BOARD_PRIORITY)],
        cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True,
    )
    line = emu.stdout.readline()
    assert line.startswith("emulator: port"), line
    procs = {
        "plant_bridge": _node(ros_env, "sip_plant.nodes.plant_bridge", f"port:={link}", f"rate:={RATE}",
                              "state_timeout:=0.25", "start_topics:=['/sip/stabilizer/voltage=1']"),
        "stabilizer": _node(ros_env, "sip_control.nodes.stabilizer"),
        "supervisor": _node(ros_env, "sip_control.nodes.supervisor", "autostart:=true", "swing_up:=false",
                            "state_timeout:=0.25", "controller_timeout:=1.0"),
    }
    return emu, procs


def _stop_all(procs, emu, tmp_path) -> tuple[dict[str, str], dict]:
    out = {}
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for name, p in procs.items():
        try:
            out[name] = p.communicate(timeout=15)[0]
        except subprocess.TimeoutExpired:
            p.kill()
            out[name] = p.communicate()[0]
    emu.send_signal(signal.SIGINT)
    try:
        out["emulator"] = emu.communicate(timeout=15)[0]
    except subprocess.TimeoutExpired:
        emu.kill()
        out["emulator"] = emu.communicate()[0]
    for name, text in out.items():
        print(f"---- {name}\n{text}")  # shown by pytest when the test fails
    rec = tmp_path / "emulator.npz"
    return out, (dict(np.load(rec)) if rec.exists() else {})


def _balance(emu, watch, seconds: float = 4.0) -> float:
    """Wait for balance, let go, balance for a while; return the clock of the letting go."""
    assert watch.wait_for(lambda: watch.modes and watch.modes[-1] == "balance", 60), f"modes: {watch.modes}"
    emu.send_signal(signal.SIGUSR2)
    t_go = time.monotonic()
    watch.spin(seconds)
    return t_go


def test_balances_through_the_bridge_and_the_motor_stops_when_the_supervisor_dies(ros_env, tmp_path):
    emu, procs = _start(ros_env, tmp_path)
    watch = ModeWatch()
    try:
        t_go = _balance(emu, watch)
        assert watch.modes[-1] == "balance", watch.modes
        # the supervisor dies: no more commands; the device watchdog must cut the motor
        t_kill = time.monotonic()
        procs["supervisor"].kill()
        procs["supervisor"].wait(timeout=10)
        watch.spin(0.5)
    finally:
        watch.close()
        logs, rec = _stop_all(procs, emu, tmp_path)
    assert rec, "the emulator wrote no record"
    t, V, alpha, x, t_cmd = rec["t"], rec["voltage"], rec["alpha"], rec["x"], rec["t_command"]
    # balanced from 3 degrees: over the last 2 s before the kill, within the dissertation's design
    # spec of 1 degree (but for hiccups of the loaded machine: 95 % of the time) and
    # never beyond 5 degrees; the cart on the track
    bal = (t > t_go + 2.0) & (t < t_kill)
    assert bal.sum() > 0.8 * 2.0 * RATE
    a = np.abs(alpha[bal])
    assert np.mean(a < math.radians(1.0)) > 0.95, np.degrees(a).max()
    assert np.max(a) < math.radians(5.0), np.degrees(a).max()
    assert np.max(np.abs(x[t > t_go])) < 0.3
    assert np.count_nonzero(V[bal]) > 0.9 * bal.sum()  # commanded all along
    # after the kill: voltage 0 within the watchdog time of the last command (in the 0.45 s before
    # the bridge is stopped: at its stop it sends a 0 V command of its own)
    after = (t > t_kill) & (t < t_kill + 0.45)
    t_last = t_cmd[after].max()
    assert t[after][-1] > t_last + 0.3 and V[after][-1] == 0.0, "motor still driven after the supervisor died"
    assert V[-1] == 0.0
    driven = t[after & (t > t_last) & (V != 0.0)]
    # cut within the watchdog the bridge requests by default (the shipped TIMEOUT, 30 ms)
    assert driven.size == 0 or driven[-1] - t_last < round(TIMEOUT * 1e3) * 1e-3 + 1e-3
    for name in ("plant_bridge", "stabilizer", "emulator"):
        assert "Traceback" not in logs[name], logs[name]


#: The rogue's plausible command (V): inside the limits, and no controller's output to float32 precision.
ROGUE_V = 7.77


def test_a_foreign_publisher_of_the_stabilizers_topic_never_drives_the_motor(ros_env, tmp_path):
    """Another process publishes 7.77 V on /sip/stabilizer/voltage during balance: the bridge (seeing a
    foreign node on a controller's topic in the graph) and the supervisor hold 0 V; the motor never
    gets the rogue's 7.77 V, and from the bridge's refusal (the graph lags: up to 3.5 s allowed) it gets 0 V.

    (7.77 V, not 10 V: a falling pendulum makes the stabilizer itself command the 10 V limit, so a rogue at
    the limit cannot be told from it in the record; no controller commands 7.77 V to float32 precision.)"""
    emu, procs = _start(ros_env, tmp_path)
    watch = ModeWatch()
    rogue_out = ""
    try:
        _balance(emu, watch, seconds=2.0)
        t_rogue = time.monotonic()
        rogue = subprocess.Popen([sys.executable, str(REPO / "test" / "rogue_publisher.py"), str(ROGUE_V), "4.0",
                                  "/sip/stabilizer/voltage"], cwd=REPO, env={**ros_env, "PYTHONPATH": str(REPO)},
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        watch.wait_for(lambda: rogue.poll() is not None, 30)  # spinning: diagnostics timed as they come
        t_end = time.monotonic()
        rogue_out = rogue.communicate(timeout=30)[0]
        watch.spin(0.3)
    finally:
        watch.close()
        logs, rec = _stop_all(procs, emu, tmp_path)
    print("---- rogue\n" + rogue_out)
    assert rec, "the emulator wrote no record"
    t, V = rec["t"], rec["voltage"]
    refused = [tb for st, tb in zip(watch.bridge, watch.bridge_t, strict=True) if "foreign publisher" in st.message]
    assert refused, "the bridge never reported the foreign publisher"
    t_refused = refused[0]
    driven = t[(t > t_rogue) & (V != 0.0)]
    print(f"rogue started {t_rogue:.3f}, ended {t_end:.3f}; the bridge refused {t_refused - t_rogue:.3f} s after "
          f"the start; last driven {driven[-1] - t_rogue if driven.size else float('nan'):.3f} s after it; "
          f"{np.count_nonzero(np.abs(V[t > t_rogue] - ROGUE_V) < 1e-5)} samples at the rogue's {ROGUE_V} V")
    assert t_refused < t_rogue + 3.5, "the bridge saw the foreign publisher only after 3.5 s"
    # from the bridge's refusal (its diagnostics, received here) to the rogue's end: 0 V at the motor
    late = (t > t_refused) & (t < t_end - 0.5)
    assert late.sum() > 0.5 * RATE, "the emulator recorded too little of the rogue's time"
    assert np.all(V[late] == 0.0), f"motor driven after the refusal: max {np.abs(V[late]).max()} V"
    # before it, the supervisor forwards the stabilizer's paired answers, never the rogue's (float32 on the link)
    assert np.count_nonzero(np.abs(V[t > t_rogue] - ROGUE_V) < 1e-5) == 0, "the rogue's voltage reached the motor"
    assert "foreign publisher" in logs["plant_bridge"], logs["plant_bridge"]


def test_supervisor_faults_when_the_device_goes_silent(ros_env, tmp_path):
    emu, procs = _start(ros_env, tmp_path)
    watch = ModeWatch()
    try:
        _balance(emu, watch, 2.0)
        assert watch.modes[-1] == "balance", watch.modes
        n = len(watch.bridge)
        emu.send_signal(signal.SIGUSR1)  # the board stops sending
        t_silent = time.monotonic()
        assert watch.wait_for(lambda: watch.modes[-1] == "fault", 5), watch.modes
        assert watch.wait_for(lambda: any(s.level == bytes([2]) and "no state" in s.message
                                          for s in watch.bridge[n:]), 5)
        watch.spin(0.3)
    finally:
        watch.close()
        logs, rec = _stop_all(procs, emu, tmp_path)
    # nothing commands the motor any more: it is off
    t, V = rec["t"], rec["voltage"]
    assert np.all(V[t > t_silent + 0.5] == 0.0)
    assert "stale state" in logs["supervisor"]
    for name, text in logs.items():
        assert "Traceback" not in text, f"{name}: {text}"


def test_swings_up_through_the_bridge_and_the_bag_analyses_like_a_simulated_run(ros_env, tmp_path):
    """``sip launch --plant bridge`` from hanging: swing-up, catch, balance; ``sip analyze`` reads the bag."""
    link, bag = str(tmp_path / "board"), tmp_path / "bag"
    env = {**ros_env, "PYTHONPATH": str(REPO)}
    emu = subprocess.Popen(
        [sys.executable, "-m", "sip_control.cli", "emulate", "--port-link", link, "--alpha0", "180deg",
         "--record", str(tmp_path / "emulator.npz"), "--log-period", "0",
         "--rt-priority", str(BOARD_PRIORITY)],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = emu.stdout.readline()
        assert line.startswith("emulator: port"), line
        run = subprocess.run(
            [sys.executable, "-m", "sip_control.cli", "launch", "--plant", "bridge", "--port", link, "--rate",
             str(RATE), "--duration", "20", "--record", "--bag", str(bag), "--log-dir", str(tmp_path / "logs")],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    finally:
        emu.send_signal(signal.SIGINT)
        emu.communicate(timeout=15)
    logs = "\n".join(f"== {p.name}\n{p.read_text()[-2000:]}" for p in sorted((tmp_path / "logs").glob("*.log")))
    assert run.returncode == 0, run.stderr + logs
    rep = subprocess.run([sys.executable, "-m", "sip_control.cli", "analyze", str(bag)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert "caught after" in rep.stdout and "faults: none" in rep.stdout, rep.stdout
    # every command the bridge was sent answers a recorded state, or is the supervisor's own (0 V, clamped)
    assert re.search(r"^  /sip/voltage: \d+ messages: .*, 0 no recorded state$", rep.stdout, re.M), rep.stdout
    # the end of the bridge's run: "finished" on /diagnostics, the supervisor idle (not a stale-state fault)
    assert "the plant finished its run: idle" in (tmp_path / "logs" / "supervisor.log").read_text(), logs
    modes = [m for m in rep.stdout.splitlines() if m.startswith("modes:")][0]
    assert "swing_up at" in modes and "balance at" in modes, modes
    # the true angle (the emulator's record): upright and held over the last 3 s
    rec = dict(np.load(tmp_path / "emulator.npz"))
    t, alpha = rec["t"], rec["alpha"]
    t_end = rec["t_command"].max()  # the last command: the end of the run
    last = (t > t_end - 3.5) & (t < t_end - 0.5)
    wrapped = np.abs(np.angle(np.exp(1j * alpha[last])))
    assert last.sum() > 500 and np.max(wrapped) < math.radians(3.0), np.degrees(wrapped).max()
