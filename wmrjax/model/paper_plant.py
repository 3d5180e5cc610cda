"""The plant: slipping kinematics (5) and wheel dynamics (12) as one vector field."""

from jax import Array

from wmrjax.model.kinematics import heading, pose_rate
from wmrjax.model.robot import RobotParams, coriolis_force, mass_solve, slip_force
from wmrjax.model.signals import Signals


def plant_rates(
    signals: Signals, pose: Array, wheel_speed: Array, torque: Array, robot: RobotParams
) -> tuple[Array, Array]:
    """The paper's plant: returns (pose_dot (3,), wheel_accel (2,) rad/s²).

    Kinematics (5) and dynamics (12) of the robot `robot` under the slips and
    disturbance τ_d of `signals` (one instant). torque: (2,) N·m.
    (12) is used as printed except Q, whose yaw term is dimensionally corrected
    (see `wmrjax.model.robot.slip_coupling_entries`).
    """
    pose_dot = pose_rate(wheel_speed, signals.slip_vel, robot, heading(pose[2], signals.t))
    net = (
        torque
        - signals.disturbance
        - coriolis_force(robot, wheel_speed, wheel_speed)
        - slip_force(robot, wheel_speed, signals.slip_vel, signals.slip_acc, pose_dot[2])
    )
    return pose_dot, mass_solve(robot, net)
