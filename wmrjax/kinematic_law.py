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

from wmrjax.gains import Gains
from wmrjax.layers import layer_direction
from wmrjax.plant import pose_rate
from wmrjax.robot import RobotParams
from wmrjax.scenario import Scenario, target_at

ZETA1_GUARD = 1e-3  # m: |ζ1| floor inside h⁻¹, so a singular h gives large, finite commands


def _rotate_into_body(theta: Array, vec: Array) -> Array:
    """R(θ) vec with R = [[cos, sin], [-sin, cos]] (world → body frame)."""
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([cos * vec[0] + sin * vec[1], -sin * vec[0] + cos * vec[1]])


def target_in_body(t: Array, pose: Array, scenario: Scenario) -> tuple[Array, Array]:
    """(ζ, R ṗ_D): target position (2,) m and velocity (2,) m/s in the body frame (13)."""
    p_d, v_d, _ = target_at(scenario.target, t)
    return _rotate_into_body(pose[2], p_d - pose[:2]), _rotate_into_body(pose[2], v_d)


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


def velocity_command(t: Array, pose: Array, gamma_hat: Array, gains: Gains, scenario: Scenario):
    """v_c of (15) with the robust term χ̂ of (29): returns (v_c (2,) rad/s, e (2,) m)."""
    est = scenario.estimate
    zeta, target_vel = target_in_body(t, pose, scenario)
    e = tracking_error(zeta, est)
    chi_hat = gamma_hat * layer_direction(e, gains.varsigma)
    return solve_h(zeta, -gains.lam * e - target_vel - chi_hat, est), e


def velocity_command_and_rate(
    t: Array,
    pose: Array,
    wheel_speed: Array,
    gamma_hat: Array,
    gamma_rate: Array,
    gains: Gains,
    scenario: Scenario,
) -> tuple[Array, Array, Array]:
    """(v_c, v̇_c, e): the command, its exact time derivative (rad/s²) and the error."""
    pose_dot = pose_rate(pose, wheel_speed, jnp.zeros_like(pose), scenario.estimate)

    def command(t_, pose_, gamma_):
        return velocity_command(t_, pose_, gamma_, gains, scenario)

    (v_c, e), (v_c_dot, _) = jax.jvp(
        command, (t, pose, gamma_hat), (jnp.ones_like(t), pose_dot, gamma_rate)
    )
    return v_c, v_c_dot, e
