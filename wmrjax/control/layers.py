"""Boundary layers and dead-zone adaptation of the robust terms (29), (36).

The paper's terms switch between x/‖x‖ outside a layer of width w and x/w
inside, and freeze the adaptive gain inside. Both switches make the closed loop
discontinuous: v̇_c (the derivative of v_c) jumps when ‖e‖ crosses ς, so the
rollout and its loss would jump in the gains. The default variant, "smooth",
uses differentiable versions with the same limits:

* direction: x / sqrt(‖x‖² + w²), which is x/w at x = 0 and x/‖x‖ for ‖x‖ ≫ w;
* dead zone: the adaptation rate is exactly 0 for ‖x‖ ≤ w (gain frozen) and
  exactly ‖x‖ for ‖x‖ ≥ 2w, with a C¹ cubic blend between.

Everything there is smooth enough to be differentiated twice (v̇_c and then the
loss gradient) without NaN, including at x = 0.

The "paper" variant is the printed piecewise law: x / max(‖x‖, w), and the rate
exactly ‖x‖ outside the layer, 0 inside. Its gradients are finite (one-sided at
the switch) but miss the jumps, and the inside gain Ŷ/κ is stiff: use a step
that is converged for it (the step the paper scenario needs: docs/model.md,
"Modelling choices in brief").
"""

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.numerics import safe_norm


def layer_direction(x: Array, width: Array) -> Array:
    """x / sqrt(‖x‖² + width²): the smooth boundary-layer version of x/‖x‖."""
    return x / jnp.sqrt(jnp.sum(x**2, axis=-1, keepdims=True) + width**2)


def dead_zone_rate(x: Array, width: Array) -> Array:
    """‖x‖ · blend(‖x‖/width - 1): 0 inside the layer, ‖x‖ beyond twice its width."""
    norm = safe_norm(x)
    u = jnp.clip(norm / width - 1.0, 0.0, 1.0)
    return norm * u**2 * (3.0 - 2.0 * u)


def paper_direction(x: Array, width: Array) -> Array:
    """x/‖x‖ outside the layer ‖x‖ > width, x/width inside: the printed (29), (36)."""
    return x / jnp.maximum(safe_norm(x), width)[..., None]


def paper_rate(x: Array, width: Array) -> Array:
    """‖x‖ outside the layer, exactly 0 inside: the printed adaptation (dead zone)."""
    norm = safe_norm(x)
    return jnp.where(norm > width, norm, 0.0)


class Layers(NamedTuple):
    """A boundary-layer variant: direction(x, w) of the robust term, rate(x, w) of its gain."""

    direction: Callable[[Array, Array], Array]
    rate: Callable[[Array, Array], Array]


LAYERS = {
    "smooth": Layers(layer_direction, dead_zone_rate),
    "paper": Layers(paper_direction, paper_rate),
}
