"""JointState, Float64, String and DiagnosticArray converters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from msg_adapters.diagnostics import ERROR, diagnostic_array, status_values
from msg_adapters.joint_state import (
    JOINT_NAMES,
    MessageError,
    msg_to_state,
    sec_to_stamp,
    stamp_to_sec,
    state_to_msg,
    try_msg_to_state,
)
from msg_adapters.scalar import float_to_msg, mode_to_msg, msg_to_float, msg_to_mode, try_msg_to_float
from sip_plant.model import motor_force
from sip_plant.params import PlantParams


def test_round_trip_is_exact_and_wraps_alpha():
    X = np.array([0.123456789, 0.3, -0.45, 2.5])
    t, Y = msg_to_state(state_to_msg(X, 12.345678912))
    assert t == pytest.approx(12.345678912, abs=1e-9)
    assert np.array_equal(Y, X)
    _, Y = msg_to_state(state_to_msg([0.0, 3 * math.pi / 2, 0.0, 0.0], 0.0))
    assert Y[1] == pytest.approx(-math.pi / 2)
    _, Y = msg_to_state(state_to_msg([0.0, math.pi, 0.0, 0.0], 0.0))
    assert Y[1] == pytest.approx(math.pi)  # (-pi, pi]: +pi stays


def test_layout():
    p = PlantParams()
    Fc = float(motor_force(0.2, 3.0, p))
    m = state_to_msg([0.1, 0.2, 0.3, 0.4], 1.0, Fc)
    assert tuple(m.name) == JOINT_NAMES == ("cart", "pendulum")
    assert list(m.position) == [0.1, 0.2] and list(m.velocity) == [0.3, 0.4]
    assert list(m.effort) == [Fc, 0.0]


def test_joints_found_by_name_and_empty_effort_accepted():
    m = JointState(name=["pendulum", "cart"], position=[0.2, 0.1], velocity=[0.4, 0.3], effort=[])
    assert np.array_equal(msg_to_state(m)[1], [0.1, 0.2, 0.3, 0.4])


def _js(**kw):
    base = dict(name=["cart", "pendulum"], position=[0.0, 0.1], velocity=[0.0, 0.0], effort=[0.0, 0.0])
    base.update(kw)
    return JointState(**base)


@pytest.mark.parametrize("broken, words", [
    (_js(name=["cart"], position=[0.0], velocity=[0.0], effort=[0.0]), "names"),
    (_js(name=["cart", "arm"]), "names"),
    (_js(name=["cart", "cart"]), "names"),
    (_js(position=[0.0]), "position"),
    (_js(velocity=[0.0, 0.0, 0.0]), "velocity"),
    (_js(effort=[1.0]), "effort"),
    (_js(position=[math.nan, 0.1]), "non-finite"),
    (_js(velocity=[0.0, math.inf]), "non-finite"),
])
def test_broken_messages_are_rejected_with_a_reason(broken, words):
    with pytest.raises(MessageError, match=words):
        msg_to_state(broken)
    assert try_msg_to_state(broken) is None


def test_nonfinite_can_be_let_through_for_the_supervisor():
    _, X = msg_to_state(_js(position=[math.nan, 0.1]), allow_nonfinite=True)
    assert math.isnan(X[0])


def test_stamps():
    s = sec_to_stamp(3.000000001)
    assert (s.sec, s.nanosec) == (3, 1)
    assert stamp_to_sec(sec_to_stamp(0.002 * 4999)) == pytest.approx(9.998, abs=1e-12)


def test_scalars():
    assert msg_to_float(float_to_msg(-2.5)) == -2.5
    assert try_msg_to_float(Float64(data=math.nan)) is None
    with pytest.raises(MessageError):
        msg_to_float(Float64(data=math.inf))
    assert msg_to_mode(mode_to_msg("balance")) == "balance"


def test_diagnostics():
    a = diagnostic_array(1.5, "sip/supervisor", ERROR, "fault: stale", {"mode": "fault", "states": 3})
    assert a.status[0].level == ERROR and a.status[0].message == "fault: stale"
    assert status_values(a, "sip/supervisor") == {"mode": "fault", "states": "3"}
    assert status_values(a, "other") is None
