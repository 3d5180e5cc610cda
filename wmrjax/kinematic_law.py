"""Outer loop: the tracking error (13) and the kinematic law (15) with (29).

ζ = R(θ)(p_D - p_M) is the target seen from the robot; e = ζ - (C, 0).
v_c = h⁻¹(-Λe - R ṗ_D - χ̂) with χ̂ = Γ̂ · e/sqrt(‖e‖² + ς²) is the wheel-speed
command; its time derivative v̇_c, which the torque laws need, is taken exactly
along the slip-free kinematics of the measured pose and wheel speeds (the
controller has no slip knowledge), plus the target's motion and dΓ̂/dt.
"""

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.fusion import materialize
from wmrjax.gains import Gains
from wmrjax.layers import LAYERS, Layers
from wmrjax.plant import heading, pose_rate
from wmrjax.robot import RobotParams
from wmrjax.signals import TargetState

ZETA1_GUARD = 1e-3  # m: |ζ1| floor inside h⁻¹, so a singular h gives large, finite commands


def _rotate_into_body(heading: tuple[Array, Array], vec: Array) -> Array:
    """R(θ) vec, R = [[cos, sin], [-sin, cos]] (world → body); heading = (cos θ, sin θ)."""
    cos, sin = heading
    return jnp.stack([cos * vec[0] + sin * vec[1], -sin * vec[0] + cos * vec[1]])


def target_in_body(
    target: TargetState, pose: Array, heading: tuple[Array, Array]
) -> tuple[Array, Array]:
    """(ζ, R ṗ_D): target position (2,) m and velocity (2,) m/s in the body frame (13).

    heading: (cos θ, sin θ) of the pose (`wmrjax.plant.heading`).
    """
    return _rotate_into_body(heading, target.pos - pose[:2]), _rotate_into_body(heading, target.vel)


def tracking_error(zeta: Array, robot: RobotParams) -> Array:
    """e = ζ - (C, 0), m."""
    return zeta - jnp.stack([robot.c, jnp.zeros_like(robot.c)])


def solve_h(zeta: Array, rhs: Array, robot: RobotParams) -> Array:
    """h(ζ)⁻¹ rhs for the h of (14), in closed form; |ζ1| is floored at ZETA1_GUARD."""
    r, b = robot.r, robot.b
    z1 = zeta[0]
    z1 = jnp.where(jnp.abs(z1) >= ZETA1_GUARD, z1, jnp.where(z1 < 0, -ZETA1_GUARD, ZETA1_GUARD))
    diff = -2 * b * rhs[1] / (r * z1)  # φ̇_R - φ̇_L
    total = zeta[1] / b * diff - 2 * rhs[0] / r  # φ̇_R + φ̇_L
    return jnp.stack([total + diff, total - diff]) / 2


def velocity_command(
    target: TargetState,
    pose: Array,
    gamma_hat: Array,
    gains: Gains,
    model: RobotParams,
    layers: Layers = LAYERS["smooth"],
):
    """v_c of (15) with the robust term χ̂ of (29): returns (v_c (2,) rad/s, e (2,) m).

    layers: the boundary-layer variant of χ̂ (`wmrjax.layers.LAYERS`).
    """
    zeta, target_vel = target_in_body(target, pose, heading(pose[2], gains.kappa))
    e = tracking_error(zeta, model)
    zeta, target_vel, e = materialize((zeta, target_vel, e), gains.kappa)
    chi_hat = gamma_hat * layers.direction(e, gains.varsigma)
    rhs = materialize(-gains.lam * e - target_vel - chi_hat, gains.kappa)
    return solve_h(zeta, rhs, model), e


def velocity_command_and_rate(
    target: TargetState,
    pose: Array,
    wheel_speed: Array,
    gamma_hat: Array,
    gamma_rate: Array,
    gains: Gains,
    model: RobotParams,
    pose_heading: tuple[Array, Array],
    layers: Layers = LAYERS["smooth"],
) -> tuple[Array, Array, Array]:
    """(v_c, v̇_c, e): the command, its exact time derivative (rad/s²) and the error.

    model: the controller's robot model (its geometry enters h and the kinematics);
    pose_heading: (cos θ, sin θ) of the pose; layers: as in `velocity_command`.
    """
    pose_dot = pose_rate(wheel_speed, jnp.zeros_like(pose), model, pose_heading)

    def command(pose_, gamma_, pos_, vel_):
        target_ = TargetState(pos_, vel_, target.acc)
        return velocity_command(target_, pose_, gamma_, gains, model, layers)

    (v_c, e), (v_c_dot, _) = jax.jvp(
        command,
        (pose, gamma_hat, target.pos, target.vel),
        (pose_dot, gamma_rate, target.vel, target.acc),
    )
    return v_c, v_c_dot, e
