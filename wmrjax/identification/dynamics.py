"""The combinations of the robot's parameters that the plant's dynamics depend on.

With the geometry (a, b, c, r) known, (12) depends on m_G (through B(v)'s coefficient
m_G a r²/2b), I_G + 2 I_D and m_W r² + I_W (through M's entries): a log tells these
apart, not the parameters one by one.
"""

import jax.numpy as jnp
from jax import Array

from wmrjax.model.robot import RobotParams, coriolis_coefficient, mass_entries

DYNAMICS = ("m11", "m12", "coriolis")


def dynamics_of(robot: RobotParams) -> Array:
    """(m11, m12, m_G a r²/2b) in kg·m²: M's entries and B(v)'s coefficient of (12)."""
    m11, m12 = mass_entries(robot)
    return jnp.stack([m11, m12, coriolis_coefficient(robot)])
