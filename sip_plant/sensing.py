"""What the controllers see of the plant: encoder counts and filtered rates.

On the apparatus the two positions come from optical encoders (MODEL.md:
cart 2.275e-5 m/count, pendulum 2 pi/4096 rad/count) and the rates are not
measured at all: they are estimated by differentiating the counts through a
low-pass filter. :class:`Encoders` reproduces that chain for the simulated
plant, for one state or a batch.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CART_RESOLUTION", "PENDULUM_RESOLUTION", "Encoders"]

CART_RESOLUTION = 2.275e-5  # m per count, Quanser IP02 cart encoder
PENDULUM_RESOLUTION = 2 * math.pi / 4096  # rad per count, pendulum encoder


class Encoders:
    """Measured state from encoder counts, rates by a filtered difference.

    Positions are quantized to whole counts (after optional Gaussian noise of
    ``noise`` counts, standing for electrical noise and mechanical play);
    each rate is the output of the differentiating filter
    ``H(s) = wc s / (s + wc)`` discretized by backward Euler at the sample
    period ``T``:

        v_k = (v_{k-1} + wc (q_k - q_{k-1})) / (1 + wc T).

    Parameters
    ----------
    T : float
        Sample period (s).
    wc : float
        Cut-off of the differentiating filter (rad/s); default 2 pi 20 Hz.
    cart, pendulum : float
        Encoder resolutions (m/count, rad/count); 0 for no quantization.
    noise : float
        Standard deviation of position noise, in counts.
    seed : int, optional
        Seed of the noise.
    """

    def __init__(
        self,
        T: float,
        wc: float = 2 * math.pi * 20,
        cart: float = CART_RESOLUTION,
        pendulum: float = PENDULUM_RESOLUTION,
        noise: float = 0.0,
        seed: int | None = None,
    ) -> None:
        if not (T > 0 and wc > 0 and cart >= 0 and pendulum >= 0 and noise >= 0):
            raise ValueError(
                f"sensing: need T > 0, wc > 0, resolutions >= 0, noise >= 0; got "
                f"T={T!r}, wc={wc!r}, cart={cart!r}, pendulum={pendulum!r}, noise={noise!r}"
            )
        self.T, self.wc, self.noise = T, wc, noise
        self.res = np.array([cart, pendulum])
        self.rng = np.random.default_rng(seed)
        self.q: np.ndarray | None = None
        self.v: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the filter state (the next sample starts at rest)."""
        self.q = self.v = None

    def positions(self, X: np.ndarray) -> np.ndarray:
        """Quantized (and noisy) ``[x, alpha]`` of the true state(s) ``X``."""
        q = np.array(X[..., :2], dtype=float)
        if self.noise > 0:
            q = q + self.noise * np.where(self.res > 0, self.res, 1.0) * self.rng.standard_normal(q.shape)
        step = np.where(self.res > 0, self.res, 1.0)
        return np.where(self.res > 0, np.round(q / step) * step, q)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """The measured ``[x, alpha, xdot, alphadot]`` for the true state(s) ``X``.

        The first sample after construction or :meth:`reset` reports zero
        rates: the filter starts at rest, as on the bench.
        """
        q = self.positions(X)
        if self.q is None:
            self.v = np.zeros_like(q)
        else:
            dq = q - self.q
            dq[..., 1] = np.pi - np.mod(np.pi - dq[..., 1], 2 * np.pi)  # across the +-pi seam
            self.v = (self.v + self.wc * dq) / (1.0 + self.wc * self.T)
        self.q = q
        Y = np.concatenate([q, self.v], axis=-1)
        Y[..., 1] = np.pi - np.mod(np.pi - Y[..., 1], 2 * np.pi)
        return Y
