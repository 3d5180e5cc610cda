"""`materialize`: make XLA:CPU compute a shared intermediate once.

XLA's CPU fusion pass copies an intermediate into every fused kernel that uses
it, so a value needed by many outputs (ζ, e, v_c, v̇_c, s, τ of a control law)
is recomputed many times, stage after stage (what that cost this project's
closed loop: docs/performance.md, its bullet on `materialize`). An operand of
a conditional is a fusion boundary: it is computed once and read from memory by
every user. `materialize` passes values through such a conditional. Its
predicate, `anchor == anchor`, is true unless `anchor` is NaN, where the other
branch returns NaN: the result equals the input in every case that is not NaN
already.

Only the CPU backend gets the conditional (on GPU a conditional waits for the
host); elsewhere `materialize` is the identity. Works under jit, vmap (with an
unbatched anchor the conditional stays one; with a batched one it becomes a
select, still exact) and jvp/grad.
"""

import jax
import jax.numpy as jnp
from jax import Array


def _nan_like(tree):
    return jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), tree)


def materialize(tree, anchor: Array):
    """`tree` unchanged (its float leaves), computed once on CPU; anchor: a float scalar."""

    def on_cpu(values):
        return jax.lax.cond(anchor == anchor, lambda v: v, _nan_like, values)

    return jax.lax.platform_dependent(tree, cpu=on_cpu, default=lambda values: values)
