"""Lockstep through the node graph equals the in-process simulation.

plant_sim, stabilizer, supervisor and recorder run as separate processes
(``sip launch --clock lockstep``); the bag they record must hold, at every
sample, the trajectory and the commands of :func:`sip_plant.integrate.simulate`
with the same configuration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from graph_run import finish, launch

from msg_adapters.answer import stamp_tag, tag_answer
from msg_adapters.bag import read_run, topic_counts
from msg_adapters.joint_state import sec_to_stamp, stamp_to_ns
from sip_control.analysis import analyze_run
from sip_control.stabilizers import make_stabilizer
from sip_plant.integrate import simulate
from sip_plant.params import load_amplifier, load_friction, load_limits, load_params

pytestmark = pytest.mark.ros

ALPHA0 = math.radians(5.0)  # inside the certified catch region (at rest: up to about 5.6 deg)
DURATION = 10.0
RATE = 500.0


def tagged(law):
    """``law`` answering the k-th state as the stabilizer node does: with the tag of its stamp k / RATE.

    The tag moves each voltage by up to 2**-36 of it (``msg_adapters.answer``); without it in the reference,
    the two runs part by about 1e-9 V after some seconds, more or less by the tags' luck."""
    k = iter(range(10**9))

    def answer(X):
        return tag_answer(float(law(X)), stamp_tag(stamp_to_ns(sec_to_stamp(next(k) / RATE))))
    return answer


@pytest.mark.slow
def test_lockstep_graph_equals_simulation(ros_env, tmp_path):
    bag = tmp_path / "bag"
    proc = launch(ros_env, tmp_path, "--clock", "lockstep", "--duration", str(DURATION), "--rate", str(RATE),
                  "--initial-state", "0", repr(ALPHA0), "0", "0", "--record", "--bag", str(bag))
    finish(proc, tmp_path, timeout=150)

    p, limits = load_params(), load_limits()
    # the plant node takes its dry friction and the amplifier's delay from the config, as here
    ref = simulate(tagged(make_stabilizer("lqr", p, [800.0, 150.0, 1.0, 1.0], 0.1)), [0.0, ALPHA0, 0.0, 0.0],
                   DURATION, p, dt=1e-3, control_period=1.0 / RATE, limits=limits,
                   friction=load_friction(), delay_samples=load_amplifier().delay_samples)
    run = read_run(bag)
    K = len(ref.t)
    assert K == int(DURATION * RATE) + 1
    counts = topic_counts(bag)
    for topic in ("/sip/joint_states", "/sip/stabilizer/voltage", "/sip/voltage", "/sip/applied_voltage"):
        assert counts[topic] == K, (topic, counts)
    np.testing.assert_allclose(run.t, ref.t, rtol=0, atol=1e-9)
    err = np.max(np.abs(run.X - ref.X), axis=0)
    assert np.all(err < 1e-9), f"largest state error per component {err}"
    # the command of every sample is the controller's answer to that sample's state
    np.testing.assert_allclose(run.stabilizer.value, ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.command.value, np.clip(ref.u, -limits.voltage, limits.voltage), rtol=0,
                               atol=1e-9)
    np.testing.assert_allclose(run.applied.value, ref.Vm, rtol=0, atol=1e-9)
    assert [m for _, m in run.modes] == ["idle", "balance", "idle"]  # idle: the plant finished
    assert not run.faults
    # from the bag alone: every answer carries the tag of a recorded state, every command is one of them
    audits = {a.topic: a for a in analyze_run(run, "all").pairing}
    assert audits["/sip/stabilizer/voltage"].newest + audits["/sip/stabilizer/voltage"].other == K, audits
    assert audits["/sip/voltage"].none == 0 and audits["/sip/voltage"].messages == K, audits
    # it did stabilize: the trajectory is not trivially equal
    assert abs(ref.X[-1, 1]) < math.radians(0.5) < ALPHA0
