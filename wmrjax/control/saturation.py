"""Motor torque limits: how a commanded torque becomes the torque a wheel gets.

Each wheel's torque is limited to ±L (`RobotParams.torque_limit`, N·m; +inf:
no limit). A saturation is an instance of a subclass of `Saturation` (a frozen
dataclass), called as saturation(torque, limit). Two models of the motor:

* "hard" (`HardSaturation`, the default): clip(τ, -L, L), what a current-limited drive does. Exact;
  its derivative is 1 inside the limit and 0 on a saturated wheel, so gradients
  stay finite but see nothing of the commanded torque while it is clipped.
* "smooth" (`SmoothSaturation`): τ - w·softplus((τ - L)/w) + w·softplus((-τ - L)/w)
  with w = SMOOTH_WIDTH·L: never beyond ±L (up to rounding, 1e-15·L), within
  w·e^(-(L - |τ|)/w) of τ inside the limit (2.3e-6·L at |τ| = L/2), and its
  derivative decays smoothly past the limit instead of dropping to 0, so a
  saturated stretch still passes a gradient. It rounds the corner: |τ| = L
  gives L - w·ln 2 (3.5 % short), so a controller that scales its command onto
  L (adaptation="conditional") gets 3.5 % less than it asks for whenever it
  saturates.

An infinite limit gives τ back exactly, with derivative 1, in both.
"""

import abc
import dataclasses
import math

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax._infra.named import Named

SMOOTH_WIDTH = 0.05  # width of the smooth corner, as a fraction of the limit


@jax.custom_jvp
def hard_saturation(torque: Array, limit: Array) -> Array:
    """clip(torque, -limit, limit), N·m, per wheel.

    Its derivative is the torque's where |τ| ≤ limit, the limit's (with the
    torque's sign) beyond: 1 at the limit itself, where a torque scaled onto it
    (`scale_into_limit`) lands, not jnp.clip's 0.5 at a tie.
    """
    return jnp.clip(torque, -limit, limit)


@hard_saturation.defjvp
def _hard_saturation_jvp(primals, tangents):
    torque, limit = primals
    d_torque, d_limit = tangents
    d_edge = jnp.where(torque > 0, d_limit, -d_limit)
    tangent = jnp.where(jnp.abs(torque) <= limit, d_torque, d_edge)
    return hard_saturation(torque, limit), tangent


def smooth_saturation(torque: Array, limit: Array, width: float = SMOOTH_WIDTH) -> Array:
    """A C∞ clip to ±limit (N·m) that equals torque far inside it; see the module docstring.

    width: of the corner, as a fraction of the limit.
    """
    finite = jnp.isfinite(limit)
    safe_limit = jnp.where(finite, limit, 1.0)  # no inf·0 in the untaken branch's gradient
    w = width * safe_limit
    clipped = (
        torque
        - w * jax.nn.softplus((torque - safe_limit) / w)
        + w * jax.nn.softplus((-torque - safe_limit) / w)
    )
    return jnp.where(finite, clipped, torque)


class Saturation(Named, option="saturation"):
    """Base class of motor models; subclass it as a `@dataclass(frozen=True)`.
    `Saturation.of(name)` makes a named one ("hard", "smooth")."""

    @abc.abstractmethod
    def __call__(self, torque: Array, limit: Array) -> Array:
        """The torque (2,) N·m a wheel gets for the command `torque` under ±limit."""


@dataclasses.dataclass(frozen=True)
class HardSaturation(Saturation, name="hard"):
    """clip(τ, -L, L) (`hard_saturation`)."""

    def __call__(self, torque: Array, limit: Array) -> Array:
        return hard_saturation(torque, limit)


@dataclasses.dataclass(frozen=True)
class SmoothSaturation(Saturation, name="smooth"):
    """The C∞ clip of `smooth_saturation`; width: of its corner, a fraction of the limit."""

    width: float = SMOOTH_WIDTH

    def __post_init__(self):
        if not (isinstance(self.width, int | float) and 0 < self.width < math.inf):
            raise ValueError(f"SmoothSaturation.width must be a number > 0, got {self.width!r}")

    def __call__(self, torque: Array, limit: Array) -> Array:
        return smooth_saturation(torque, limit, self.width)


def scale_into_limit(torque: Array, limit: Array) -> tuple[Array, Array]:
    """(τ·min(1, limit/max|τ|), whether it was scaled): the torque vector shortened
    into ±limit with its direction kept; unchanged (exactly) within the limit."""
    peak = jnp.max(jnp.abs(torque))
    over = peak > limit
    factor = jnp.where(over, limit / jnp.where(over, peak, 1.0), 1.0)
    return torque * factor, over
