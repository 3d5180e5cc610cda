"""Boundary layers and dead-zone adaptation of the robust terms (29), (36), as objects.

The paper's terms switch between x/‖x‖ outside a layer of width w and x/w
inside, and freeze the adaptive gain inside. Both switches make the closed loop
discontinuous: v̇_c (the derivative of v_c) jumps when ‖e‖ crosses ς, so the
rollout and its loss would jump in the gains. The default, `SmoothLayers`
(name "smooth"), uses differentiable versions with the same limits:

* direction: x / sqrt(‖x‖² + w²), which is x/w at x = 0 and x/‖x‖ for ‖x‖ ≫ w;
* dead zone: the adaptation rate is exactly 0 for ‖x‖ ≤ w (gain frozen) and
  exactly ‖x‖ for ‖x‖ ≥ 2w, with a C¹ cubic blend between.

Everything there is smooth enough to be differentiated twice (v̇_c and then the
loss gradient) without NaN, including at x = 0.

`PiecewiseLayers` (name "paper") is the printed piecewise law: x / max(‖x‖, w), and the
rate exactly ‖x‖ outside the layer, 0 inside. Its gradients are finite (one-sided at
the switch) but miss the jumps, and the inside gain Ŷ/κ is stiff: use a step
that is converged for it (the step the paper scenario needs: docs/model.md,
"Modelling choices in brief").

A variant of your own subclasses `Layers` as a frozen dataclass and is passed as
`Robust(layers=MyLayers())`.
"""

import abc
import dataclasses

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.named import Named
from wmrjax._infra.numerics import safe_norm


class Layers(Named, option="layers"):
    """Base of boundary-layer variants; subclass it as a `@dataclass(frozen=True)`.

    `Layers.of(name)` makes a named variant ("smooth", "paper").
    """

    @abc.abstractmethod
    def direction(self, x: Array, width: Array) -> Array:
        """The robust term's direction for x (2,) in a layer of width `width` (x's units):
        x/‖x‖ far outside the layer."""

    @abc.abstractmethod
    def rate(self, x: Array, width: Array) -> Array:
        """The adaptation rate () of the term's gain, in x's units: 0 inside the layer
        (the dead zone), ‖x‖ far outside it."""


@dataclasses.dataclass(frozen=True)
class SmoothLayers(Layers, name="smooth"):
    """The differentiable layers of the module docstring (the default)."""

    def direction(self, x: Array, width: Array) -> Array:
        """x / sqrt(‖x‖² + width²): the smooth boundary-layer version of x/‖x‖."""
        return x / jnp.sqrt(jnp.sum(x**2, axis=-1, keepdims=True) + width**2)

    def rate(self, x: Array, width: Array) -> Array:
        """‖x‖ · blend(‖x‖/width - 1): 0 inside the layer, ‖x‖ beyond twice its width."""
        norm = safe_norm(x)
        u = jnp.clip(norm / width - 1.0, 0.0, 1.0)
        return norm * u**2 * (3.0 - 2.0 * u)


@dataclasses.dataclass(frozen=True)
class PiecewiseLayers(Layers, name="paper"):
    """The printed piecewise (29), (36)."""

    def direction(self, x: Array, width: Array) -> Array:
        """x/‖x‖ outside the layer ‖x‖ > width, x/width inside."""
        return x / jnp.maximum(safe_norm(x), width)[..., None]

    def rate(self, x: Array, width: Array) -> Array:
        """‖x‖ outside the layer, exactly 0 inside (the printed dead zone)."""
        norm = safe_norm(x)
        return jnp.where(norm > width, norm, 0.0)
