"""Geometry of the pose: the heading's cosine and sine, and the slipping kinematics (5)."""

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax._infra.fusion import materialize
from wmrjax.model.robot import RobotParams


@jax.custom_jvp
def heading(theta: Array, anchor: Array) -> tuple[Array, Array]:
    """(cos θ, sin θ), computed once per use site (`wmrjax._infra.fusion.materialize` with anchor).

    Its derivative reuses the two values (d cos θ = -sin θ dθ, d sin θ = cos θ dθ)
    rather than evaluating them again in every fused kernel of the tangents.
    """
    return materialize((jnp.cos(theta), jnp.sin(theta)), anchor)


@heading.defjvp
def _heading_jvp(primals, tangents):
    theta, anchor = primals
    d_theta = tangents[0]
    cos, sin = heading(theta, anchor)
    return (cos, sin), (-sin * d_theta, cos * d_theta)


def pose_rate(
    wheel_speed: Array, slip_vel: Array, robot: RobotParams, heading: tuple[Array, Array]
) -> Array:
    """Kinematics (5): d/dt (x_M, y_M, θ) in (m/s, m/s, rad/s).

    wheel_speed: (2,) (φ̇_R, φ̇_L) rad/s; slip_vel: (3,) (γ̇_R, γ̇_L, η̇) m/s
    (zeros for pure rolling); heading: (cos θ, sin θ) of the pose.
    """
    r, b = robot.r, robot.b
    forward = r * (wheel_speed[0] + wheel_speed[1]) / 2 + (slip_vel[0] + slip_vel[1]) / 2
    yaw_rate = (r * (wheel_speed[0] - wheel_speed[1]) + slip_vel[0] - slip_vel[1]) / (2 * b)
    cos, sin = heading
    lateral = slip_vel[2]
    return jnp.stack([forward * cos - lateral * sin, forward * sin + lateral * cos, yaw_rate])
