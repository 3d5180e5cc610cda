"""The plant derived from the kinetic energy (Euler–Lagrange with JAX autodiff).

Generalised coordinates q = [x_G, y_G, θ, η, γ_R, γ_L, φ_R, φ_L] (Section 2.2):
the platform's centre of mass G, a ahead of the axle midpoint M; the heading;
the lateral and the two longitudinal slip coordinates; the wheel angles.
The kinetic energy T(q, q̇) is that of the platform (m_G at G, I_G) and of the
two wheels (m_W at their hubs, M ∓ b across the axle; I_W about the axle; I_D
about the vertical). The slips are prescribed, so the motion is
q̇ = S₁(q)v + S₂(q)γ̇ + S₃(q)η̇ (9), with v = [φ̇_R, φ̇_L], the constraints (7)
A(q)q̇ = 0 (third row with -a: the paper's +a contradicts its own S₁) and
A·S₁ = A·S₂ = A·S₃ = 0. Projecting Lagrange's equations on S₁ removes the
constraint forces and gives, with every matrix formed by autodiff of T
(`jax.hessian`, `jax.jvp`), never typed by hand:

    S₁ᵀ(d/dt ∂T/∂q̇ - ∂T/∂q) = τ - τ_d,  d/dt ∂T/∂q̇ = M̄q̈ + (∂²T/∂q̇∂q)q̇,
    q̈ = S₁v̇ + S₂γ̈ + S₃η̈ + Ṡ(v, γ̇, η̇),

solved for v̇. Its M = S₁ᵀM̄S₁, B(v) and G = S₁ᵀM̄S₃ are the paper's (12)
exactly; its Q = S₁ᵀM̄S₂ is the dimensionally corrected Q plus the wheels'
m_W·r on the diagonal, and its slip-velocity terms differ from (12)'s C η̇ and
Ω v (see docs/model.md). T depends on θ and q̇ only, so x_G, y_G come from the
pose and η, γ, φ (never needed) are set to 0.
"""

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.model.kinematics import heading, pose_rate
from wmrjax.model.robot import RobotParams
from wmrjax.model.signals import Signals

N_Q = 8  # generalised coordinates
N_W = 5  # independent velocities: v (2), γ̇ (2), η̇ (1)


def coordinates(pose: Array, robot: RobotParams) -> Array:
    """q (8,) of a pose (x_M, y_M, θ): G = M + a(cos θ, sin θ); slips and wheel angles 0."""
    cos, sin = jnp.cos(pose[2]), jnp.sin(pose[2])
    zero = jnp.zeros(5, pose.dtype)
    return jnp.concatenate([pose[:2] + robot.a * jnp.stack([cos, sin]), pose[2:3], zero])


def coordinate_rates(q: Array, w: Array, robot: RobotParams) -> Array:
    """q̇ = S₁v + S₂γ̇ + S₃η̇ (9) for w = [φ̇_R, φ̇_L, γ̇_R, γ̇_L, η̇] (rad/s, m/s)."""
    r, b, a = robot.r, robot.b, robot.a
    cos, sin = jnp.cos(q[2]), jnp.sin(q[2])
    forward = (r * (w[0] + w[1]) + w[2] + w[3]) / 2
    yaw_rate = (r * (w[0] - w[1]) + w[2] - w[3]) / (2 * b)
    lateral = w[4]
    x_g = forward * cos - lateral * sin - a * sin * yaw_rate
    y_g = forward * sin + lateral * cos + a * cos * yaw_rate
    return jnp.stack([x_g, y_g, yaw_rate, lateral, w[2], w[3], w[0], w[1]])


def velocity_maps(q: Array, robot: RobotParams) -> Array:
    """S = [S₁ S₂ S₃] (8, 5), the Jacobian of `coordinate_rates` in w."""
    return jax.jacfwd(coordinate_rates, argnums=1)(q, jnp.zeros(N_W, q.dtype), robot)


def constraint_matrix(q: Array, robot: RobotParams) -> Array:
    """A(q) of (7), (3, 8), with the third row's a sign corrected (A q̇ = 0)."""
    r, b, a = robot.r, robot.b, robot.a
    cos, sin = jnp.cos(q[2]), jnp.sin(q[2])
    zero, one = jnp.zeros_like(cos), jnp.ones_like(cos)
    rows = [
        [cos, sin, b * one, zero, -one, zero, -r * one, zero],
        [cos, sin, -b * one, zero, zero, -one, zero, -r * one],
        [-sin, cos, -a * one, -one, zero, zero, zero, zero],
    ]
    return jnp.stack([jnp.stack(row) for row in rows])


def kinetic_energy(q: Array, q_dot: Array, robot: RobotParams) -> Array:
    """T of platform and wheels, J."""
    cos, sin = jnp.cos(q[2]), jnp.sin(q[2])
    yaw_rate = q_dot[2]
    along, across = jnp.stack([cos, sin]), jnp.stack([-sin, cos])
    hub_m = q_dot[:2] - robot.a * yaw_rate * across  # M = G - a·along
    hub_r = hub_m + robot.b * yaw_rate * along  # right hub: M - b·across
    hub_l = hub_m - robot.b * yaw_rate * along
    platform = robot.m_g * jnp.sum(q_dot[:2] ** 2) + (robot.i_g + 2 * robot.i_d) * yaw_rate**2
    wheels = robot.m_w * (jnp.sum(hub_r**2) + jnp.sum(hub_l**2)) + robot.i_w * jnp.sum(
        q_dot[6:] ** 2
    )
    return (platform + wheels) / 2


def generalised_mass(q: Array, robot: RobotParams) -> Array:
    """M̄(q) = ∂²T/∂q̇² (8, 8)."""
    return jax.hessian(kinetic_energy, argnums=1)(q, jnp.zeros(N_Q, q.dtype), robot)


def reduced_matrices(q: Array, robot: RobotParams) -> tuple[Array, Array, Array]:
    """(M, Q, G) = S₁ᵀM̄(S₁, S₂, S₃): (2, 2) kg·m², (2, 2) kg·m, (2, 1) kg·m."""
    s = velocity_maps(q, robot)
    projected = s[:, :2].T @ generalised_mass(q, robot) @ s
    return projected[:, :2], projected[:, 2:4], projected[:, 4:]


def velocity_force(q: Array, w: Array, robot: RobotParams) -> Array:
    """S₁ᵀ(M̄Ṡw + (∂²T/∂q̇∂q)q̇ - ∂T/∂q) (2,), N·m: every term of the reduced
    equation that is quadratic in the velocities w (B(v)v at zero slip)."""
    q_dot = coordinate_rates(q, w, robot)
    s_dot_w = jax.jvp(lambda q_: coordinate_rates(q_, w, robot), (q,), (q_dot,))[1]
    momentum = jax.grad(kinetic_energy, argnums=1)
    momentum_rate = jax.jvp(lambda q_: momentum(q_, q_dot, robot), (q,), (q_dot,))[1]
    force = generalised_mass(q, robot) @ s_dot_w + momentum_rate
    force = force - jax.grad(kinetic_energy, argnums=0)(q, q_dot, robot)
    return velocity_maps(q, robot)[:, :2].T @ force


def plant_rates(
    signals: Signals, pose: Array, wheel_speed: Array, torque: Array, robot: RobotParams
) -> tuple[Array, Array]:
    """The Lagrangian plant, like `wmrjax.model.paper_plant.plant_rates`: (pose_dot (3,),
    wheel_accel (2,)).

    The kinematics are (5), which (9) restates for G. The wheel accelerations
    solve M v̇ = τ - τ_d - S₁ᵀ(d/dt ∂T/∂q̇ - ∂T/∂q)|_{v̇=0}, the same equation as
    `reduced_matrices` and `velocity_force` give, formed with fewer derivatives:
    ∂T/∂q̇ is linear in q̇, so M̄S₁ is ∂T/∂q̇ at q̇ = S₁, and the rest is one jvp
    of ∂T/∂q̇ along (q̇, q̈ at v̇ = 0).
    """
    q = coordinates(pose, robot)
    w = jnp.concatenate([wheel_speed, signals.slip_vel])
    q_dot = coordinate_rates(q, w, robot)
    s_dot_w = jax.jvp(lambda q_: coordinate_rates(q_, w, robot), (q,), (q_dot,))[1]
    slip_acc = jnp.concatenate([jnp.zeros(2, q.dtype), signals.slip_acc])
    q_ddot_free = coordinate_rates(q, slip_acc, robot) + s_dot_w  # q̈ at v̇ = 0

    def momentum(q_, q_dot_):
        return jax.grad(kinetic_energy, argnums=1)(q_, q_dot_, robot)

    momentum_rate = jax.jvp(momentum, (q, q_dot), (q_dot, q_ddot_free))[1]
    generalised_force = momentum_rate - jax.grad(kinetic_energy, argnums=0)(q, q_dot, robot)
    s1 = velocity_maps(q, robot)[:, :2]
    mass = s1.T @ jax.vmap(momentum, in_axes=(None, 1), out_axes=1)(q, s1)
    net = torque - signals.disturbance - s1.T @ generalised_force
    pose_dot = pose_rate(wheel_speed, signals.slip_vel, robot, heading(pose[2], signals.t))
    return pose_dot, _solve_2x2(mass, net)


def _solve_2x2(matrix: Array, rhs: Array) -> Array:
    """matrix⁻¹ rhs by Cramer's rule (cheaper than a general solve, batched or not)."""
    (a, b), (c, d) = matrix
    return jnp.stack([d * rhs[0] - b * rhs[1], a * rhs[1] - c * rhs[0]]) / (a * d - b * c)
