"""Live tuning of a running stabilizer through the parameter services.

The graph runs in lockstep and is recorded. While it runs, this test (a ROS
node of its own) sends invalid changes to ``/stabilizer`` through
``set_parameters`` (what ``ros2 param set`` calls): each must be refused with
a reason, and the old gains keep running. One valid change of Q and R
(``set_parameters_atomically``) must switch the recorded commands to the new
gains from one sample on: every command before it is the old law's answer to
its state, every command from it on the new law's.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from graph_run import finish, launch
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from msg_adapters.answer import TAG_BITS
from msg_adapters.bag import read_run
from sip_control.stabilizers import make_stabilizer
from sip_plant.params import load_params

pytestmark = pytest.mark.ros

OLD = dict(Q=[800.0, 150.0, 1.0, 1.0], R=0.1)
NEW = dict(Q=[400.0, 100.0, 2.0, 2.0], R=0.2)
D = Parameter.Type.DOUBLE_ARRAY
NAN = float("nan")
INDEFINITE = [1.0, 2.0, 0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
ASYMMETRIC = [1.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]

INVALID = [
    [Parameter("Q", D, [1.0, 2.0, 3.0])],                 # wrong length
    [Parameter("Q", D, [1.0, 2.0, 3.0, 4.0, 5.0])],
    [Parameter("Q", D, [1.0] * 9)],
    [Parameter("Q", D, [800.0, NAN, 1.0, 1.0])],          # NaN
    [Parameter("Q", D, [800.0, math.inf, 1.0, 1.0])],     # inf
    [Parameter("Q", D, [-1.0, 150.0, 1.0, 1.0])],         # not PSD
    [Parameter("Q", D, INDEFINITE)],                       # symmetric, indefinite
    [Parameter("Q", D, ASYMMETRIC)],                       # not symmetric
    [Parameter("Q", D, [0.0, 0.0, 0.0, 0.0])],            # unstable mode not seen by Q
    [Parameter("Q", value="diag(1,2,3,4)")],              # wrong type
    [Parameter("Q", value=[1, 2, 3, 4])],                 # integer array: wrong type
    [Parameter("R", value=-0.1)],                          # negative R
    [Parameter("R", value=0.0)],
    [Parameter("R", value=NAN)],
    [Parameter("R", value=math.inf)],
    [Parameter("R", value=1)],                             # integer: wrong type
    [Parameter("R", value="0.2")],
    [Parameter("R", value=1e12)],                          # beyond the declared range
    [Parameter("method", value="pid")],                    # unknown method
    [Parameter("method", value="")],
    [Parameter("method", value=3)],
    [Parameter("Q2", D, [1.0, 2.0, 3.0])],
    [Parameter("Q2", D, [5.0, -2.0, 1.0, 1.0])],
    [Parameter("Q2", D, [5.0, NAN, 1.0, 1.0])],
    [Parameter("model.M", value=2.0)],                     # read-only
]


class Client:
    """A node in this process: parameter client of /stabilizer, counter of states."""

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("tuning_test", context=self.ctx)
        self.exe = SingleThreadedExecutor(context=self.ctx)
        self.exe.add_node(self.node)
        self.params = AsyncParameterClient(self.node, "stabilizer")
        self.states = 0
        self.node.create_subscription(JointState, "/sip/joint_states", self._on_state, qos_profile_sensor_data)

    def _on_state(self, _msg) -> None:
        self.states += 1

    def wait(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.exe.spin_once(timeout_sec=0.05)
        return cond()

    def call(self, future, timeout: float = 10.0):
        assert self.wait(future.done, timeout), "no answer from the parameter service"
        return future.result()

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.mark.slow
def test_live_tuning(ros_env, tmp_path):
    bag = tmp_path / "bag"
    proc = launch(ros_env, tmp_path, "--clock", "lockstep", "--duration", "8", "--record", "--bag", str(bag))
    c = Client()
    try:
        assert c.params.wait_for_services(timeout_sec=60.0), "stabilizer parameter services not up"
        assert c.wait(lambda: c.states >= 50, 60.0), "the run did not start"
        reasons = []
        for change in INVALID:
            results = c.call(c.params.set_parameters(change)).results
            assert len(results) == 1
            assert not results[0].successful, f"accepted {change[0].name} = {change[0].value!r}"
            assert results[0].reason, f"no reason for {change[0].name} = {change[0].value!r}"
            reasons.append(results[0].reason)
        got = c.call(c.params.get_parameters(["Q", "R", "method"])).values
        assert list(got[0].double_array_value) == OLD["Q"] and got[1].double_value == OLD["R"]
        assert got[2].string_value == "lqr"
        n_before = c.states
        res = c.call(c.params.set_parameters_atomically(
            [Parameter("Q", D, NEW["Q"]), Parameter("R", value=NEW["R"])])).result
        assert res.successful, res.reason
        # still rejecting afterwards, and the run goes on
        for change in INVALID[:3]:
            assert not c.call(c.params.set_parameters(change)).results[0].successful
        assert c.wait(lambda: c.states > n_before + 50, 30.0), "the run stopped after the change"
    finally:
        c.close()
    finish(proc, tmp_path, timeout=150)

    assert len(set(reasons)) > 10, reasons  # the reasons say what is wrong, not one generic message
    p = load_params()
    old = make_stabilizer("lqr", p, OLD["Q"], OLD["R"])
    new = make_stabilizer("lqr", p, NEW["Q"], NEW["R"])
    run = read_run(bag)
    u = run.stabilizer.value
    assert len(u) == len(run.t) == 4001
    # equal but for the tag each answer carries in its lowest bits (msg_adapters.answer)
    tag = 2.0 ** -(52 - TAG_BITS)
    is_old = np.abs(u - old(run.X)) <= tag * np.abs(old(run.X)) + 1e-12
    is_new = np.abs(u - new(run.X)) <= tag * np.abs(new(run.X)) + 1e-12
    assert np.all(is_old | is_new), "a command from neither law"
    k = int(np.argmax(~is_old))  # first sample not answered by the old law
    assert 50 <= k < len(u) - 50, (k, n_before)
    assert np.all(is_old[:k]) and np.all(is_new[k:]), "the commands do not switch at one sample"
    assert not run.faults
