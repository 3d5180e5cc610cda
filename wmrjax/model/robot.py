"""Robot parameters (Table 1) and the matrices of the wheel dynamics (12)."""

import math
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

INERTIAL_FIELDS = ("m_g", "i_g", "m_w", "i_w", "i_d")  # masses and inertias: what a load changes


class RobotParams(NamedTuple):
    """Physical parameters of the differential-drive robot (Table 1, SI units).

    Every field is a scalar (or a batch of scalars after stacking scenarios).

    Attributes:
        m_g: platform mass, kg.
        i_g: platform yaw inertia about G, kg·m².
        a: distance M→G along the body x axis, m.
        c: look-ahead distance M→P (the tracked point), m.
        m_w: mass of one driving wheel, kg.
        i_w: inertia of one wheel about its axle, kg·m².
        i_d: inertia of one wheel about a diameter, kg·m².
        b: half the axle length, m.
        r: wheel radius, m.
        torque_limit: N·m, the most torque each wheel's motor gives, |τ_R|, |τ_L| ≤ it
            (+inf, the default: no limit). The plant gets the torque saturated to
            the true robot's limit (`wmrjax.control.saturation`); a controller that knows
            its motors uses its model's (`scenario.estimate`).
    """

    m_g: float = 10.0
    i_g: float = 5.0
    a: float = 0.2
    c: float = 0.5
    m_w: float = 2.0
    i_w: float = 0.1
    i_d: float = 0.05
    b: float = 0.25
    r: float = 0.05
    torque_limit: float = math.inf

    def scaled_inertia(self, factor: float) -> "RobotParams":
        """The same robot with masses and inertias multiplied by ``factor``.

        Geometry (a, b, c, r) is unchanged: it is the model a controller would
        hold when it knows the shape of the robot but not its load.
        """
        return self._replace(**{f: getattr(self, f) * factor for f in INERTIAL_FIELDS})


def _yaw_inertia_term(robot: RobotParams) -> Array:
    """(I_G + 2 I_D) r² / (4 b²), the yaw-inertia share of M, kg·m²."""
    return robot.r**2 / (4 * robot.b**2) * (robot.i_g + 2 * robot.i_d)


def mass_entries(robot: RobotParams) -> tuple[Array, Array]:
    """(m11, m12) of the symmetric inertia matrix M = [[m11, m12], [m12, m11]], kg·m²."""
    m_g, a, b, r = robot.m_g, robot.a, robot.b, robot.r
    yaw = _yaw_inertia_term(robot)
    m11 = m_g * (r**2 / 4 + a**2 * r**2 / (4 * b**2)) + yaw + robot.m_w * r**2 + robot.i_w
    m12 = m_g * (r**2 / 4 - a**2 * r**2 / (4 * b**2)) - yaw
    return m11, m12


def mass_matrix(robot: RobotParams) -> Array:
    """M of (12), (2, 2), kg·m²."""
    m11, m12 = mass_entries(robot)
    return jnp.stack([jnp.stack([m11, m12]), jnp.stack([m12, m11])])


def mass_apply(robot: RobotParams, accel: Array) -> Array:
    """M accel for a (2,) wheel acceleration, N·m, without forming M."""
    m11, m12 = mass_entries(robot)
    return jnp.stack([m11 * accel[0] + m12 * accel[1], m12 * accel[0] + m11 * accel[1]])


def mass_solve(robot: RobotParams, force: Array) -> Array:
    """M⁻¹ force for a (2,) wheel torque, in closed form (M is 2×2 symmetric)."""
    m11, m12 = mass_entries(robot)
    det = m11**2 - m12**2
    return jnp.stack([m11 * force[0] - m12 * force[1], m11 * force[1] - m12 * force[0]]) / det


def coriolis_coefficient(robot: RobotParams) -> Array:
    """m_G a r² / (2b), kg·m²: the coefficient of B(v) of (12) per unit μ = r(φ̇_R - φ̇_L)/2b,
    and of Ω per unit (γ̇_R - γ̇_L)/2b."""
    return robot.m_g * robot.a * robot.r**2 / (2 * robot.b)


def _skew_apply(coef: Array, v: Array) -> Array:
    """coef · [[0, 1], [-1, 0]] v."""
    return coef * jnp.stack([v[1], -v[0]])


def coriolis_matrix(robot: RobotParams, wheel_speed: Array) -> Array:
    """B(v) of (12), (2, 2), kg·m²/s: skew-symmetric (Property 2, since Ṁ = 0)."""
    mu = robot.r * (wheel_speed[0] - wheel_speed[1]) / (2 * robot.b)
    coef = coriolis_coefficient(robot) * mu
    zero = jnp.zeros_like(coef)
    return jnp.stack([jnp.stack([zero, coef]), jnp.stack([-coef, zero])])


def coriolis_force(robot: RobotParams, wheel_speed: Array, velocity: Array) -> Array:
    """B(v) · velocity without forming B, N·m."""
    mu = robot.r * (wheel_speed[0] - wheel_speed[1]) / (2 * robot.b)
    return _skew_apply(coriolis_coefficient(robot) * mu, velocity)


def slip_coupling_entries(robot: RobotParams) -> tuple[Array, Array]:
    """(Q1, Q2) of Q = [[Q1, Q2], [Q2, Q1]], kg·m.

    Uses the dimensionally corrected yaw term r/(4b²)(I_G + 2 I_D); the paper
    prints r/(4b), which is not a torque per unit slip acceleration.
    """
    m_g, a, b, r = robot.m_g, robot.a, robot.b, robot.r
    yaw = r / (4 * b**2) * (robot.i_g + 2 * robot.i_d)
    q1 = m_g * r / 4 * (1 + a**2 / b**2) + yaw
    q2 = m_g * r / 4 * (1 - a**2 / b**2) - yaw
    return q1, q2


def slip_force(
    robot: RobotParams, wheel_speed: Array, slip_vel: Array, slip_acc: Array, yaw_rate: Array
) -> Array:
    """Ω v + Q γ̈ + C η̇ + G η̈ of (12), N·m.

    slip_vel, slip_acc: (3,) = (γ̇_R, γ̇_L, η̇) in m/s and their derivatives in m/s².
    yaw_rate: the actual ω of (4), rad/s (C carries it).
    """
    m_g, a, b, r = robot.m_g, robot.a, robot.b, robot.r
    omega_slip = (slip_vel[0] - slip_vel[1]) / (2 * b)
    q1, q2 = slip_coupling_entries(robot)
    omega_term = _skew_apply(coriolis_coefficient(robot) * omega_slip, wheel_speed)
    q_term = jnp.stack([q1 * slip_acc[0] + q2 * slip_acc[1], q2 * slip_acc[0] + q1 * slip_acc[1]])
    c_term = m_g * r / 2 * yaw_rate * slip_vel[2]
    g_term = m_g * a * r / (2 * b) * slip_acc[2]
    return omega_term + q_term + jnp.stack([c_term + g_term, c_term - g_term])
