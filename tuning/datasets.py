"""The scenarios of a run: the held-out set, the training pool, the batches drawn from
the pool, and the draws of the slip families reported apart (`tuning.families`)."""

import jax
import jax.numpy as jnp

from tuning.config import TuneConfig
from tuning.evaluation import heldout_set
from tuning.families import (
    SEED_OFFSET,
    UNSEEN,
    FamilySets,
    concatenated,
    mixture,
    pool_counts,
    with_knot_leaves,
)
from tuning.objective import Batch, Objective, batch_costs, reference_settings
from wmrjax import SampleRanges, Scenario, sample_scenarios, stack_scenarios, torque_limited
from wmrjax.identification.spread import draws_around, load_identified
from wmrjax.search.margin import FAMILIES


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
        pool = training_pool(config, pool_key, ranges)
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


def training_pool(config: TuneConfig, key, ranges) -> Scenario:
    """The training pool: `--pool-size` draws from the ranges, or with --train-families
    that fraction of them drawn from each family (at its `UNSEEN` ρ, keys folded from
    `key`), the rest from the ranges, every scenario with the knots' leaves."""
    data = config.data
    fractions = mixture(data.train_families)
    if not fractions:
        return sample_scenarios(key, data.pool_size, ranges)
    counts = pool_counts(fractions, data.pool_size)
    parts = [sample_scenarios(key, data.pool_size - sum(counts.values()), ranges)]
    for index, (name, count) in enumerate(counts.items()):
        draw_key = jax.random.fold_in(key, index + 1)
        parts.append(FAMILIES[name]().sample(draw_key, count, UNSEEN[name]))
    return concatenated([with_knot_leaves(part) for part in parts])


def family_sets(config: TuneConfig) -> FamilySets | None:
    """The run's `FamilySets`, under its torque limit; None with --family-size 0 or with
    --scenario (the families vary the paper's scenario, not an identified robot's)."""
    data = config.data
    if data.family_size == 0 or data.scenario is not None:
        return None
    key = jax.random.PRNGKey(data.seed + SEED_OFFSET)
    names, parts = {}, []
    for index, (name, rho) in enumerate(UNSEEN.items()):
        drawn = FAMILIES[name]().sample(jax.random.fold_in(key, index), data.family_size, rho)
        parts.append(with_knot_leaves(drawn))
        names[name] = [f"{name}_{i}" for i in range(data.family_size)]
    trained = set(mixture(data.train_families))
    return FamilySets(names, limited(config, concatenated(parts)), trained)
