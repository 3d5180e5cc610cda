"""The paper's robust controller: (15) + (29) outside, (19) + (36) inside."""

from jax import Array

from wmrjax.control import AdaptiveGains, ControlOutput
from wmrjax.gains import Gains
from wmrjax.kinematic_law import (
    target_in_body,
    tracking_error,
    velocity_command_and_rate,
)
from wmrjax.layers import dead_zone_rate, layer_direction
from wmrjax.robot import coriolis_force, mass_matrix
from wmrjax.scenario import Scenario


def control(
    t: Array,
    pose: Array,
    wheel_speed: Array,
    adaptive: AdaptiveGains,
    gains: Gains,
    scenario: Scenario,
) -> ControlOutput:
    """τ = -K s + M̂ v̇_c + B̂(v) v_c - Ŷ s/sqrt(‖s‖² + κ²), with adaptive Γ̂, Ŷ.

    dΓ̂/dt = H‖e‖ and dŶ/dt = Ψ‖s‖ outside the layers, frozen inside them
    (see `wmrjax.layers` for the smooth switch).
    """
    est = scenario.estimate
    zeta, _ = target_in_body(t, pose, scenario)
    gamma_rate = gains.h * dead_zone_rate(tracking_error(zeta, est), gains.varsigma)
    v_c, v_c_dot, e = velocity_command_and_rate(
        t, pose, wheel_speed, adaptive.gamma_hat, gamma_rate, gains, scenario
    )
    s = wheel_speed - v_c
    d_hat = adaptive.y_hat * layer_direction(s, gains.kappa)
    torque = (
        -gains.k * s + mass_matrix(est) @ v_c_dot + coriolis_force(est, wheel_speed, v_c) - d_hat
    )
    y_rate = gains.psi * dead_zone_rate(s, gains.kappa)
    return ControlOutput(torque, AdaptiveGains(gamma_rate, y_rate), e, s)
