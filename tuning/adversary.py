"""The adversary of robust tuning (`--robust adversarial`): each training scenario's
slips moved toward its worst case for the current gains, then the gains descend there.

Every training scenario of the pool keeps an adversarial point θ_adv in a
`ScenarioSpace` over its slips: the box of `python -m experiments.worst_case`
(`wmrjax.search.scenario_space.SLIP_BOX`) widened to hold every slip of the training
distribution (`covering_box`), so that an attack starts at the drawn scenario
itself. A training step first takes `steps` projected signed-gradient ascent
steps (PGD) on each batch scenario's robustness score, warm-started
from where the last visit left it, with the gains held fixed; then the gains
descend on objective(the drawn scenarios) + share·robustness(the attacked ones),
the gradient taken at the attacked points (Danskin). The whole objective on the
drawn scenarios, its "no worse" penalty included, keeps the nominal performance;
the robustness term is the batch objective (mean and CVaR) of the attacked
scenarios' terms but the torque ones (`ROBUST_TERMS`), scored against the
same references (the initial gains on the drawn scenario). It leaves out the
torque terms: under the worst slips a controller is meant to spend torque, and
the nominal terms and penalty already price it.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from tuning.objective import (
    Batch,
    Objective,
    Terms,
    Weights,
    batch_costs,
    batch_loss,
    batch_objective,
    normalised_terms,
    scenario_scores,
)
from wmrjax import Real, SampleRanges, Scenario, scenario_at
from wmrjax.search.scenario_space import SLIP_BOX, ScenarioSpace
from wmrjax.search.worst_case import projected_ascent


class Adversary(NamedTuple):
    """How robust tuning attacks its training scenarios.

    Attributes:
        space: the box the slips move in, over one training scenario's structure.
        steps: ascent steps per training step.
        step_size: each ascent step moves every entry by this fraction of its box width.
        share: the weight of the robustness term against the objective's 1.
    """

    space: ScenarioSpace
    steps: int = 2
    step_size: float = 0.05
    share: float = 0.25


def covering_box(ranges: SampleRanges) -> dict:
    """`SLIP_BOX` widened to hold every slip that `sample_scenarios` draws from `ranges`
    (their phases wrapped into [-π, π))."""
    amp = max(SLIP_BOX["slip.amp"].high, *map(abs, ranges.long_amp))
    bias = max(SLIP_BOX["slip.bias"].high, *map(abs, ranges.lateral))
    freq = SLIP_BOX["slip.freq"]
    return {
        **SLIP_BOX,
        "slip.amp": Real(-amp, amp),
        "slip.bias": Real(-bias, bias),
        "slip.freq": Real(min(freq.low, ranges.long_freq[0]), max(freq.high, ranges.long_freq[1])),
    }


def slip_adversary(pool: Scenario, ranges: SampleRanges, **options) -> Adversary:
    """An `Adversary` over the slips of `pool`'s scenarios, drawn from `ranges`, in their
    `covering_box`; options: its other fields."""
    return Adversary(ScenarioSpace(scenario_at(pool, 0), covering_box(ranges)), **options)


def starting_points(adversary: Adversary, pool: Scenario) -> Array:
    """θ_adv (pool size, space size) of the pool's own slips (phases wrapped into [-π, π))."""
    phase = jnp.mod(pool.slip.phase + jnp.pi, 2 * jnp.pi) - jnp.pi
    wrapped = pool._replace(slip=pool.slip._replace(phase=phase))
    return jax.vmap(adversary.space.coordinates)(wrapped)


def attacked(adversary: Adversary, points: Array, scenarios: Scenario) -> Scenario:
    """The batch with its slips set from points (batch, space size)."""
    return jax.vmap(adversary.space.scenario)(points, scenarios)


def attack(theta: Array, batch: Batch, points: Array, objective: Objective, adversary: Adversary):
    """points moved `adversary.steps` PGD steps up each scenario's robustness score
    (`robust_weights`) at gains θ: `wmrjax.search.worst_case.projected_ascent` with signed
    steps of `step_size` × each entry's box width."""
    params = objective.space.to_params(jax.lax.stop_gradient(theta))
    low, high = adversary.space.box()
    step = jnp.broadcast_to(adversary.step_size * (high - low), points.shape)
    t_final = objective.settings.t_final

    def total_score(points):
        scenarios = attacked(adversary, points, batch.scenarios)
        costs = batch_costs(params, scenarios, objective.controller, objective.settings)
        terms = normalised_terms(costs, batch.reference, t_final, objective.floors)
        return jnp.sum(scenario_scores(terms, robust_weights(objective.weights))), None

    signed = optax.chain(optax.scale_by_sign(), optax.scale_by_learning_rate(step))
    ascend = projected_ascent(total_score, signed, adversary.space.project)
    opt_state = signed.init(points)
    for _ in range(adversary.steps):  # unrolled: a few steps
        points, opt_state, _ = ascend(points, opt_state)
    return points


# the terms of the attacked scenarios that the robustness score counts: all but torque
ROBUST_TERMS = ("transient", "tracking", "settled", "divergence", "stiffness")


def robust_weights(weights: Weights) -> Weights:
    """The weights of the robustness score: those of `ROBUST_TERMS`, 0 for the others."""
    return weights._replace(**{name: 0.0 for name in Terms._fields if name not in ROBUST_TERMS})


def robust_loss(theta, batch: Batch, points: Array, objective: Objective, adversary: Adversary):
    """(objective + share·robustness, (Terms, Costs) of the drawn scenarios) at θ;
    points: the batch's adversarial points (held fixed)."""
    nominal, aux = batch_loss(theta, batch.scenarios, batch.reference, objective)
    params = objective.space.to_params(theta)
    scenarios = attacked(adversary, jax.lax.stop_gradient(points), batch.scenarios)
    costs = batch_costs(params, scenarios, objective.controller, objective.settings)
    terms = normalised_terms(costs, batch.reference, objective.settings.t_final, objective.floors)
    weights = objective.weights
    robustness = batch_objective(scenario_scores(terms, robust_weights(weights)), weights)
    return nominal + adversary.share * robustness, aux
