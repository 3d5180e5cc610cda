"""Divergence as data: how far a state is from the limits, and why a rollout stopped.

Each limit has a signed margin, positive while healthy. The rollout keeps the
margins of the last healthy state, so that it can place the crossing between
two steps (`crossing_fraction`): the time of divergence is then a smooth
function of the gains and the scenario, and a penalty on the horizon lost to
divergence has a gradient.
"""

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax._infra.numerics import all_finite
from wmrjax.control.kinematic_law import target_in_body, tracking_error
from wmrjax.model.kinematics import heading
from wmrjax.model.robot import RobotParams
from wmrjax.model.signals import Signals


class Reason(enum.IntEnum):
    """Why a rollout was flagged; stored as an int32 in trajectories and costs."""

    NONE = 0  # healthy to the end
    NONFINITE = 1  # a state became NaN or inf
    ERROR_BOUND = 2  # ‖e‖ exceeded DivergenceLimits.error_max
    SINGULAR = 3  # |ζ1| fell below DivergenceLimits.zeta1_min: h is (nearly) singular
    STATE_BOUND = 4  # a wheel speed or an entry of the controller's state exceeded its bound


class DivergenceLimits(NamedTuple):
    """Bounds past which a state counts as diverged (a pytree: may be traced).

    A target that starts at the tracked point's axle line (|ζ1| < zeta1_min at
    t = 0, for example a target at the robot's own position) is flagged SINGULAR
    at t = 0: the law (15) cannot steer towards it (`kinematic_law="point"` can,
    and is not checked against zeta1_min).

    Attributes:
        error_max: m, bound on ‖e‖ (the paper's start has ‖e‖ = 3.5 m).
        zeta1_min: m, bound on |ζ1|, the target's distance ahead of the axle
            (h of (14) is singular at ζ1 = 0); it applies to a kinematic law
            with a singular h only (`wmrjax.control.kinematic_law.KinematicLaw.singular`).
        wheel_speed_max: rad/s, bound on |φ̇_R|, |φ̇_L| (10³ rad/s is 50 m/s at the rim).
        adaptive_max: bound on every entry of the controller's state (the robust
            controller's Γ̂, m/s, and Ŷ, N·m).
    """

    error_max: float = 20.0
    zeta1_min: float = 0.05
    wheel_speed_max: float = 1.0e3
    adaptive_max: float = 1.0e8


class Margins(NamedTuple):
    """Signed distances of a state to the limits: > 0 inside, < 0 past the limit.

    Attributes:
        error: m², error_max² - ‖e‖².
        zeta1: m, |ζ1| - zeta1_min (+inf for a law without a singular set).
        state: dimensionless, 1 - the largest of max(|φ̇_R|, |φ̇_L|)/wheel_speed_max
            and the largest |entry| of the controller's state/adaptive_max.
    """

    error: Array
    zeta1: Array
    state: Array


def health(
    signals: Signals,
    pose: Array,
    wheel_speed: Array,
    controller_state,
    model: RobotParams,
    limits: DivergenceLimits,
    singular: bool = True,
) -> tuple[Array, Margins]:
    """(Reason code (int32), `Margins`) of a closed-loop state; Reason.NONE if healthy.

    signals: the time-only inputs at the state's time; model: the controller's robot
    model; singular: whether the outer law's h is singular at ζ1 = 0 (the paper's
    (15)); if not, |ζ1| is no limit and its margin is +inf.
    """
    zeta, _ = target_in_body(signals.target, pose, heading(pose[2], signals.t))
    error = tracking_error(zeta, model)
    speed = jnp.max(jnp.abs(wheel_speed)) / limits.wheel_speed_max
    state = [jnp.max(jnp.abs(x)) for x in jax.tree.leaves(controller_state)]
    gains = jnp.max(jnp.stack(state)) / limits.adaptive_max if state else jnp.zeros_like(speed)
    m = Margins(
        error=limits.error_max**2 - jnp.sum(error**2),
        zeta1=jnp.abs(zeta[0]) - limits.zeta1_min if singular else jnp.full_like(zeta[0], jnp.inf),
        state=1.0 - jnp.maximum(speed, gains),
    )
    finite = all_finite((pose, wheel_speed, controller_state))
    codes = [Reason.NONFINITE, Reason.ERROR_BOUND, Reason.SINGULAR, Reason.STATE_BOUND]
    reason = jnp.select(
        [~finite, m.error < 0, m.zeta1 < 0, m.state < 0],
        [int(code) for code in codes],
        default=int(Reason.NONE),
    ).astype(jnp.int32)
    return reason, m


def crossing_fraction(before: Margins, after: Margins, reason: Array) -> Array:
    """Where in a step (0 to 1) the margin of `reason` crossed 0, by linear interpolation.

    before: margins of the last healthy state; after: of the first unhealthy one.
    If several limits were crossed in the same step, `reason` is the first in
    the order of `Reason` and its margin is the one interpolated.
    A non-finite state has no margin to interpolate: the crossing is put at the
    end of the step (1).
    """

    def crossed_margin(m: Margins) -> Array:
        return jnp.where(
            reason == int(Reason.ERROR_BOUND),
            m.error,
            jnp.where(reason == int(Reason.SINGULAR), m.zeta1, m.state),
        )

    m0, m1 = crossed_margin(before), crossed_margin(after)
    crossed = (reason >= int(Reason.ERROR_BOUND)) & (m0 > m1)
    m1 = jnp.where(crossed, m1, m0 - 1.0)  # a safe denominator where there is no crossing
    return jnp.where(crossed, jnp.clip(m0 / (m0 - m1), 0.0, 1.0), 1.0)
