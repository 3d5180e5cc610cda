"""The paper's robust controller: (15) + (29) outside, (19) + (36) inside.

Adaptation under torque limits (`ADAPTATIONS`): the paper's laws integrate
‖e‖ and ‖s‖ whatever the motors can do, so on a saturated robot Γ̂ and Ŷ wind
up (Ŷ → 10⁶ on the paper scenario at ±50 N·m) and the robot loses the target.
"conditional" makes the controller respect its own model of its motors
(`model.torque_limit`, ±L per wheel) in two ways:

* conditional integration, the classic anti-windup for integrators (K. J.
  Åström and L. Rundqwist, "Integrator windup and how to avoid it", American
  Control Conference 1989), applied to the adaptive laws, which integrate ‖e‖
  and ‖s‖: both gains are frozen while the law's torque exceeds L on either
  wheel. It is the input-side counterpart of the dead-zone modification of
  adaptive laws (P. A. Ioannou and J. Sun, Robust Adaptive Control, Prentice
  Hall 1996, ch. 8), which freezes adaptation while the error cannot be trusted;
* direction-preserving scaling: such a torque is scaled by L/max|τ| as a
  whole instead of being clipped per wheel, so that the split between
  forward and turning torque, which the law chose, survives the limit (a
  per-wheel clip of a large forward command leaves no torque to steer).

Neither changes anything while no wheel saturates, so the paper's Lyapunov
argument holds between saturations, and Γ̂, Ŷ grow only while the motors can
do what the law asks. The command derivative v̇_c keeps the unfrozen
dΓ̂/dt (deciding saturation needs the torque, which needs v̇_c): the difference
enters only while the torque is scaled.
"""

import jax.numpy as jnp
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
from wmrjax.saturation import scale_into_limit
from wmrjax.signals import TargetState

ADAPTATIONS = ("paper", "conditional")  # the adaptive laws; see the module docstring


def control(
    target: TargetState,
    pose: Array,
    wheel_speed: Array,
    adaptive: AdaptiveGains,
    gains: Gains,
    model: RobotParams,
    layers: Layers = LAYERS["smooth"],
    adaptation: str = "paper",
) -> ControlOutput:
    """τ = -K s + M̂ v̇_c + B̂(v) v_c - Ŷ s/sqrt(‖s‖² + κ²), with adaptive Γ̂, Ŷ.

    dΓ̂/dt = H‖e‖ and dŶ/dt = Ψ‖s‖ outside the layers, frozen inside them.
    layers: the boundary-layer variant (`wmrjax.layers.LAYERS`): "smooth" (the
    formula above) or "paper" (s/‖s‖ outside, s/κ inside; likewise for e, ς).
    adaptation: "paper" (the laws above) or "conditional" (the torque scaled
    into model.torque_limit and both laws frozen while it is; see the module
    docstring).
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
    if adaptation not in ADAPTATIONS:
        raise ValueError(f"adaptation must be one of {list(ADAPTATIONS)}, got {adaptation!r}")
    if adaptation == "conditional":
        torque, frozen = scale_into_limit(torque, model.torque_limit)
        gamma_rate, y_rate = (jnp.where(frozen, 0.0, rate) for rate in (gamma_rate, y_rate))
    return ControlOutput(torque, AdaptiveGains(gamma_rate, y_rate), e, s)
