"""The plant: slipping kinematics (5) and wheel dynamics (12) as one vector field."""

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.fusion import materialize
from wmrjax.robot import RobotParams, coriolis_force, mass_solve, slip_force
from wmrjax.signals import Signals


@jax.custom_jvp
def heading(theta: Array, anchor: Array) -> tuple[Array, Array]:
    """(cos θ, sin θ), computed once per use site (`wmrjax.fusion.materialize` with anchor).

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


def plant_rates(
    signals: Signals, pose: Array, wheel_speed: Array, torque: Array, robot: RobotParams
) -> tuple[Array, Array]:
    """The paper's plant: returns (pose_dot (3,), wheel_accel (2,) rad/s²).

    Kinematics (5) and dynamics (12) of the robot `robot` under the slips and
    disturbance τ_d of `signals` (one instant). torque: (2,) N·m.
    (12) is used as printed except Q, whose yaw term is dimensionally corrected
    (see `wmrjax.robot.slip_coupling_entries`).
    """
    pose_dot = pose_rate(wheel_speed, signals.slip_vel, robot, heading(pose[2], signals.t))
    net = (
        torque
        - signals.disturbance
        - coriolis_force(robot, wheel_speed, wheel_speed)
        - slip_force(robot, wheel_speed, signals.slip_vel, signals.slip_acc, pose_dot[2])
    )
    return pose_dot, mass_solve(robot, net)
