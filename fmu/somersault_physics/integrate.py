"""Fixed-step classical Runge-Kutta (RK4) for the athlete, inputs held over the step."""

import numpy as np

from .model import accelerations


def rk4_step(p, x, h, tau, reaction):
    """Advance the state x = [q, q'] (18,) by one RK4 step of h [s] with tau and reaction held."""

    def rhs(y):
        return np.concatenate([y[9:], accelerations(p, y[:9], y[9:], tau, reaction)])

    k1 = rhs(x)
    k2 = rhs(x + 0.5 * h * k1)
    k3 = rhs(x + 0.5 * h * k2)
    k4 = rhs(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_interval(p, x, dt, h_max, tau, reaction):
    """Advance x over dt [s] in ceil(dt / h_max) equal RK4 sub-steps; returns the new state (18,)."""
    n = max(1, int(np.ceil(dt / h_max - 1e-9)))
    h = dt / n
    for _ in range(n):
        x = rk4_step(p, x, h, tau, reaction)
    return x
