"""The tuning objective: mean `tracking_cost` loss over a batch of scenarios."""

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from tuning.params import to_gains
from wmrjax import CostConfig, Costs, Gains, Scenario, tracking_cost_batch


class Horizon(NamedTuple):
    """Static settings of every rollout of a run."""

    dt: float  # s
    t_final: float  # s


def batch_costs(
    gains: Gains,
    scenarios: Scenario,
    cost: CostConfig,
    horizon: Horizon,
    controller: str = "robust",
) -> Costs:
    """Per-scenario `Costs` (leading axis = batch), the batch split over all devices."""
    return tracking_cost_batch(
        gains, scenarios, cost, controller=controller, dt=horizon.dt, t_final=horizon.t_final
    )


def batch_loss(theta: Array, scenarios: Scenario, cost: CostConfig, horizon: Horizon):
    """(mean loss, per-scenario Costs) for log-parameters theta (8,)."""
    costs = batch_costs(to_gains(theta), scenarios, cost, horizon)
    return jnp.mean(costs.loss), costs
