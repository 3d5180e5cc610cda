"""Divergence as data: why a rollout stopped being meaningful, as an integer code."""

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.kinematic_law import target_in_body, tracking_error
from wmrjax.plant import heading
from wmrjax.robot import RobotParams
from wmrjax.signals import Signals


class Reason(enum.IntEnum):
    """Why a rollout was flagged; stored as an int32 in trajectories and costs."""

    NONE = 0  # healthy to the end
    NONFINITE = 1  # a state became NaN or inf
    ERROR_BOUND = 2  # ‖e‖ exceeded DivergenceLimits.error_max
    SINGULAR = 3  # |ζ1| fell below DivergenceLimits.zeta1_min: h is (nearly) singular
    STATE_BOUND = 4  # a wheel speed or adaptive gain exceeded its bound


class DivergenceLimits(NamedTuple):
    """Bounds past which a state counts as diverged (a pytree: may be traced)."""

    error_max: float = 20.0  # m, bound on ‖e‖ (the paper's start has ‖e‖ = 3.5 m)
    zeta1_min: float = 0.05  # m, bound on |ζ1| (h of (14) is singular at ζ1 = 0)
    wheel_speed_max: float = 1.0e3  # rad/s (50 m/s at the rim)
    adaptive_max: float = 1.0e8  # bound on Γ̂ (m/s) and Ŷ (N·m)


def health(
    signals: Signals,
    pose: Array,
    wheel_speed: Array,
    adaptive,
    model: RobotParams,
    limits: DivergenceLimits,
) -> Array:
    """Reason code (int32) of a closed-loop state; Reason.NONE if healthy.

    signals: the time-only inputs at the state's time; model: the controller's robot model.
    """
    zeta, _ = target_in_body(signals.target, pose, heading(pose[2], signals.t))
    error = tracking_error(zeta, model)
    leaves = [pose, wheel_speed, *jax.tree.leaves(adaptive)]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    state_bound = (jnp.max(jnp.abs(wheel_speed)) > limits.wheel_speed_max) | (
        jnp.max(jnp.abs(jnp.stack(jax.tree.leaves(adaptive)))) > limits.adaptive_max
    )
    return jnp.select(
        [
            ~finite,
            jnp.sum(error**2) > limits.error_max**2,
            jnp.abs(zeta[0]) < limits.zeta1_min,
            state_bound,
        ],
        [
            int(Reason.NONFINITE),
            int(Reason.ERROR_BOUND),
            int(Reason.SINGULAR),
            int(Reason.STATE_BOUND),
        ],
        default=int(Reason.NONE),
    ).astype(jnp.int32)
