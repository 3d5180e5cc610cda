"""Held-out evaluation: what users measure, per scenario, for the initial and tuned gains."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from tuning.objective import Objective, batch_costs, objective_value
from wmrjax import (
    Costs,
    SampleRanges,
    SaveAt,
    Scenario,
    Settings,
    Trajectory,
    figure_eight,
    heavier_robot,
    paper_scenario,
    rollout,
    sample_scenarios,
    slip_window,
    stack_scenarios,
)
from wmrjax._infra.numerics import worst_index

# what users measure, each a field of the report; see `user_metrics` for the windows
METRICS = (
    "whole_error",
    "transient_error",
    "tracking_error",
    "max_error_settled",
    "rms_torque",
    "peak_torque",
)


def _scaled_slips(scenario: Scenario, *, amp=1.0, lateral=1.0, freq=1.0) -> Scenario:
    slip = scenario.slip
    return scenario._replace(
        slip=slip._replace(amp=slip.amp * amp, bias=slip.bias * lateral, freq=slip.freq * freq)
    )


def named_scenarios() -> dict[str, Scenario]:
    """Scenarios a user tries, by name; those marked * lie outside `SampleRanges()`.

    paper: Section 4. slip_6_12s_x1.2: its slips only from 6 s to 12 s, 1.2× as
    large. figure_eight*: the target runs `presets.figure_eight` (2 m × 1 m, 20 s
    a lap). lateral_x2_fast*: η̇ = 1 m/s (2×) and longitudinal slips 1.5× as
    fast. no_slip: the paper's without slips (disturbance and model error kept).
    slip_x1.8*: all slips 1.8×. heavier_x1.5: the true robot 1.5× as heavy
    (the controller's model is then 53 % of it). heading_0.8*: the robot starts
    turned 0.8 rad away.
    """
    paper = paper_scenario()
    return {
        "paper": paper,
        "slip_6_12s_x1.2": slip_window(paper, t_on=6.0, t_off=12.0, scale=1.2),
        "figure_eight*": figure_eight(paper),
        "lateral_x2_fast*": _scaled_slips(paper, lateral=2.0, freq=1.5),
        "no_slip": _scaled_slips(paper, amp=0.0, lateral=0.0),
        "slip_x1.8*": _scaled_slips(paper, amp=1.8, lateral=1.8),
        "heavier_x1.5": heavier_robot(paper, factor=1.5),
        "heading_0.8*": paper._replace(pose0=paper.pose0.at[2].set(0.8)),
    }


def heldout_set(seed: int, n: int, ranges: SampleRanges) -> tuple[list[str], Scenario]:
    """(names, batch): the `named_scenarios` followed by n drawn from `ranges` with `seed`."""
    named = named_scenarios()
    batch = stack_scenarios(list(named.values()))
    names = list(named)
    if n:
        sampled = sample_scenarios(jax.random.PRNGKey(seed), n, ranges)
        batch = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), batch, sampled)
        names += [f"sampled_{i}" for i in range(n)]
    return names, batch


@functools.partial(jax.jit, static_argnames=("controller", "settings"))
def _costs(params, scenarios, cost, controller, settings):
    # static settings with their cost traced: as a compile-time constant it can round differently
    return batch_costs(params, scenarios, controller, settings.replace(cost=cost))


def costs_of(
    params, scenarios: Scenario, objective: Objective, settings: Settings | None = None
) -> Costs:
    """Per-scenario `Costs` of a batch as NumPy arrays, of the objective's controller;
    settings: default the objective's."""
    settings = objective.settings if settings is None else settings
    costs = _costs(params, scenarios, settings.cost, objective.controller, settings)
    return jax.tree.map(np.asarray, costs)


def user_metrics(costs: Costs) -> dict[str, np.ndarray]:
    """Per-scenario user-facing metrics from `Costs`, each over the rollout's healthy window.

    whole_error: m²·s, ∫‖e‖²dt over the whole run; transient_error: before
    CostConfig.error_start; tracking_error: from it on (tracking under slip);
    max_error_settled: m, max ‖e‖ from CostConfig.settle on; rms_torque and
    peak_torque: N·m; diverged: bool.
    """
    return {
        "whole_error": costs.error + costs.transient_error,
        "transient_error": costs.transient_error,
        "tracking_error": costs.error,
        "max_error_settled": costs.max_error_settled,
        "rms_torque": costs.rms_torque,
        "peak_torque": costs.peak_torque,
        "diverged": costs.diverged,
    }


def evaluate(params, heldout: Scenario, reference: Costs, objective: Objective) -> dict:
    """Held-out loss, the mean of each metric (over the scenarios where it is defined),
    the number diverged, and the per-scenario metrics (lists)."""
    costs = costs_of(params, heldout, objective)
    metrics = user_metrics(costs)
    row = {"heldout_loss": float(objective_value(costs, reference, objective)[0])}
    row.update({f"heldout_{name}": mean_of_defined(metrics[name]) for name in METRICS})
    row["heldout_diverged"] = int(metrics["diverged"].sum())
    row["per_scenario"] = {name: [float(x) for x in value] for name, value in metrics.items()}
    return row


def evaluate_theta(theta, heldout, reference, objective) -> dict:
    """`evaluate` at θ, the coordinates of `objective.space`."""
    return evaluate(objective.space.to_params(theta), heldout, reference, objective)


def mean_of_defined(values: np.ndarray) -> float:
    """Mean over the scenarios whose value is defined (a metric of an empty window is NaN)."""
    defined = values[np.isfinite(values)]
    return float(defined.mean()) if defined.size else float("nan")


def _at(values, i: int | None) -> float:
    return math.nan if i is None else float(values[i])


def compare(names: list[str], before: dict, after: dict) -> dict:
    """Every metric before and after, per scenario, on average and in the worst case.

    **Arguments:**

    - `names`: the scenarios' names, in the order of the metrics' entries.
    - `before`, `after`: per-scenario metrics (`user_metrics`) of the initial and the
        tuned gains; every metric is lower-is-better.

    **Returns:**

    A dict of plain floats, strings, lists and None (JSON-able):

    - `average`: per metric, `before`, `after` (means over the scenarios where both are
        defined) and `change`, the relative change of the mean.
    - `diverged`: the number of scenarios diverged, `before` and `after`.
    - `worst`: per metric, `before` and `after`, the largest value of each (NaNs
        skipped), `before_scenario` and `after_scenario`, where it is (None, with NaN
        values, if the metric is NaN on every scenario), `change` = after/before - 1,
        and `after_on_before_scenario`, the tuned value where the initial gains were
        worst. Its `diverged` lists the diverged scenarios by name, `before` and `after`:
        a metric is measured over a rollout's healthy window, so a diverged scenario
        can look good in it.
    - `per_scenario`: per scenario name, each metric's `before` and `after` and
        `diverged`.
    """
    per_scenario = {}
    for i, name in enumerate(names):
        row = {m: {"before": float(before[m][i]), "after": float(after[m][i])} for m in METRICS}
        row["diverged"] = {
            "before": bool(before["diverged"][i]),
            "after": bool(after["diverged"][i]),
        }
        per_scenario[name] = row
    average = {}
    for m in METRICS:
        b, a = np.asarray(before[m]), np.asarray(after[m])
        both = np.isfinite(b) & np.isfinite(a)
        if not both.any():  # every scenario diverged before the metric's window
            average[m] = {"before": math.nan, "after": math.nan, "change": math.nan}
            continue
        mean_b, mean_a = float(b[both].mean()), float(a[both].mean())
        change = mean_a / mean_b - 1 if mean_b else math.nan
        average[m] = {"before": mean_b, "after": mean_a, "change": change}
    runs = (("before", before), ("after", after))
    diverged = {k: int(np.sum(v["diverged"])) for k, v in runs}
    worst = {}
    for m in METRICS:
        b, a = before[m], after[m]
        i_b, i_a = worst_index(b), worst_index(a)  # NaN skipped; None: all NaN
        worst_b, worst_a = _at(b, i_b), _at(a, i_a)
        worst[m] = {
            "before": worst_b,
            "after": worst_a,
            "before_scenario": None if i_b is None else names[i_b],
            "after_scenario": None if i_a is None else names[i_a],
            "change": worst_a / worst_b - 1 if worst_b else math.nan,  # NaN stays NaN
            "after_on_before_scenario": _at(a, i_b),
        }
    worst["diverged"] = {
        k: [name for name, lost in zip(names, v["diverged"], strict=True) if lost] for k, v in runs
    }
    return {"average": average, "diverged": diverged, "worst": worst, "per_scenario": per_scenario}


def paper_run(params, scenario: Scenario, objective: Objective) -> Trajectory:
    """The recorded rollout of the objective's controller on one scenario, for the
    tracking plot."""
    solution = rollout(
        objective.controller, params, scenario, objective.settings, save=SaveAt(steps=True)
    )
    return solution.trajectory
