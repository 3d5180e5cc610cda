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
# # Slip robustness: a small vmapped sweep and its heatmap
#
# Slip amplitude (× the paper's) against slip onset time, for the robust
# controller and feedback linearisation, as one vmapped batch per controller
# (`experiments.sweep` runs the three full grids).
# Set `WMRJAX_NOTEBOOK_SIZE=small` for a seconds-long run.

# %%
import os
import tempfile
from pathlib import Path

import numpy as np

from experiments.common import start_notebook

# float64 and the compile cache; show(fig, name) displays a figure, or saves it
show = start_notebook("slip_robustness")
import wmrjax as w  # noqa: E402
from experiments.sweep import GRIDS, evaluate_grid, plot_grid  # noqa: E402

SMALL = os.environ.get("WMRJAX_NOTEBOOK_SIZE") == "small"
SIZE, T_FINAL = (3, 4.0) if SMALL else (8, 20.0)

# %%
grid = next(g for g in GRIDS if g.name == "slip")
cost = w.CostConfig(error_start=3.0, settle=T_FINAL / 2)
results = {}
for controller in ("robust", "fl"):
    xs, ys, costs, seconds = evaluate_grid(
        grid, w.Gains.paper(), controller, SIZE, 1e-3, T_FINAL, cost
    )
    results[controller] = costs
    print(f"{controller}: {int(costs.diverged.sum())} of {SIZE**2} diverged, {seconds:.1f} s")

# %%
with tempfile.TemporaryDirectory() as scratch:
    path = Path(scratch) / "sweep_slip.png"
    plot_grid(path, grid, xs, ys, results, T_FINAL)  # writes the PNG
    show(path, "sweep_slip")

# %% [markdown]
# ## Where does FL break?
# The earliest divergence per slip amplitude (NaN: never within the horizon).

# %%
fl = results["fl"]
t_div = np.where(fl.diverged, fl.t_diverged, np.nan)
for j, x in enumerate(xs):
    column = t_div[:, j]
    first = np.nanmin(column) if np.any(np.isfinite(column)) else float("nan")
    print(f"slip × {x:.2f}: earliest divergence {first:.2f} s")
