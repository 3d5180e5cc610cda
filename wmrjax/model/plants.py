"""Plants as objects: the printed dynamics and the Lagrangian one, and the vector field
of a scenario's true robot at one instant.

A plant is an instance of a subclass of `Plant` (a frozen dataclass, hashable for
`jax.jit`), called as plant(signals, pose, wheel_speed, torque, robot) ->
(pose_dot (3,), wheel_accel (2,) rad/s²) for the true robot `robot` under the
slips and disturbance of `signals` (one instant), torque (2,) N·m as applied.
"""

import abc
import dataclasses

from jax import Array

from wmrjax._infra.named import Named
from wmrjax.model import lagrangian, paper_plant
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario
from wmrjax.model.signals import Signals, signals_at


class Plant(Named, option="plant"):
    """Base class of plants; subclass it as a `@dataclass(frozen=True)`.
    `Plant.of(name)` makes a named one ("paper", "lagrangian")."""

    @abc.abstractmethod
    def __call__(
        self, signals: Signals, pose: Array, wheel_speed: Array, torque: Array, robot: RobotParams
    ) -> tuple[Array, Array]:
        """(pose_dot (3,), wheel_accel (2,) rad/s²); see the module docstring."""


@dataclasses.dataclass(frozen=True)
class PaperPlant(Plant, name="paper"):
    """The paper's kinematics (5) and dynamics (12) (`wmrjax.model.paper_plant.plant_rates`)."""

    def __call__(self, signals, pose, wheel_speed, torque, robot):
        return paper_plant.plant_rates(signals, pose, wheel_speed, torque, robot)


@dataclasses.dataclass(frozen=True)
class LagrangianPlant(Plant, name="lagrangian"):
    """Dynamics derived from the kinetic energy (`wmrjax.model.lagrangian.plant_rates`)."""

    def __call__(self, signals, pose, wheel_speed, torque, robot):
        return lagrangian.plant_rates(signals, pose, wheel_speed, torque, robot)


def plant_derivative(
    t: Array,
    pose: Array,
    wheel_speed: Array,
    torque: Array,
    scenario: Scenario,
    plant: Plant | str = PaperPlant(),
) -> tuple[Array, Array]:
    """(pose_dot (3,), wheel_accel (2,)) of the true robot `scenario.robot` at time t (s).

    torque: (2,) N·m, applied as given (no saturation); plant: a `Plant`, or the name
    of one (`Plant.of`): "paper" (the printed (12)) or "lagrangian".
    """
    plant = Plant.of(plant)
    return plant(signals_at(scenario, t), pose, wheel_speed, torque, scenario.robot)
