"""Fixed-step integrators that turn a vector field into a step."""

from collections.abc import Callable
from typing import Any

import jax
from jax import Array

VectorField = Callable[[Array, Any, Any], tuple[Any, Any]]  # f(t, y, args) -> (y_dot, aux)


def rk4(f: VectorField, dt: float) -> Callable[[Array, Any, Any], tuple[Any, Any]]:
    """Classical 4th-order Runge-Kutta step for a pytree state.

    f(t, y, args) returns (y_dot, aux); the step returns (y(t + dt), aux at (t, y)),
    so a rollout can record what the vector field computed at each sample time.
    """

    def axpy(a, x, y):
        return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)

    def step(t, y, args):
        k1, aux = f(t, y, args)
        k2, _ = f(t + dt / 2, axpy(dt / 2, k1, y), args)
        k3, _ = f(t + dt / 2, axpy(dt / 2, k2, y), args)
        k4, _ = f(t + dt, axpy(dt, k3, y), args)
        y_next = jax.tree.map(
            lambda yi, a, b, c, d: yi + dt / 6 * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4
        )
        return y_next, aux

    return step
