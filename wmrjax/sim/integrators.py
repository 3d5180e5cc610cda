"""Fixed-step integrators that turn a vector field into a step."""

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

VectorField = Callable[[Any, Any, Any], tuple[Any, Any]]  # f(t, y, args) -> (y_dot, aux)


RK4_NODES = (0, 1, 1, 2)  # the node (start, middle, end) each of the four stages is evaluated at
RK4_SHIFTS = (0.0, 0.5, 0.5, 1.0)  # stage i evaluates at y + shift_i·dt·k_(i-1)
RK4_WEIGHTS = (1.0, 2.0, 2.0, 1.0)  # y(t + dt) = y + dt/6·Σ weight_i·k_i


def rk4(f: VectorField, dt: float) -> Callable[..., tuple[Any, Any]]:
    """Classical 4th-order Runge-Kutta step for a pytree state.

    f(t, y, args) returns (y_dot, aux); step(t, y, args) returns (y(t + dt), aux
    at (t, y)), so a rollout can record what the vector field computed at each
    sample time. step(t, y, args, nodes) passes nodes = (u0, u½, u1) to f in
    place of the times t, t + dt/2, t + dt: anything that stands for those
    instants, for example the time-only inputs already evaluated there: three
    pytrees of one structure, their leaves stacked into one array per leaf. f's
    aux must be a pytree of arrays, and its y_dot must have y's structure and
    dtypes (the stages are a scan, whose carry keeps them).

    The four stages are one `lax.scan` over the stage: the compiled program holds
    f once instead of four times, so it compiles faster for a little run time
    (docs/performance.md, "Compile times, and the main job"); the arithmetic and
    its order are those of the four stages written out.
    """

    def axpy(a, x, y):
        return jax.tree.map(lambda xi, yi: yi + a.astype(xi.dtype) * xi, x, y)

    def step(t: Array, y, args, nodes=None):
        nodes = (t, t + dt / 2, t + dt) if nodes is None else nodes
        stage_nodes = jax.tree.map(lambda *at: jnp.stack([at[i] for i in RK4_NODES]), *nodes)

        def stage(carry, xs):
            total, k_previous = carry
            node, shift, weight = xs
            k, aux = f(node, axpy(shift * dt, k_previous, y), args)
            return (axpy(weight, k, total), k), aux

        zero = jax.tree.map(jnp.zeros_like, y)
        coefficients = (jnp.asarray(RK4_SHIFTS), jnp.asarray(RK4_WEIGHTS))
        (total, _), aux = jax.lax.scan(stage, (zero, zero), (stage_nodes, *coefficients))
        return axpy(jnp.asarray(dt / 6), total, y), jax.tree.map(lambda x: x[0], aux)

    return step
