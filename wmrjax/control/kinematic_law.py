"""Outer loop: the tracking error (13) and the kinematic law (15) with (29).

ζ = R(θ)(p_D - p_M) is the target seen from the robot; e = ζ - (C, 0).
v_c = h⁻¹(-Λe - R ṗ_D - χ̂) with χ̂ = Γ̂ · e/sqrt(‖e‖² + ς²) is the wheel-speed
command (optionally with Λe bounded to a speed limit, `bounded_feedback`); its
time derivative v̇_c, which the torque laws need, is taken exactly along the
slip-free kinematics of the measured pose and wheel speeds (the controller has
no slip knowledge), plus the target's motion and dΓ̂/dt.

A kinematic law is a `KinematicLaw` object: where h of (14) is taken. Two are built in:

* `TargetLaw` (name "paper"): h(ζ), at the target, as printed. Then ė = -Λe - χ̂
  (+ the unknown slip terms), because h(ζ) also cancels the error's turn with the
  body frame. h(ζ) is singular where the target is on the axle line (ζ1 = 0), and
  near it the command grows as 1/ζ1 (`wmrjax.sim.divergence.Reason.SINGULAR`).
* `LookAheadLaw` (name "point"): h(ζ_d), ζ_d = (C, 0): the wheels steer the velocity
  of the look-ahead point P itself, the input-output linearization of a point ahead
  of the axle (A. De Luca,
  G. Oriolo and C. Samson, "Feedback control of a nonholonomic car-like
  robot", in *Robot Motion Planning and Control*, LNCIS 229, Springer 1998;
  B. Siciliano et al., *Robotics: Modelling, Planning and Control*, Springer
  2009, ch. 11). h(ζ_d) is invertible whenever C ≠ 0. Then
  ė = ω (e2, -e1) - Λe - χ̂ (+ the slip terms, bounded by the slips alone), ω
  the robot's actual yaw rate: the extra term is a rotation of e, so eᵀė, and
  with it the Lyapunov argument of the paper for ‖e‖, is unchanged. The two
  laws agree where e = 0.
"""

import abc
import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax._infra.fusion import materialize
from wmrjax._infra.named import Named
from wmrjax.control.gains import Gains
from wmrjax.control.layers import Layers, SmoothLayers
from wmrjax.model.kinematics import heading, pose_rate
from wmrjax.model.robot import RobotParams, mass_entries
from wmrjax.model.signals import TargetState

ZETA1_GUARD = 1e-3  # m: |ζ1| floor inside h⁻¹, so a singular h gives large, finite commands


class KinematicLaw(Named, option="kinematic_law"):
    """Base of the outer laws: where h of (14) is taken; subclass it as a
    `@dataclass(frozen=True)`. `KinematicLaw.of(name)` makes a named one ("paper", "point").

    Attributes:
        singular: (class attribute) whether h is singular where the target is on the
            axle line (ζ1 = 0), so that the rollout's limit and barrier on ζ1 apply.
    """

    singular: ClassVar[bool]

    @abc.abstractmethod
    def decoupling_point(self, zeta: Array, model: RobotParams) -> Array:
        """The ζ (2,) m at which `solve_h` takes h, for the target at ζ (2,) m."""

    @abc.abstractmethod
    def braked_part(self, feedback: Array) -> Array:
        """The components of the feedback Λe (2,) m/s that a braking bound limits."""


@dataclasses.dataclass(frozen=True)
class TargetLaw(KinematicLaw, name="paper"):
    """h at ζ, the target seen from the robot: the printed (15); singular on the axle line."""

    singular = True

    def decoupling_point(self, zeta: Array, model: RobotParams) -> Array:
        """ζ itself."""
        return zeta

    def braked_part(self, feedback: Array) -> Array:
        """All of it, (2,): h(ζ) also turns lateral feedback into forward speed (the ζ2/b
        term of `solve_h`), so the whole vector is a closing speed."""
        return feedback


@dataclasses.dataclass(frozen=True)
class LookAheadLaw(KinematicLaw, name="point"):
    """h at ζ_d = (C, 0): steers the velocity of the look-ahead point P; never singular."""

    singular = False

    def decoupling_point(self, zeta: Array, model: RobotParams) -> Array:
        """ζ_d = (C, 0)."""
        return jnp.stack([model.c, jnp.zeros_like(model.c)])

    def braked_part(self, feedback: Array) -> Array:
        """The forward component alone, (1,): the forward speed is set by the forward
        feedback alone and the yaw rate by the lateral one alone, so the lateral feedback
        asks for a yaw rate, which braking does not limit."""
        return feedback[:1]


def _rotate_into_body(heading: tuple[Array, Array], vec: Array) -> Array:
    """R(θ) vec, R = [[cos, sin], [-sin, cos]] (world → body); heading = (cos θ, sin θ)."""
    cos, sin = heading
    return jnp.stack([cos * vec[0] + sin * vec[1], -sin * vec[0] + cos * vec[1]])


def target_in_body(
    target: TargetState, pose: Array, heading: tuple[Array, Array]
) -> tuple[Array, Array]:
    """(ζ, R ṗ_D): target position (2,) m and velocity (2,) m/s in the body frame (13).

    heading: (cos θ, sin θ) of the pose (`wmrjax.model.kinematics.heading`).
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


def braking_speed(model: RobotParams) -> Array:
    """sqrt(2 a C), m/s: the closing speed that the model robot cancels within its
    look-ahead distance C at its full deceleration a = r·L/(m11 + m12) (both wheels at
    model.torque_limit L, nothing else acting); +inf without a limit.

    A heuristic scale for `bounded_feedback`: it ignores τ_d, the Coriolis terms,
    the model's error and that turning brakes through another inertia.
    """
    m11, m12 = mass_entries(model)
    finite = jnp.isfinite(model.torque_limit)
    limit = jnp.where(finite, model.torque_limit, 1.0)  # no inf·0 in the gradient
    return jnp.where(finite, jnp.sqrt(2 * model.c * model.r * limit / (m11 + m12)), jnp.inf)


def bounded_feedback(feedback: Array, speed_limit: Array) -> Array:
    """feedback / sqrt(1 + ‖feedback‖²/u²): slope 1 at 0, direction kept, ‖·‖ < u (m/s).

    A smooth vector saturation in the spirit of saturated tracking laws (Z.-P.
    Jiang, E. Lefeber and H. Nijmeijer, "Saturated stabilization and tracking of
    a nonholonomic mobile robot", Systems & Control Letters 42, 2001, which
    saturate v and ω separately); u = +inf returns feedback exactly. It is 5 %
    short of feedback at ‖feedback‖ = u/3.
    """
    inverse = 1 / speed_limit  # 0 at u = +inf, with a finite derivative there
    return feedback / jnp.sqrt(1 + jnp.sum(feedback**2) * inverse**2)


def bounded_closing_speed(
    feedback: Array, speed_limit: Array, kinematic_law: KinematicLaw
) -> Array:
    """The feedback (2,) m/s with its `KinematicLaw.braked_part` bounded to speed_limit
    (`bounded_feedback`)."""
    braked = bounded_feedback(kinematic_law.braked_part(feedback), speed_limit)
    if braked.shape == feedback.shape:
        return braked
    return jnp.concatenate([braked, feedback[braked.shape[0] :]])


def adaptation_weight(feedback: Array, speed_limit: Array) -> Array:
    """1 while ‖feedback‖ ≤ u/2, 0 from u on, a C¹ cubic in ‖feedback‖²/u² between:
    how much of dΓ̂/dt a bounded command lets through (1 everywhere at u = +inf)."""
    ratio_sq = jnp.sum(feedback**2) * (1 / speed_limit) ** 2
    x = jnp.clip((ratio_sq - 0.25) / 0.75, 0.0, 1.0)
    return 1.0 - x**2 * (3.0 - 2.0 * x)


def velocity_command(
    target: TargetState,
    pose: Array,
    gamma_hat: Array,
    gains: Gains,
    model: RobotParams,
    layers: Layers = SmoothLayers(),
    speed_limit: Array | None = None,
    kinematic_law: KinematicLaw = TargetLaw(),
    pose_heading: tuple[Array, Array] | None = None,
):
    """v_c of (15) with the robust term χ̂ of (29): returns (v_c (2,) rad/s, e (2,) m).

    layers: the boundary-layer variant of χ̂ (`wmrjax.control.layers.Layers`);
    speed_limit: m/s, if given the feedback Λe is bounded to it (`bounded_feedback`;
    its `KinematicLaw.braked_part` only, `bounded_closing_speed`);
    kinematic_law: where h is taken (`KinematicLaw`);
    pose_heading: (cos θ, sin θ) of the pose, if already computed; then θ = pose[2]
    is not read, and derivatives in θ flow through pose_heading only.
    """
    if pose_heading is None:
        pose_heading = heading(pose[2], gains.kappa)
    zeta, target_vel = target_in_body(target, pose, pose_heading)
    e = tracking_error(zeta, model)
    zeta, target_vel, e = materialize((zeta, target_vel, e), gains.kappa)
    chi_hat = gamma_hat * layers.direction(e, gains.varsigma)
    feedback = -gains.lam * e
    if speed_limit is not None:  # odd: the bound of -Λe is -(Λe's)
        feedback = bounded_closing_speed(feedback, speed_limit, kinematic_law)
    rhs = materialize(feedback - target_vel - chi_hat, gains.kappa)
    return solve_h(kinematic_law.decoupling_point(zeta, model), rhs, model), e


def velocity_command_and_rate(
    target: TargetState,
    pose: Array,
    wheel_speed: Array,
    gamma_hat: Array,
    gamma_rate: Array,
    gains: Gains,
    model: RobotParams,
    pose_heading: tuple[Array, Array],
    layers: Layers = SmoothLayers(),
    speed_limit: Array | None = None,
    kinematic_law: KinematicLaw = TargetLaw(),
) -> tuple[Array, Array, Array]:
    """(v_c, v̇_c, e): the command, its exact time derivative (rad/s²) and the error.

    model: the controller's robot model (its geometry enters h and the kinematics);
    pose_heading: (cos θ, sin θ) of the pose; layers, speed_limit, kinematic_law:
    as in `velocity_command`.
    """
    pose_dot = pose_rate(wheel_speed, jnp.zeros_like(pose), model, pose_heading)
    cos, sin = pose_heading
    heading_dot = (-sin * pose_dot[2], cos * pose_dot[2])  # d/dt (cos θ, sin θ), no new cos, sin

    def command(pose_, heading_, gamma_, pos_, vel_):
        target_ = TargetState(pos_, vel_, target.acc)
        return velocity_command(
            target_, pose_, gamma_, gains, model, layers, speed_limit, kinematic_law, heading_
        )

    (v_c, e), (v_c_dot, _) = jax.jvp(
        command,
        (pose, pose_heading, gamma_hat, target.pos, target.vel),
        (pose_dot, heading_dot, gamma_rate, target.vel, target.acc),
    )
    return v_c, v_c_dot, e
