"""The plant: slipping kinematics (5) and wheel dynamics (12) as one vector field."""

import jax.numpy as jnp
from jax import Array

from wmrjax.robot import RobotParams, coriolis_force, mass_solve, slip_force
from wmrjax.scenario import Scenario, sinusoid_at, slip_at


def pose_rate(pose: Array, wheel_speed: Array, slip_vel: Array, robot: RobotParams) -> Array:
    """Kinematics (5): d/dt (x_M, y_M, θ) in (m/s, m/s, rad/s).

    pose: (3,) (x_M, y_M, θ); wheel_speed: (2,) (φ̇_R, φ̇_L) rad/s;
    slip_vel: (3,) (γ̇_R, γ̇_L, η̇) m/s (zeros for pure rolling).
    """
    r, b = robot.r, robot.b
    forward = r * (wheel_speed[0] + wheel_speed[1]) / 2 + (slip_vel[0] + slip_vel[1]) / 2
    yaw_rate = r * (wheel_speed[0] - wheel_speed[1]) / (2 * b) + (slip_vel[0] - slip_vel[1]) / (
        2 * b
    )
    cos, sin = jnp.cos(pose[2]), jnp.sin(pose[2])
    lateral = slip_vel[2]
    return jnp.stack([forward * cos - lateral * sin, forward * sin + lateral * cos, yaw_rate])


def plant_derivative(
    t: Array, pose: Array, wheel_speed: Array, torque: Array, scenario: Scenario
) -> tuple[Array, Array]:
    """The paper's plant: returns (pose_dot (3,), wheel_accel (2,) rad/s²).

    Kinematics (5) and dynamics (12) of the true robot `scenario.robot`, with the
    scenario's slips and disturbance τ_d at time t (s). torque: (2,) N·m.
    (12) is used as printed except Q, whose yaw term is dimensionally corrected
    (see `wmrjax.robot.slip_coupling_entries`).
    """
    robot = scenario.robot
    slip_vel, slip_acc = slip_at(scenario.slip, t)
    pose_dot = pose_rate(pose, wheel_speed, slip_vel, robot)
    net = (
        torque
        - sinusoid_at(scenario.disturbance, t)
        - coriolis_force(robot, wheel_speed, wheel_speed)
        - slip_force(robot, wheel_speed, slip_vel, slip_acc, pose_dot[2])
    )
    return pose_dot, mass_solve(robot, net)
