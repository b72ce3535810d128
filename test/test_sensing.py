"""Encoder quantization and filtered differentiation."""

from __future__ import annotations

import numpy as np
import pytest

from sip_plant.sensing import CART_RESOLUTION, PENDULUM_RESOLUTION, Encoders


def test_positions_are_whole_counts():
    enc = Encoders(2e-3)
    Y = enc(np.array([0.0123456, 0.3, 0.0, 0.0]))
    assert Y[0] / CART_RESOLUTION == pytest.approx(round(Y[0] / CART_RESOLUTION), abs=1e-9)
    assert Y[1] / PENDULUM_RESOLUTION == pytest.approx(round(Y[1] / PENDULUM_RESOLUTION), abs=1e-9)
    assert abs(Y[0] - 0.0123456) <= CART_RESOLUTION / 2
    assert Y[2] == 0.0 and Y[3] == 0.0  # the filter starts at rest


def test_rate_of_a_ramp_converges_to_its_slope():
    T = 2e-3
    enc = Encoders(T, cutoff=20.0)
    Y = np.array([enc(np.array([0.05 * k * T, 0.2 * k * T, 0.0, 0.0])) for k in range(1000)])
    # quantization makes the estimate fluctuate; its mean is the slope
    assert np.mean(Y[500:, 2]) == pytest.approx(0.05, rel=0.02)
    assert np.mean(Y[500:, 3]) == pytest.approx(0.2, rel=0.02)


def test_measured_angle_wraps_but_its_rate_does_not_jump():
    T = 2e-3
    enc = Encoders(T, pendulum=0.0, cart=0.0)
    angles = np.pi - 0.05 + 1.0 * T * np.arange(100)  # the plant's continuous angle crosses pi at 1 rad/s
    Y = np.array([enc(np.array([0.0, a, 0.0, 0.0])) for a in angles])
    assert Y[:, 1].max() <= np.pi and Y[-1, 1] < 0  # wrapped to (-pi, pi]
    assert Y[50:, 3].max() < 1.1 and Y[50:, 3].min() > 0.9


def test_batch_and_noise():
    enc = Encoders(1e-3, noise=1.0, seed=4)
    X = np.zeros((2000, 4))
    Y = enc(X)
    counts = Y[:, 0] / CART_RESOLUTION
    assert 0.8 < np.std(counts) < 1.3  # about one count of noise
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="sensing"):
        Encoders(0.0)
    with pytest.raises(ValueError, match="sensing"):
        Encoders(1e-3, noise=-1)
