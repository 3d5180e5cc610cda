"""The paper's robust controller: (15) + (29) outside, (19) + (36) inside."""

from jax import Array

from wmrjax.control import AdaptiveGains, ControlOutput
from wmrjax.fusion import materialize
from wmrjax.gains import Gains
from wmrjax.kinematic_law import (
    target_in_body,
    tracking_error,
    velocity_command_and_rate,
)
from wmrjax.layers import LAYERS, Layers
from wmrjax.plant import heading
from wmrjax.robot import RobotParams, coriolis_force, mass_apply
from wmrjax.signals import TargetState


def control(
    target: TargetState,
    pose: Array,
    wheel_speed: Array,
    adaptive: AdaptiveGains,
    gains: Gains,
    model: RobotParams,
    layers: Layers = LAYERS["smooth"],
) -> ControlOutput:
    """τ = -K s + M̂ v̇_c + B̂(v) v_c - Ŷ s/sqrt(‖s‖² + κ²), with adaptive Γ̂, Ŷ.

    dΓ̂/dt = H‖e‖ and dŶ/dt = Ψ‖s‖ outside the layers, frozen inside them.
    layers: the boundary-layer variant (`wmrjax.layers.LAYERS`): "smooth" (the
    formula above) or "paper" (s/‖s‖ outside, s/κ inside; likewise for e, ς).
    """
    pose_heading = heading(pose[2], gains.kappa)
    zeta, _ = target_in_body(target, pose, pose_heading)
    gamma_rate = gains.h * layers.rate(tracking_error(zeta, model), gains.varsigma)
    v_c, v_c_dot, e = velocity_command_and_rate(
        target,
        pose,
        wheel_speed,
        adaptive.gamma_hat,
        gamma_rate,
        gains,
        model,
        pose_heading,
        layers,
    )
    v_c, v_c_dot, e = materialize((v_c, v_c_dot, e), gains.kappa)
    s = wheel_speed - v_c
    d_hat = adaptive.y_hat * layers.direction(s, gains.kappa)
    torque = (
        -gains.k * s + mass_apply(model, v_c_dot) + coriolis_force(model, wheel_speed, v_c) - d_hat
    )
    y_rate = gains.psi * layers.rate(s, gains.kappa)
    return ControlOutput(torque, AdaptiveGains(gamma_rate, y_rate), e, s)
