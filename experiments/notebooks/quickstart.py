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
# # Quickstart: simulate, differentiate, tune
#
# The paper scenario with the robust controller, the gradient of the tracking
# cost with respect to the gains, and a few Adam steps on the log-gains.
# Set `WMRJAX_NOTEBOOK_SIZE=small` for a seconds-long run (the test suite does).

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import optax

from experiments.common import start_notebook

# float64 and the compile cache; show(fig, name) displays a figure, or saves it
show = start_notebook("quickstart")
import wmrjax as w  # noqa: E402

SMALL = os.environ.get("WMRJAX_NOTEBOOK_SIZE") == "small"
T_FINAL = 3.5 if SMALL else 20.0  # s
STEPS = 2 if SMALL else 20  # Adam steps

# %% [markdown]
# ## Simulate the paper scenario (Section 4)

# %%
gains, scenario = w.Gains.paper(), w.paper_scenario()
traj = w.simulate(gains, scenario, t_final=T_FINAL)
fig, (ax_xy, ax_e) = plt.subplots(1, 2, figsize=(10, 3.5))
ax_xy.plot(*np.asarray(traj.target).T, "k--", label="target D")
ax_xy.plot(*np.asarray(traj.point).T, label="point P")
ax_xy.set(xlabel="x (m)", ylabel="y (m)")
ax_xy.legend()
ax_e.semilogy(traj.t, np.linalg.norm(np.asarray(traj.error), axis=1))
ax_e.set(xlabel="t (s)", ylabel="‖e‖ (m)")
show(fig, "paper_scenario")
print(w.trajectory_metrics(traj, settle=T_FINAL / 2))

# %% [markdown]
# ## The gradient of the loss with respect to every gain
# `Costs.loss`: ∫‖e‖²dt from 3 s, plus a small effort term and the divergence
# barrier (`CostConfig`).
# Forward mode (`jax.jacfwd`): eight tangents through the rollout, no memory for
# the horizon, and faster than reverse mode here (docs/performance.md).

# %%
cost = w.CostConfig(error_start=3.0, settle=T_FINAL / 2)


def loss(g):
    return w.tracking_cost(g, scenario, cost, t_final=T_FINAL).loss


grad = jax.jacfwd(loss)(gains)
for name, value in grad._asdict().items():
    print(f"d loss / d {name:8s} = {np.asarray(value)}")

# %% [markdown]
# ## A few tuning steps over a batch of slip scenarios
# Adam on the logs of the gains keeps them positive; `tuning.optimize` is the
# full tuner (normalised multi-term objective, held-out report).

# %%
scenarios = w.sample_scenarios(jax.random.key(0), 4)


def batch_loss(log_gains):
    g = jax.tree.map(jnp.exp, log_gains)
    return jnp.mean(w.tracking_cost_batch(g, scenarios, cost, t_final=T_FINAL).loss)


optimizer = optax.adam(0.05)


@jax.jit
def step(log_gains, state):
    """One Adam step; the gradient by forward mode, with the loss as its by-product."""

    def with_value(lg):
        value = batch_loss(lg)
        return value, value

    grad, value = jax.jacfwd(with_value, has_aux=True)(log_gains)
    updates, state = optimizer.update(grad, state)
    return optax.apply_updates(log_gains, updates), state, value


log_gains = jax.tree.map(jnp.log, gains)
state = optimizer.init(log_gains)
losses = []
for _ in range(STEPS):
    log_gains, state, value = step(log_gains, state)
    losses.append(float(value))
tuned = jax.tree.map(jnp.exp, log_gains)
print("loss per step:", np.round(losses, 4))
print("tuned gains:", tuned)

# %%
after = w.simulate(tuned, scenario, t_final=T_FINAL)
fig, ax = plt.subplots(figsize=(6, 3.5))
for name, run in (("Gains.paper()", traj), ("tuned", after)):
    ax.semilogy(run.t, np.linalg.norm(np.asarray(run.error), axis=1), label=name)
ax.set(xlabel="t (s)", ylabel="‖e‖ (m)", title="paper scenario")
ax.legend()
show(fig, "tuned")
