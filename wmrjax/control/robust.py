"""The paper's robust controller: (15) + (29) outside, (19) + (36) inside (`Robust`).

Its behaviours are objects in its fields: the boundary layers (`wmrjax.control.layers`),
the adaptation law under torque limits (`wmrjax.control.adaptation`) and the kinematic
law (`wmrjax.control.kinematic_law`). Each field also takes the name of a built-in one,
`Robust(layers="paper")`, which becomes the object.
"""

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.fusion import materialize
from wmrjax.control.adaptation import Adaptation, DeadZoneAdaptation
from wmrjax.control.gains import Gains
from wmrjax.control.kinematic_law import (
    adaptation_weight,
    target_in_body,
    tracking_error,
    velocity_command_and_rate,
)
from wmrjax.control.layers import Layers, SmoothLayers
from wmrjax.control.paper_controller import PaperController
from wmrjax.control.protocol import ControlOutput
from wmrjax.model.kinematics import heading
from wmrjax.model.robot import RobotParams, coriolis_force, mass_apply
from wmrjax.model.signals import TargetState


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
        layers: the boundary-layer variant, a `wmrjax.control.layers.Layers`:
            `SmoothLayers()` ("smooth", the formula above) or `PiecewiseLayers()` ("paper":
            s/‖s‖ outside, s/κ inside; likewise for e, ς).
        adaptation: the adaptation law, a `wmrjax.control.adaptation.Adaptation`:
            `DeadZoneAdaptation()` ("paper", the laws above), `ConditionalAdaptation()`
            ("conditional": the torque scaled into model.torque_limit and both laws frozen
            while it is) or `BoundedAdaptation()` ("bounded": conditional, and Λe bounded
            to `braking_speed(model)` with dΓ̂/dt faded out as the bound binds).
        kinematic_law: where the outer law takes h (`PaperController`).

    A name given to a field becomes its object, so `Robust(layers="paper")` equals
    `Robust(layers=PiecewiseLayers())`.
    """

    layers: Layers = SmoothLayers()
    adaptation: Adaptation = DeadZoneAdaptation()

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "layers", Layers.of(self.layers))
        object.__setattr__(self, "adaptation", Adaptation.of(self.adaptation))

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
        gains, layers = params, self.layers
        speed_limit = self.adaptation.speed_limit(model)
        pose_heading = heading(pose[2], gains.kappa)
        zeta, _ = target_in_body(target, pose, pose_heading)
        error = tracking_error(zeta, model)
        gamma_rate = gains.h * layers.rate(error, gains.varsigma)
        if speed_limit is not None:  # known before v̇_c, which then sees the weighted rate
            braked = self.kinematic_law.braked_part(gains.lam * error)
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
        torque, gamma_rate, y_rate = self.adaptation.limit(torque, gamma_rate, y_rate, model)
        return ControlOutput(torque, AdaptiveGains(gamma_rate, y_rate), e, s)

    def inner_gain(self, params: Gains, state: AdaptiveGains, model: RobotParams) -> Array:
        """G at s = 0 (`Controller.inner_gain`), (2, 2) N·m·s/rad: diag(K) + (Ŷ/κ)·I.

        Both layer variants give Ŷ/κ there; the gain of the outer law through v̇_c
        and the torque limit are left out (`wmrjax.sim.stiffness`).
        """
        del model  # the robust torque law's gain on s does not involve M̂
        return jnp.diag(params.k) + state.y_hat / params.kappa * jnp.eye(2, dtype=params.k.dtype)
