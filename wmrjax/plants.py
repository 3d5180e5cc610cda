"""The plants by name, and the vector field of a scenario's true robot at one instant."""

from jax import Array

from wmrjax import lagrangian
from wmrjax.plant import plant_rates
from wmrjax.scenario import Scenario
from wmrjax.signals import signals_at

# name -> plant_rates(signals, pose, wheel_speed, torque, robot) -> (pose_dot, wheel_accel)
PLANTS = {"paper": plant_rates, "lagrangian": lagrangian.plant_rates}


def plant_derivative(
    t: Array,
    pose: Array,
    wheel_speed: Array,
    torque: Array,
    scenario: Scenario,
    plant: str = "paper",
) -> tuple[Array, Array]:
    """(pose_dot (3,), wheel_accel (2,)) of the true robot `scenario.robot` at time t (s).

    torque: (2,) N·m, applied as given (no saturation); plant: "paper" (the
    printed (12), `wmrjax.plant`) or "lagrangian" (`wmrjax.lagrangian`).
    """
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {sorted(PLANTS)}, got {plant!r}")
    rates = PLANTS[plant]
    return rates(signals_at(scenario, t), pose, wheel_speed, torque, scenario.robot)
