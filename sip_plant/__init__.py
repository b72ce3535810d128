"""The plant: the nonlinear cart-pendulum model, its integrators and the plant nodes."""
