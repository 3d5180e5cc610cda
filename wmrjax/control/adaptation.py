"""How the robust controller's gains Γ̂, Ŷ adapt under torque limits, as objects.

An adaptation law is an `Adaptation` object, the field `Robust.adaptation` (measured
in docs/model.md, "Under torque limits"). All of them integrate the dead-zone rates of
the boundary layers (`wmrjax.control.layers`); they differ in what they do about the
motors' limit. Three are built in:

* `DeadZoneAdaptation` (name "paper"): the paper's laws, dΓ̂/dt = H‖e‖ and
  dŶ/dt = Ψ‖s‖ outside the layers, whatever the motors can do, so that on a
  saturated robot Γ̂ and Ŷ wind up.
* `ConditionalAdaptation` (name "conditional"): the controller respects its own
  model of its motors (`model.torque_limit`, ±L per wheel) in two ways:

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
* `BoundedAdaptation` (name "bounded"): "conditional", and a limit on the outer loop's
  command, which the torque side cannot provide: it bounds Λe smoothly, direction
  kept, to the braking speed u = sqrt(2aC) of the model
  (`wmrjax.control.kinematic_law.braking_speed`, a heuristic scale; `bounded_feedback`),
  and weights dΓ̂/dt by `adaptation_weight`, 1 while ‖Λe‖ ≤ u/2 and 0 from u on, a C¹
  blend. Decided from e alone, the weight is known before v̇_c, which sees the
  weighted rate. With a finite limit it changes the law even without saturation;
  without a limit it is exactly "paper". The bound and the weight see the
  `KinematicLaw.braked_part` of Λe only: for `LookAheadLaw` ("point") its forward
  component, since there the lateral feedback asks for a yaw rate, not a closing speed.
"""

import abc
import dataclasses

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.named import Named
from wmrjax.control.kinematic_law import braking_speed
from wmrjax.control.saturation import scale_into_limit
from wmrjax.model.robot import RobotParams


class Adaptation(Named, option="adaptation"):
    """Base of the adaptation laws of `Robust`; subclass it as a `@dataclass(frozen=True)`.
    `Adaptation.of(name)` makes a named one ("paper", "conditional", "bounded")."""

    @abc.abstractmethod
    def speed_limit(self, model: RobotParams) -> Array | None:
        """The bound u (m/s) on the outer loop's feedback Λe (`bounded_feedback`), which
        also fades dΓ̂/dt out (`adaptation_weight`); None for no bound."""

    @abc.abstractmethod
    def limit(
        self, torque: Array, gamma_rate: Array, y_rate: Array, model: RobotParams
    ) -> tuple[Array, Array, Array]:
        """(τ (2,) N·m, dΓ̂/dt m/s², dŶ/dt N·m/s) as the controller commands them, from the
        law's torque and the gains' dead-zone rates; model: the controller's robot model."""


@dataclasses.dataclass(frozen=True)
class DeadZoneAdaptation(Adaptation, name="paper"):
    """The paper's laws: the dead-zone rates, the torque as the law computes it."""

    def speed_limit(self, model: RobotParams) -> None:
        """No bound."""
        return None

    def limit(self, torque, gamma_rate, y_rate, model):
        """Everything unchanged."""
        return torque, gamma_rate, y_rate


@dataclasses.dataclass(frozen=True)
class ConditionalAdaptation(Adaptation, name="conditional"):
    """Conditional integration: the torque scaled into model.torque_limit
    (`scale_into_limit`), both gains frozen while it is."""

    def speed_limit(self, model: RobotParams) -> None:
        """No bound."""
        return None

    def limit(self, torque, gamma_rate, y_rate, model):
        """The torque scaled into ±model.torque_limit, both rates 0 where it was scaled."""
        torque, frozen = scale_into_limit(torque, model.torque_limit)
        gamma_rate, y_rate = (jnp.where(frozen, 0.0, rate) for rate in (gamma_rate, y_rate))
        return torque, gamma_rate, y_rate


@dataclasses.dataclass(frozen=True)
class BoundedAdaptation(ConditionalAdaptation, name="bounded"):
    """`ConditionalAdaptation`, and Λe bounded to the braking speed with dΓ̂/dt faded out
    as the bound binds."""

    def speed_limit(self, model: RobotParams) -> Array:
        """`braking_speed(model)`."""
        return braking_speed(model)
