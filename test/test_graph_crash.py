"""A plant that dies mid-run leaves its fault in the bag: the graph runs on long enough for it."""

from __future__ import annotations

import os
import signal
import time

import pytest
from graph_run import finish_any, launch, node_pids

from msg_adapters.bag import BagError, read_run


@pytest.mark.ros
@pytest.mark.slow
def test_a_killed_plant_leaves_its_fault_in_the_bag(ros_env, tmp_path):
    bag = tmp_path / "bag"
    proc = launch(ros_env, tmp_path, "--duration", "0", "--bag", str(bag))
    deadline = time.monotonic() + 90
    pids = node_pids(proc)
    assert "plant_sim" in pids, "sip launch did not report its nodes"
    # the plant starts once the graph is connected: wait for a second of states in the bag, which
    # is readable while it is written (flushed every 0.1 s)
    n = 0
    while n < 500 and time.monotonic() < deadline:
        time.sleep(0.5)
        try:
            n = len(read_run(bag, recover=True).t)
        except BagError:
            n = 0
    os.kill(pids["plant_sim"], signal.SIGKILL)
    status, out, err = finish_any(proc, timeout=60)
    assert status == 1, err  # a node died: the launch reports the failure
    run = read_run(bag)
    assert len(run.t) > 500, "the run had not started before the kill"
    modes = [m for _, m in run.modes]
    assert modes[-1] == "fault", modes
    assert any("stale" in f.message for f in run.faults), [f.message for f in run.faults]


@pytest.mark.ros
@pytest.mark.slow
def test_a_killed_recorder_stops_the_cart_and_the_graph_runs_on(ros_env, tmp_path):
    """SIGKILL the recorder during balance: the supervisor stops (idle, 0 V applied), the graph is not
    torn down (the plant runs on to its duration), and the launch reports the run as not recorded."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String
    from std_srvs.srv import Trigger

    from msg_adapters.joint_state import MessageError, decode_joint_state
    from msg_adapters.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS, LATCHED_QOS
    from sip_control.faults.session import STARVED
    from sip_plant.model import motor_voltage
    from sip_plant.params import load_params

    bag = tmp_path / "bag"
    # the probe joins before the graph starts: a reader joining the plant's topics while the loop runs can
    # stall the plant's writes for a few hundred ms (docs/nodes.md, "Loop figures"), a stale-state fault
    # before the kill that this test is not about
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("recorder_kill_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    modes: list[tuple[float, str]] = []
    applied: list[tuple[float, float]] = []
    node.create_subscription(String, "/sip/mode", lambda m: modes.append((time.monotonic(), m.data)), LATCHED_QOS)
    node.create_subscription(Float64, "/sip/applied_voltage", lambda m: applied.append((time.monotonic(), m.data)),
                             CONTROL_QOS)
    # what reached the motor by the plant's own clock: each state's effort is the force of the voltage applied in
    # the period it ends ((2.32)), stamped by the plant (the probe's receive times lag under load)
    p = load_params()
    stamped: list[tuple[float, float]] = []   # (stamp as this process's monotonic time, V applied)

    def on_state(m: JointState) -> None:
        try:
            _, X, Fc = decode_joint_state(m)
        except MessageError:
            return
        wall = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        stamped.append((wall - (time.time() - time.monotonic()), float(motor_voltage(X[2], Fc, p))))
    node.create_subscription(JointState, "/sip/joint_states", on_state, CONTROL_QOS)
    reason = {"text": ""}   # the supervisor's last reason
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: reason.update(
        text=next((s.message for s in m.status if s.name == "sip/supervisor"), reason["text"])), DIAGNOSTICS_QOS)
    triggers = {op: node.create_client(Trigger, f"/sip/supervisor/{op}") for op in ("reset", "start")}
    proc = launch(ros_env, tmp_path, "--duration", "12", "--bag", str(bag))

    def spin(cond, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not cond():
            ex.spin_once(timeout_sec=0.02)
        return cond()

    try:
        pids = node_pids(proc)
        assert "recorder" in pids, "sip launch did not report its nodes"
        # a timing fault before the kill (a stale state or a late answer at the shipped 30 ms, on a loaded
        # machine) is not what this test is about: reset and start again, as a user would, at most twice;
        # any other fault fails the test
        for _ in range(3):
            # balance held for 250 applied samples from now (after a restart, not counting those before it)
            n0 = len(applied)
            up = spin(lambda n0=n0: modes and modes[-1][1] in ("balance", "fault") and (
                modes[-1][1] == "fault" or len(applied) > n0 + 250), 60)
            assert up, modes[-3:]
            if modes[-1][1] == "balance":
                break
            spin(lambda: reason["text"].startswith("fault"), 2.0)
            assert any(why in reason["text"] for why in STARVED), f"a fault before the kill: {reason['text']}"
            for op in ("reset", "start"):
                fut = triggers[op].call_async(Trigger.Request())
                assert spin(fut.done, 10.0) and fut.result().success, (op, fut.result())
            assert spin(lambda: modes[-1][1] != "fault", 5.0), modes[-3:]
        assert modes[-1][1] == "balance", modes[-3:]
        t_kill = time.monotonic()
        os.kill(pids["recorder"], signal.SIGKILL)
        assert spin(lambda: modes[-1][1] == "idle", 5.0), f"no stop after the recorder died: {modes[-3:]}"
        t_idle = next(t for t, m in modes if t > t_kill and m == "idle")
        spin(lambda: False, 1.0)
        assert proc.poll() is None, "the graph was torn down when the recorder died"
        # every period the plant ended more than 0.1 s after this probe saw the stop (the supervisor stopped
        # before that) was driven at 0 V
        late = [v for t, v in stamped if t > t_idle + 0.1]
        assert len(late) > 100, "the plant did not run on"
        assert all(abs(v) <= 1e-9 for v in late), f"driven after the stop: {max(abs(v) for v in late)} V"
    except BaseException:
        proc.send_signal(signal.SIGINT)  # no graph left running into the next test (the same domain)
        finish_any(proc, timeout=30)
        raise
    finally:
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    status, out, err = finish_any(proc, timeout=60)
    assert status == 1, err  # not recorded to the end
    assert "the recorder exited" in err, err
    print(f"stopped {t_idle - t_kill:.3f} s after the kill")
