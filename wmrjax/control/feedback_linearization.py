"""The feedback-linearization baseline (ref. [8] under the paper's Remark 5).

Outer law (15) without a robust term, v_c = h⁻¹(-Λe - R ṗ_D), and computed
torque with the nominal model, τ = M̂(v̇_c - K s) + B̂(v) v. No slip
measurements, so the same information as the robust controller.
"""

import dataclasses

import jax.numpy as jnp
from jax import Array

from wmrjax.control.gains import Gains
from wmrjax.control.kinematic_law import velocity_command_and_rate
from wmrjax.control.paper_controller import PaperController
from wmrjax.control.protocol import ControlOutput
from wmrjax.model.kinematics import heading
from wmrjax.model.robot import RobotParams, coriolis_force, mass_apply, mass_matrix
from wmrjax.model.signals import TargetState


@dataclasses.dataclass(frozen=True, kw_only=True)
class FeedbackLinearization(PaperController):
    """Computed torque on the robust controller's outer law without χ̂; no state.

    Its parameters are `wmrjax.Gains`, of which it uses Λ and K (K in 1/s here),
    so that it runs with the robust controller's gains, as the paper compares them.

    Attributes:
        kinematic_law: where the outer law takes h (`PaperController`).
    """

    def __call__(
        self,
        target: TargetState,
        pose: Array,
        wheel_speed: Array,
        state: tuple,
        params: Gains,
        model: RobotParams,
    ) -> ControlOutput:
        """τ = M̂(v̇_c - K s) + B̂(v) v on the outer law without χ̂."""
        zero = jnp.zeros_like(params.kappa)
        pose_heading = heading(pose[2], params.kappa)
        v_c, v_c_dot, e = velocity_command_and_rate(
            target,
            pose,
            wheel_speed,
            zero,
            zero,
            params,
            model,
            pose_heading,
            kinematic_law=self.kinematic_law,
        )
        s = wheel_speed - v_c
        torque = mass_apply(model, v_c_dot - params.k * s) + coriolis_force(
            model, wheel_speed, wheel_speed
        )
        return ControlOutput(torque, (), e, s)

    def inner_gain(self, params: Gains, state: tuple, model: RobotParams) -> Array:
        """G at s = 0 (`Controller.inner_gain`), (2, 2) N·m·s/rad: M̂ diag(K)."""
        del state  # FL has no state
        return mass_matrix(model) * params.k[None, :]
