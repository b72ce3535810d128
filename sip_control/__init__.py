"""Controllers, supervisor, experiments and analysis for the cart-pendulum."""
