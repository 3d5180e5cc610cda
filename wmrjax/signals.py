"""What depends on time only: slips, disturbance and target, at one instant or on a grid.

The rollout evaluates these signals for a whole block of steps at once, on the
grid of RK4 nodes t, t + dt/2, t + dt, outside the recursion over the state:
there they are one vectorised computation instead of transcendentals inside
every stage of every step.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.scenario import Scenario, sinusoid_at, slip_at, target_at


class TargetState(NamedTuple):
    """The target D at one instant: all that the controllers know of the future.

    Fields:
        pos: (2,) m, p_D.
        vel: (2,) m/s, ṗ_D.
        acc: (2,) m/s², p̈_D.
    """

    pos: Array
    vel: Array
    acc: Array


class Signals(NamedTuple):
    """Every time-only input of the closed loop at one instant.

    Fields:
        t: () s.
        slip_vel: (3,) m/s, (γ̇_R, γ̇_L, η̇).
        slip_acc: (3,) m/s², their time derivatives.
        disturbance: (2,) N·m, τ_d.
        target: `TargetState`, the target at t.
    """

    t: Array
    slip_vel: Array
    slip_acc: Array
    disturbance: Array
    target: TargetState


def signals_at(scenario: Scenario, t: Array, anchor: Array | None = None) -> Signals:
    """The scenario's signals at time t (s); anchor: see `wmrjax.scenario.slip_at`."""
    slip_vel, slip_acc = slip_at(scenario.slip, t, anchor)
    disturbance = sinusoid_at(scenario.disturbance, t)
    return Signals(t, slip_vel, slip_acc, disturbance, TargetState(*target_at(scenario.target, t)))


def rk4_node_signals(scenario: Scenario, first_step: Array, dt: float, n_steps: int, dtype):
    """Signals at the RK4 nodes of steps first_step … first_step + n_steps - 1 of dt (s).

    Returns (start, middle, end): `Signals` with a leading axis n_steps, at
    k·dt, (k + ½)·dt and (k + 1)·dt for each step k (times from integer counters).
    """
    half_steps = 2 * first_step + jnp.arange(2 * n_steps + 1, dtype=jnp.int32)
    times = half_steps.astype(dtype) * (dt / 2)
    grid = jax.vmap(signals_at, in_axes=(None, 0, None))(scenario, times, times[0])
    return tuple(jax.tree.map(lambda x, i=i: x[i : i + 2 * n_steps : 2], grid) for i in range(3))
