"""The controller protocol: what a controller is to the rollout and the tuner.

A controller is an instance of a subclass of `Controller`, written as a frozen
dataclass: its fields are its static options (hashable, so that `jax.jit` keys
its compiled rollouts on their values), and it holds no numbers that are tuned.
Those are its parameters, a separate pytree described by its `space()`. It sees
only the known target motion (`wmrjax.model.signals.TargetState`), measured quantities
(pose, wheel speeds, its own state) and its robot model (the scenario's
`estimate`); never the slips, the disturbance or the true robot. Its state
evolves as d(state)/dt = `ControlOutput.state_rate`, integrated by the rollout
together with the plant. docs/extending.md has a worked example.
"""

import abc
from typing import Any, NamedTuple

from jax import Array

from wmrjax.model.robot import RobotParams
from wmrjax.model.signals import TargetState
from wmrjax.params.space import ParamSpace


class ControlOutput(NamedTuple):
    """One evaluation of a controller.

    Attributes:
        torque: (2,) N·m, (τ_R, τ_L), the command (saturated by the plant's motors).
        state_rate: d/dt of the controller's state, the same pytree as the state.
        error: (2,) m, the tracking error the controller reports: e = ζ - (C, 0)
            (recorded, and the integrand of the tracking costs).
        s: (2,) rad/s, v - v_c, the wheel speeds less their command (recorded).
    """

    torque: Array
    state_rate: Any
    error: Array
    s: Array


class Controller(abc.ABC):
    """Base class of controllers; subclass it as a `@dataclass(frozen=True)`.

    Override `space`, `__call__`, and, where they apply, `init_state`,
    `inner_gain` and `singular`.
    """

    @abc.abstractmethod
    def space(self) -> ParamSpace:
        """Its parameters: the default pytree, each leaf's domain, bounds and transform."""

    def default_params(self):
        """The default parameters (`space().default`)."""
        return self.space().default

    def check_params(self, params) -> None:
        """Raise ValueError naming the field if params cannot be this controller's."""
        self.space().check(params)

    def init_state(self, params, model: RobotParams) -> Any:
        """The state at t = 0: any pytree of arrays of the model's dtype (default: none, ())."""
        del params, model
        return ()

    @abc.abstractmethod
    def __call__(
        self,
        target: TargetState,
        pose: Array,
        wheel_speed: Array,
        state: Any,
        params: Any,
        model: RobotParams,
    ) -> ControlOutput:
        """The torque, state rate and reported e, s at one instant.

        target: the target's motion; pose: (3,) (x_M m, y_M m, θ rad); wheel_speed:
        (2,) rad/s; state: as `init_state`; model: the controller's robot model.
        """

    def inner_gain(self, params, state, model: RobotParams) -> Array | None:
        """G, (2, 2) N·m·s/rad, the torque's gain on s near s = 0: τ ≈ τ₀ − G s, so
        G = −∂τ/∂s and a stabilising damping gain is positive (τ = −kd·s has G = kd·I).

        For the RK4 stiffness check (`wmrjax.sim.stiffness`); None (the default): no
        check, `Costs.stiffness` is 0.
        """
        del params, state, model
        return None

    @property
    def singular(self) -> bool:
        """Whether the law is singular where the target is on the axle line (ζ1 = 0):
        then `DivergenceLimits.zeta1_min` applies and the cost has a barrier on |ζ1|."""
        return False
