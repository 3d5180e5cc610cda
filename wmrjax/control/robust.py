"""The paper's robust controller: (15) + (29) outside, (19) + (36) inside (`Robust`).

Adaptation under torque limits (`ADAPTATIONS`; measured in docs/model.md, "Under
torque limits"). The paper's laws integrate ‖e‖ and ‖s‖ whatever the motors can do, so
on a saturated robot Γ̂ and Ŷ wind up. "conditional" makes the controller respect
its own model of its motors (`model.torque_limit`, ±L per wheel) in two ways:

* conditional integration, the classic anti-windup for integrators (K. J.
  Åström and L. Rundqwist, "Integrator windup and how to avoid it", American
  Control Conference 1989), applied to the adaptive laws: both gains are
  frozen while the law's torque exceeds L on either wheel; the input-side
  counterpart of the dead-zone modification (P. A. Ioannou and J. Sun, Robust
  Adaptive Control, Prentice Hall 1996, ch. 8);
* direction-preserving scaling: such a torque is scaled by L/max|τ| as a
  whole instead of being clipped per wheel, so that the split between forward
  and turning torque, which the law chose, survives the limit.

Neither changes anything while no wheel saturates, so the paper's Lyapunov
argument holds between saturations. The command derivative v̇_c keeps the
unfrozen dΓ̂/dt (deciding saturation needs the torque, which needs v̇_c).

"bounded" adds a limit on the outer loop's command, which the torque side cannot
provide: it bounds Λe smoothly, direction kept, to the braking speed
u = sqrt(2aC) of the model (`braking_speed`, a heuristic scale;
`bounded_feedback`), and weights dΓ̂/dt by `adaptation_weight`, 1 while
‖Λe‖ ≤ u/2 and 0 from u on, a C¹ blend. Decided from e alone, the weight is known
before v̇_c, which sees the weighted rate. With a finite limit it changes the law
even without saturation; without a limit it is exactly "paper". With
`kinematic_law="point"` the bound and the weight see the forward component of Λe
only (`braked_part`): there the lateral feedback asks for a yaw rate, not a
closing speed.
"""

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.fusion import materialize
from wmrjax._infra.validation import check_option
from wmrjax.control.gains import Gains
from wmrjax.control.kinematic_law import (
    adaptation_weight,
    braked_part,
    braking_speed,
    target_in_body,
    tracking_error,
    velocity_command_and_rate,
)
from wmrjax.control.layers import LAYERS
from wmrjax.control.paper_controller import PaperController
from wmrjax.control.protocol import ControlOutput
from wmrjax.control.saturation import scale_into_limit
from wmrjax.model.kinematics import heading
from wmrjax.model.robot import RobotParams, coriolis_force, mass_apply
from wmrjax.model.signals import TargetState

ADAPTATIONS = ("paper", "conditional", "bounded")  # the adaptive laws; see the module docstring


class AdaptiveGains(NamedTuple):
    """The robust controller's state: its online gains.

    Attributes:
        gamma_hat: () Γ̂, m/s: kinematic robust gain (bound on the slip term χ).
        y_hat: () Ŷ, N·m: dynamic robust gain (bound on the lumped uncertainty d).
    """

    gamma_hat: Array
    y_hat: Array

    @classmethod
    def zeros(cls, dtype=None) -> "AdaptiveGains":
        """Both gains at 0: the paper's start."""
        dtype = dtype or jnp.result_type(float)
        return cls(jnp.zeros((), dtype), jnp.zeros((), dtype))


@dataclasses.dataclass(frozen=True, kw_only=True)
class Robust(PaperController):
    """The paper's robust controller; its parameters are `wmrjax.Gains`, its state `AdaptiveGains`.

    τ = -K s + M̂ v̇_c + B̂(v) v_c - Ŷ s/sqrt(‖s‖² + κ²), with adaptive Γ̂, Ŷ:
    dΓ̂/dt = H‖e‖ and dŶ/dt = Ψ‖s‖ outside the layers, frozen inside them.

    Attributes:
        layers: the boundary-layer variant (`wmrjax.control.layers.LAYERS`): "smooth" (the
            formula above) or "paper" (s/‖s‖ outside, s/κ inside; likewise for e, ς).
        adaptation: "paper" (the laws above), "conditional" (the torque scaled
            into model.torque_limit and both laws frozen while it is) or "bounded"
            (conditional, and Λe bounded to `braking_speed(model)` with dΓ̂/dt faded
            out as the bound binds); see the module docstring.
        kinematic_law: where the outer law takes h (`PaperController`).
    """

    layers: str = "smooth"
    adaptation: str = "paper"

    def __post_init__(self):
        super().__post_init__()
        check_option("layers", self.layers, LAYERS)
        check_option("adaptation", self.adaptation, ADAPTATIONS)

    def init_state(self, params: Gains, model: RobotParams) -> AdaptiveGains:
        """Γ̂ = Ŷ = 0: the paper's start."""
        return AdaptiveGains.zeros(jnp.result_type(model.r))

    def __call__(
        self,
        target: TargetState,
        pose: Array,
        wheel_speed: Array,
        state: AdaptiveGains,
        params: Gains,
        model: RobotParams,
    ) -> ControlOutput:
        """The torque law (19) + (36) on the outer law (15) + (29); see the class docstring."""
        gains, layers = params, LAYERS[self.layers]
        speed_limit = braking_speed(model) if self.adaptation == "bounded" else None
        pose_heading = heading(pose[2], gains.kappa)
        zeta, _ = target_in_body(target, pose, pose_heading)
        error = tracking_error(zeta, model)
        gamma_rate = gains.h * layers.rate(error, gains.varsigma)
        if speed_limit is not None:  # known before v̇_c, which then sees the weighted rate
            braked = braked_part(gains.lam * error, self.kinematic_law)
            gamma_rate = gamma_rate * adaptation_weight(braked, speed_limit)
        v_c, v_c_dot, e = velocity_command_and_rate(
            target,
            pose,
            wheel_speed,
            state.gamma_hat,
            gamma_rate,
            gains,
            model,
            pose_heading,
            layers,
            speed_limit,
            self.kinematic_law,
        )
        v_c, v_c_dot, e = materialize((v_c, v_c_dot, e), gains.kappa)
        s = wheel_speed - v_c
        d_hat = state.y_hat * layers.direction(s, gains.kappa)
        torque = (
            -gains.k * s
            + mass_apply(model, v_c_dot)
            + coriolis_force(model, wheel_speed, v_c)
            - d_hat
        )
        y_rate = gains.psi * layers.rate(s, gains.kappa)
        if self.adaptation != "paper":
            torque, frozen = scale_into_limit(torque, model.torque_limit)
            gamma_rate, y_rate = (jnp.where(frozen, 0.0, rate) for rate in (gamma_rate, y_rate))
        return ControlOutput(torque, AdaptiveGains(gamma_rate, y_rate), e, s)

    def inner_gain(self, params: Gains, state: AdaptiveGains, model: RobotParams) -> Array:
        """G at s = 0 (`Controller.inner_gain`), (2, 2) N·m·s/rad: diag(K) + (Ŷ/κ)·I.

        Both layer variants give Ŷ/κ there; the gain of the outer law through v̇_c
        and the torque limit are left out (`wmrjax.sim.stiffness`).
        """
        del model  # the robust torque law's gain on s does not involve M̂
        return jnp.diag(params.k) + state.y_hat / params.kappa * jnp.eye(2, dtype=params.k.dtype)
