"""What every controller shares: its adaptive state and its output.

A controller is a pure function
``control(target, pose, wheel_speed, adaptive, gains, model) -> ControlOutput``
that sees only the known target motion (`wmrjax.signals.TargetState`), measured
quantities (pose, wheel speeds, its own state) and its robot model (the
scenario's `estimate`); never the slips, the disturbance or the true robot.
Its state evolves as d(adaptive)/dt = `ControlOutput.adaptive_rate`,
integrated by the rollout together with the plant.
"""

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array


class AdaptiveGains(NamedTuple):
    """The robust controller's online gains (constant zero for FL).

    Fields:
        gamma_hat: () Γ̂, m/s: kinematic robust gain (bound on the slip term χ).
        y_hat: () Ŷ, N·m: dynamic robust gain (bound on the lumped uncertainty d).
    """

    gamma_hat: Array
    y_hat: Array

    @classmethod
    def zeros(cls, dtype=None) -> "AdaptiveGains":
        """Both gains at 0: the paper's start."""
        dtype = dtype or jnp.result_type(float)
        return cls(jnp.zeros((), dtype), jnp.zeros((), dtype))


class ControlOutput(NamedTuple):
    """One evaluation of a controller.

    Fields:
        torque: (2,) N·m, (τ_R, τ_L).
        adaptive_rate: `AdaptiveGains`, d/dt of the adaptive gains (m/s², N·m/s).
        error: (2,) m, e = ζ - (C, 0).
        s: (2,) rad/s, s = v - v_c.
    """

    torque: Array
    adaptive_rate: AdaptiveGains
    error: Array
    s: Array
