"""Numeric helpers every layer shares: finiteness, JSON numbers, the index of the worst,
and a square root and a norm whose gradients are finite at 0.

Each states its NaN rule. None depends on anything in wmrjax.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


def all_finite(tree, xp=jnp):
    """Whether every entry of every leaf of `tree` is finite: a bool scalar.

    NaN, +inf and -inf are not finite; a tree with no leaves is. xp: `jax.numpy`
    (traceable, a bool array) or `numpy` (for NumPy values, a NumPy bool).
    """
    leaves = jax.tree.leaves(tree)
    if not leaves:
        return xp.asarray(True)
    return xp.all(xp.stack([xp.all(xp.isfinite(x)) for x in leaves]))


def finite_or_none(value):
    """`value` as JSON: a float, or nested lists of floats for an array, with None for each
    entry that is not finite (NaN, ±inf: undefined, not identifiable); None stays None."""
    if value is None:
        return None

    def entry(x):
        return [entry(y) for y in x] if isinstance(x, list) else (x if math.isfinite(x) else None)

    return entry(np.asarray(value, dtype=float).tolist())


def worst_index(values) -> int | None:
    """Index of the largest entry of `values` (1-D), the first on a tie.

    NaN rule: a NaN is skipped (an undefined value is no worst case); +inf counts, as
    the largest of all (a divergence is the worst). None when every entry is NaN, or
    there is none.
    """
    values = np.asarray(values, dtype=float)
    defined = np.flatnonzero(~np.isnan(values))
    return int(defined[np.argmax(values[defined])]) if defined.size else None


def safe_sqrt(x: Array) -> Array:
    """√x for x ≥ 0, with gradient 0 (not inf or NaN) at x = 0; 0 for x ≤ 0."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_norm(x: Array) -> Array:
    """‖x‖ over the last axis, with gradient 0 (not NaN) at x = 0."""
    return safe_sqrt(jnp.sum(x**2, axis=-1))
