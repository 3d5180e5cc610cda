"""The open-loop replay of a log: the plant driven by the logged torques."""

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.identification.windows import DEFAULT_HOLD, HOLDS
from wmrjax.model.plants import Plant
from wmrjax.model.scenario import Scenario
from wmrjax.model.signals import signals_at
from wmrjax.sim.integrators import rk4


def replay(
    scenario: Scenario,
    plant: Plant,
    state0: Array,
    t: Array,
    torque: Array,
    substeps: int,
    hold: str = DEFAULT_HOLD,
):
    """States (W, 5) (pose, wheel speeds) at the times t (W,) s, from state0 (5,) at t[0],
    open loop under the torques (W, 2) N·m, RK4 with `substeps` steps per sample
    interval; hold: "linear", the torque linear between samples, or "zoh", each held
    over [t_k, t_k+1) (`HOLDS`)."""
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    slope = 1.0 if hold == "linear" else 0.0

    def field(node, y, _):
        time_, tau = node
        pose_dot, accel = plant(signals_at(scenario, time_), y[:3], y[3:], tau, scenario.robot)
        return jnp.concatenate([pose_dot, accel]), None

    def interval(y, inputs):
        t0, t1, tau0, tau1 = inputs
        h = (t1 - t0) / substeps

        def node(fraction):
            return t0 + fraction * (t1 - t0), tau0 + slope * fraction * (tau1 - tau0)

        for m in range(substeps):
            nodes = tuple(node((m + f) / substeps) for f in (0.0, 0.5, 1.0))
            y, _ = rk4(field, h)(t0, y, None, nodes)
        return y, y

    inputs = (t[:-1], t[1:], torque[:-1], torque[1:])
    _, states = jax.lax.scan(interval, state0, inputs)
    return jnp.concatenate([state0[None], states])
