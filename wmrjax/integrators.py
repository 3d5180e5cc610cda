"""Fixed-step integrators that turn a vector field into a step."""

from collections.abc import Callable
from typing import Any

import jax
from jax import Array

VectorField = Callable[[Any, Any, Any], tuple[Any, Any]]  # f(t, y, args) -> (y_dot, aux)


def rk4(f: VectorField, dt: float) -> Callable[..., tuple[Any, Any]]:
    """Classical 4th-order Runge-Kutta step for a pytree state.

    f(t, y, args) returns (y_dot, aux); step(t, y, args) returns (y(t + dt), aux
    at (t, y)), so a rollout can record what the vector field computed at each
    sample time. step(t, y, args, nodes) passes nodes = (u0, u½, u1) to f in
    place of the times t, t + dt/2, t + dt: anything that stands for those
    instants, for example the time-only inputs already evaluated there.
    """

    def axpy(a, x, y):
        return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)

    def step(t: Array, y, args, nodes=None):
        start, middle, end = (t, t + dt / 2, t + dt) if nodes is None else nodes
        k1, aux = f(start, y, args)
        k2, _ = f(middle, axpy(dt / 2, k1, y), args)
        k3, _ = f(middle, axpy(dt / 2, k2, y), args)
        k4, _ = f(end, axpy(dt, k3, y), args)
        y_next = jax.tree.map(
            lambda yi, a, b, c, d: yi + dt / 6 * (a + 2 * b + 2 * c + d), y, k1, k2, k3, k4
        )
        return y_next, aux

    return step
