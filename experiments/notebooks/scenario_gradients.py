# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Gradients with respect to the scenario
#
# The scenario is a pytree of arrays, so the tracking cost can be differentiated
# with respect to the *world*, not only the gains: here, how ∫‖e‖²dt after 3 s
# changes with the lateral slip η̇. Only a differentiable simulator gives this
# sensitivity along with the rollout (forward mode); it is what a worst-case slip
# search climbs.
# Set `WMRJAX_NOTEBOOK_SIZE=small` for a seconds-long run.

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from experiments.common import start_notebook

# float64 and the compile cache; show(fig, name) displays a figure, or saves it
show = start_notebook("scenario_gradients")
import wmrjax as w  # noqa: E402

SMALL = os.environ.get("WMRJAX_NOTEBOOK_SIZE") == "small"
T_FINAL, N_POINTS = (4.0, 3) if SMALL else (20.0, 9)
gains, base = w.Gains.paper(), w.paper_scenario()
cost = w.CostConfig(error_start=3.0, settle=T_FINAL / 2)


def tracking_error(lateral):
    """∫‖e‖²dt from 3 s (m²·s) with the lateral slip η̇ = lateral (m/s)."""
    slip = base.slip._replace(bias=base.slip.bias.at[2].set(lateral))
    return w.tracking_cost(gains, base._replace(slip=slip), cost, t_final=T_FINAL).error


# %% [markdown]
# ## The value and its derivative along a range of lateral slips (vmapped)
# One parameter, so forward mode: `jax.jvp` carries one tangent with the rollout.

# %%
laterals = jnp.linspace(0.0, 1.0, N_POINTS)


def value_and_slope(lateral):
    return jax.jvp(tracking_error, (lateral,), (jnp.ones_like(lateral),))


values, slopes = jax.vmap(value_and_slope)(laterals)
for lat, v, d in zip(laterals, values, slopes, strict=True):
    print(f"η̇ = {lat:.3f} m/s: ∫‖e‖²dt = {v:.5f} m²·s, d/dη̇ = {d:+.5f} m·s²")

# %% [markdown]
# ## Check one derivative against a central difference

# %%
h = 1e-4
lat = laterals[N_POINTS // 2]
finite_difference = (tracking_error(lat + h) - tracking_error(lat - h)) / (2 * h)
print(f"autodiff {slopes[N_POINTS // 2]:.6f}, central difference {finite_difference:.6f}")
np.testing.assert_allclose(slopes[N_POINTS // 2], finite_difference, rtol=1e-3)

# %%
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(laterals, values, "o-", label="∫‖e‖²dt from 3 s")
for lat, v, d in zip(laterals, values, slopes, strict=True):
    span = np.array([-0.04, 0.04])
    ax.plot(lat + span, v + d * span, "r-", lw=2)
ax.set(xlabel="lateral slip η̇ (m/s)", ylabel="∫‖e‖²dt (m²·s)", title="red: the gradient")
ax.legend()
show(fig, "lateral_slip_gradient")
