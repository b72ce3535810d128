"""Metrics of Tables 3.1-3.2 on signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sip_control.metrics import (
    integral_abs,
    left_track,
    max_abs,
    mean_abs,
    response,
    settling_time,
    window_mask,
)


def test_integral_and_mean_of_a_sine():
    t = np.linspace(0.0, 2.0, 20001)
    y = 3.0 * np.sin(2 * np.pi * t)  # two periods; int |y| = 2 * 2 * 3 / pi
    assert integral_abs(t, y) == pytest.approx(12.0 / math.pi, rel=1e-6)
    assert mean_abs(t, y) == pytest.approx(6.0 / math.pi, rel=1e-6)
    assert max_abs(y) == pytest.approx(3.0, rel=1e-6)


def test_held_integral_is_a_left_riemann_sum():
    t = np.array([0.0, 1.0, 3.0, 4.0])
    V = np.array([2.0, -1.0, 5.0, 100.0])  # the last value is held beyond the record
    assert integral_abs(t, V, hold=True) == pytest.approx(2 * 1 + 1 * 2 + 5 * 1)
    assert integral_abs(t, V) == pytest.approx(1.5 + 6.0 + 52.5)
    assert mean_abs(t, V, hold=True) == pytest.approx(9.0 / 4.0)


def test_settling_time():
    t = np.arange(0, 10, 0.5)
    y = np.where(t < 3.2, 1.0, 0.01)
    y[2] = 0.0  # inside the band once before, not yet settled
    assert settling_time(t, y, 0.1) == pytest.approx(3.5)
    assert settling_time(t, np.zeros_like(t), 0.1) == 0.0
    y[-1] = 1.0
    assert settling_time(t, y, 0.1) == math.inf
    assert settling_time(t + 5.0, np.where(t < 3.2, 1.0, 0.0), 0.1) == pytest.approx(3.5)  # from the first sample


def test_window_and_errors():
    t = np.linspace(0, 10, 101)
    m = window_mask(t, (2.0, 4.0))
    assert m.sum() == 21 and t[m][0] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="before its start"):
        window_mask(t, (4.0, 2.0))
    with pytest.raises(ValueError, match="no samples"):
        window_mask(t, (20.0, 30.0))
    with pytest.raises(ValueError, match="differ in length"):
        integral_abs(t, np.zeros(5))


def test_response_of_a_decaying_run():
    t = np.linspace(0, 5, 5001)
    X = np.zeros((t.size, 4))
    X[:, 0] = 0.002 * np.exp(-t)
    X[:, 1] = math.radians(2.0) * np.exp(-2 * t)  # < 0.1 deg after ln(20)/2 s
    X[:, 2] = -0.002 * np.exp(-t)
    X[:, 3] = -2 * X[:, 1]
    Vm = np.full(t.size, -1.5)
    r = response(t, X, Vm, track=0.4)
    assert r.x_max == pytest.approx(0.002)
    assert r.alpha_avg == pytest.approx(math.radians(2.0) * (1 - math.exp(-10)) / 2 / 5, rel=1e-4)
    assert r.V_max == 1.5 and r.V_avg == pytest.approx(1.5) and r.V_integral == pytest.approx(7.5)
    assert r.settling_time == pytest.approx(math.log(20) / 2, abs=2e-3)
    assert not r.left_track and r.duration == pytest.approx(5.0)
    s = r.seed_units()
    assert s["x_max_mm"] == pytest.approx(2.0) and s["alpha_max_deg"] == pytest.approx(2.0)
    w = response(t, X, Vm, window=(1.0, 3.0))
    assert w.x_max == pytest.approx(0.002 * math.exp(-1), rel=1e-6) and w.duration == pytest.approx(2.0)
    assert left_track(np.array([[0.41, 0, 0, 0]]), 0.4)
