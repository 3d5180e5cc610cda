"""The adversary of robust tuning (`--robust adversarial`): each training scenario's
slips moved toward its worst case for the current gains, then the gains descend there.

Every training scenario of the pool keeps an adversarial point θ_adv in a
`ScenarioSpace` over its slips (`wmrjax.scenario_space.SLIP_BOX`: the box of
`python -m experiments.worst_case`). A training step first takes `steps` projected
signed-gradient ascent steps (PGD) on each batch scenario's score, warm-started
from where the last visit left it, with the gains held fixed; then the gains
descend on objective(the drawn scenarios) + share·robustness(the attacked ones),
the gradient taken at the attacked points (Danskin). The whole objective on the
drawn scenarios, its "no worse" penalty included, keeps the nominal performance;
the robustness term is the batch objective (mean and CVaR) of the attacked
scenarios' tracking and divergence terms (`ROBUST_TERMS`), scored against the
same references (the initial gains on the drawn scenario). It leaves out the
torque terms: under the worst slips a controller is meant to spend torque, and
the nominal terms and penalty already price it.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from tuning.objective import (
    Batch,
    Objective,
    batch_costs,
    batch_loss,
    batch_objective,
    normalised_terms,
    scenario_scores,
)
from wmrjax import Scenario, scenario_at
from wmrjax.scenario_space import SLIP_BOX, ScenarioSpace


class Adversary(NamedTuple):
    """How robust tuning attacks its training scenarios.

    Fields:
        space: the box the slips move in, over one training scenario's structure.
        steps: ascent steps per training step.
        step_size: each ascent step moves every entry by this fraction of its box width.
        share: the weight of the robustness term against the objective's 1.
    """

    space: ScenarioSpace
    steps: int = 2
    step_size: float = 0.05
    share: float = 0.5


def slip_adversary(pool: Scenario, **options) -> Adversary:
    """An `Adversary` over the slips of `pool`'s scenarios (`SLIP_BOX`); options: its fields."""
    return Adversary(ScenarioSpace(scenario_at(pool, 0), SLIP_BOX), **options)


def starting_points(adversary: Adversary, pool: Scenario) -> Array:
    """θ_adv (pool size, space size) of the pool's own slips, clipped into the box."""
    return jax.vmap(adversary.space.coordinates)(pool)


def attacked(adversary: Adversary, points: Array, scenarios: Scenario) -> Scenario:
    """The batch with its slips set from points (batch, space size)."""
    return jax.vmap(adversary.space.scenario)(points, scenarios)


def attack(theta: Array, batch: Batch, points: Array, objective: Objective, adversary: Adversary):
    """points moved `adversary.steps` PGD steps up each scenario's score at gains θ."""
    params = objective.space.to_params(jax.lax.stop_gradient(theta))
    low, high = adversary.space.box()
    step = jnp.broadcast_to(adversary.step_size * (high - low), points.shape)
    t_final = objective.settings.t_final

    def total_score(points):
        costs = batch_costs(
            params, attacked(adversary, points, batch.scenarios), objective.cost, objective.settings
        )
        terms = normalised_terms(costs, batch.reference, t_final, objective.floors)
        return jnp.sum(scenario_scores(terms, objective.weights))

    for _ in range(adversary.steps):
        grad = jax.grad(total_score)(points)
        direction = jnp.sign(jnp.where(jnp.isfinite(grad), grad, 0.0))
        points = adversary.space.project(points + step * direction)
    return points


# the terms of the attacked scenarios that the robustness term counts
ROBUST_TERMS = ("transient", "tracking", "settled", "divergence", "stiffness")


def robust_loss(theta, batch: Batch, points: Array, objective: Objective, adversary: Adversary):
    """(objective + share·robustness, (Terms, Costs) of the drawn scenarios) at θ;
    points: the batch's adversarial points (held fixed)."""
    nominal, aux = batch_loss(theta, batch.scenarios, batch.reference, objective)
    params = objective.space.to_params(theta)
    scenarios = attacked(adversary, jax.lax.stop_gradient(points), batch.scenarios)
    costs = batch_costs(params, scenarios, objective.cost, objective.settings)
    terms = normalised_terms(costs, batch.reference, objective.settings.t_final, objective.floors)
    weights = objective.weights
    robust_weights = weights._replace(
        **{name: 0.0 for name in terms._fields if name not in ROBUST_TERMS}
    )
    robustness = batch_objective(scenario_scores(terms, robust_weights), weights)
    return nominal + adversary.share * robustness, aux
