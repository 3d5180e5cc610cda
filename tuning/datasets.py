"""The scenarios of a run: the held-out set, the training pool, and the batches drawn
from the pool."""

import jax
import jax.numpy as jnp

from tuning.config import TuneConfig
from tuning.evaluation import heldout_set
from tuning.objective import Batch, Objective, batch_costs, reference_settings
from wmrjax import SampleRanges, Scenario, sample_scenarios, stack_scenarios, torque_limited
from wmrjax.identification.spread import draws_around, load_identified


def limited(config: TuneConfig, scenarios: Scenario) -> Scenario:
    """The scenarios with the run's --torque-limit on the true robot and the model, if any."""
    if config.torque_limit is None:
        return scenarios
    return torque_limited(scenarios, limit=config.torque_limit)


def scenario_sets(
    config: TuneConfig, ranges: SampleRanges, heldout_seed: int
) -> tuple[list[str], Scenario, Scenario]:
    """(held-out names, held-out batch, training pool) of a config, torque-limited as it
    says: drawn from `ranges` (the config's), the held-out set after the named scenarios; or, with
    --scenario, drawn around that scenario
    (`wmrjax.identification.spread.draws_around`), the held-out set after it."""
    data = config.data
    pool_key, heldout_key = jax.random.PRNGKey(data.seed), jax.random.PRNGKey(heldout_seed)
    if data.scenario is None:
        names, heldout = heldout_set(heldout_seed, data.heldout_size, ranges)
        pool = sample_scenarios(pool_key, data.pool_size, ranges)
    else:
        scenario, spread = load_identified(
            data.scenario, accept_failed=data.accept_failed_identification
        )
        pool = draws_around(scenario, spread, pool_key, data.pool_size, data.scenario_spread)
        names, heldout = ["identified"], stack_scenarios([scenario])
        if data.heldout_size:
            drawn = draws_around(
                scenario, spread, heldout_key, data.heldout_size, data.scenario_spread
            )
            heldout = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), heldout, drawn)
            names += [f"drawn_{i}" for i in range(data.heldout_size)]
    return names, limited(config, heldout), limited(config, pool)


def training_batches(config: TuneConfig, pool: Scenario, params0, objective: Objective):
    """train_batch(iteration) -> `Batch`, a draw without replacement from the fixed
    `pool` of `pool_size` scenarios whose reference costs (at dt/4) are computed once."""
    data = config.data
    key = jax.random.PRNGKey(data.seed)
    # params0 closed over (a compile-time constant): passed as an argument, as `costs_of`
    # does, it changes the last bits of the references, and the tuned gains with them
    controller, settings = objective.controller, reference_settings(objective.settings)
    reference = jax.jit(lambda sc: batch_costs(params0, sc, controller, settings))(pool)

    def train_batch(iteration):
        draw = 0 if data.fixed_batch else iteration + 1
        index = jax.random.permutation(jax.random.fold_in(key, draw), data.pool_size)
        index = index[: data.batch_size]
        return Batch(*jax.tree.map(lambda x: x[index], (pool, reference)), index)

    return train_batch
