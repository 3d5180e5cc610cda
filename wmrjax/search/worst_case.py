"""Worst-case search: the scenarios of a `ScenarioSpace` that break a fixed controller.

Three searches over the same box and the same attack, counted in rollouts:
projected gradient ascent with restarts (vmapped over the restarts), uniform
random search, and CMA-ES. An `Attack` scores a rollout by one user-facing
objective (`OBJECTIVES`): its `value` (the metric; +inf for a diverged rollout,
the worst there is) and a differentiable `surrogate` that the gradient ascends
(the metric plus a charge per second at the |ζ1| barrier or lost to divergence,
so that the ascent is drawn across the edge of divergence rather than stopped
by it). "Diverges" is no objective of its own: every search also reports when it
first found a divergence (a value of +inf).
"""

import functools
import math
import time
from typing import NamedTuple

import cma
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array

from wmrjax._infra.devices import map_chunks, over_devices, replicate, replicated
from wmrjax._infra.numerics import worst_index
from wmrjax.control.protocol import Controller
from wmrjax.search.scenario_space import ScenarioSpace
from wmrjax.sim.costs import CostConfig, Costs
from wmrjax.sim.rollout import rollout, rollout_batch
from wmrjax.sim.settings import Settings

# objective: (the Costs field it reads, the surrogate's charge per second at the barrier
# or lost to divergence, in the field's units per s: the worst of a healthy second)
OBJECTIVES = {
    "ise": ("error", 400.0),  # m²·s, ∫‖e‖²dt from CostConfig.error_start (ISE₃ from 3 s)
    "max_error": ("max_error_settled", 20.0),  # m, max ‖e‖ from CostConfig.settle
    "peak_torque": ("peak_torque", 1000.0),  # N·m, max |τ_R|, |τ_L|
}


class Attack(NamedTuple):
    """What a search maximises: `objective` of the rollouts of a fixed controller.

    Attributes:
        objective: a key of `OBJECTIVES`.
        controller: the `wmrjax.Controller` attacked.
        params: its parameters (fixed).
        settings: how every rollout runs, a `wmrjax.Settings` (default 12 s at 1 ms,
            ISE from 3 s); its cost's error_start and settle say where ISE and
            max ‖e‖ count from.
    """

    objective: str
    controller: Controller
    params: object
    settings: Settings = Settings(t_final=12.0, cost=CostConfig(error_start=3.0))


def attack_scores(costs: Costs, attack: Attack) -> tuple[Array, Array]:
    """(value, surrogate) of each rollout's `Costs`: value = the metric, +inf where it
    diverged; surrogate = the metric (0 where undefined) + charge·(barrier + lost s)."""
    if attack.objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {sorted(OBJECTIVES)}, got {attack.objective!r}")
    field, charge = OBJECTIVES[attack.objective]
    metric = getattr(costs, field)
    defined = jnp.where(jnp.isfinite(metric), metric, 0.0)
    surrogate = defined + charge * (costs.barrier + attack.settings.t_final - costs.t_end)
    value = jnp.where(costs.diverged, jnp.inf, metric)
    return value, surrogate


def scored(attack: Attack, scenarios) -> tuple[Array, Array, Array]:
    """(value, surrogate, diverged), each (n,), of the attack's rollouts of a batch of n
    scenarios (`attack_scores`)."""
    costs = rollout_batch(attack.controller, attack.params, scenarios, attack.settings).costs
    value, surrogate = attack_scores(costs, attack)
    return value, surrogate, costs.diverged


def _scores(attack: Attack, space: ScenarioSpace):
    """thetas (n, size) -> `scored` of their scenarios."""
    return lambda thetas: scored(attack, jax.vmap(space.scenario)(thetas))


def evaluator(attack: Attack, space: ScenarioSpace):
    """thetas (n, size) -> (value (n,), diverged (n,)), jitted."""
    scores = _scores(attack, space)

    @jax.jit
    def evaluate(thetas):
        value, _, diverged = scores(thetas)
        return value, diverged

    return evaluate


def projected_ascent(score, optimizer, project):
    """One projected step up `score`: (theta, opt_state) -> (theta, opt_state, aux).

    score: theta -> (a scalar to raise, aux), differentiated in reverse mode; a
    non-finite entry of its gradient (NaN, ±inf) is taken as 0, so that it moves
    nothing. optimizer: an optax transformation, given the negated gradient (optax
    descends); project: theta -> theta in the box (`ParamSpace.project`). aux is that
    at the theta before the step.
    """

    def step(theta, opt_state):
        (_, aux), grad = jax.value_and_grad(score, has_aux=True)(theta)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
        updates, opt_state = optimizer.update(-grad, opt_state, theta)
        return project(optax.apply_updates(theta, updates)), opt_state, aux

    return step


def ascent_step(attack: Attack, space: ScenarioSpace, optimizer):
    """(thetas, opt_state) -> (thetas, opt_state, value, diverged): one projected step
    up the surrogate (`projected_ascent`), each row of thetas (n, size) its own
    restart; value and diverged are those at the thetas before the step. Jitted, its
    outputs replicated over the devices: from `ascent_start`'s points, every step runs the
    one compiled program."""

    return surrogate_step(_scores(attack, space), optimizer, space.project)


def surrogate_step(scores, optimizer, project):
    """(thetas, opt_state, *args) -> (thetas, opt_state, value, diverged): one projected
    step up the summed surrogate of scores(thetas, *args) -> (value, surrogate, diverged)
    (`projected_ascent`); value and diverged at the thetas before the step. Jitted, its
    outputs replicated over the devices (start from `ascent_start`)."""

    @functools.partial(jax.jit, out_shardings=replicated())
    def step(thetas, opt_state, *args):
        def total(thetas):
            value, surrogate, diverged = scores(thetas, *args)
            return jnp.sum(surrogate), (value, diverged)

        ascend = projected_ascent(total, optimizer, project)
        thetas, opt_state, (value, diverged) = ascend(thetas, opt_state)
        return thetas, opt_state, value, diverged

    return step


def _costs_of_each(attack: Attack, space: ScenarioSpace, params, thetas: Array) -> Costs:
    """Costs (m, r) of m parameter sets (params: a leading axis m on every leaf), each
    rolled out at its own r points thetas (m, r, size)."""
    m, r, size = thetas.shape
    repeated = jax.tree.map(lambda p: jnp.repeat(p, r, axis=0), params)
    scenarios = jax.vmap(space.scenario)(thetas.reshape(m * r, size))
    one = functools.partial(rollout, attack.controller, settings=attack.settings)
    costs = over_devices(lambda batch: jax.vmap(one)(*batch).costs, (repeated, scenarios))
    return jax.tree.map(lambda x: x.reshape(m, r), costs)


def ascent_of_each(attack: Attack, space: ScenarioSpace, optimizer):
    """(params, thetas, opt_state) -> (thetas, opt_state, value, diverged): `ascent_step`
    for m parameter sets at once (params: a leading axis m on every leaf; thetas
    (m, r, size): r restarts each; value, diverged (m, r)), the parameters an argument
    (`attack.params` is not read), so that one compile serves any parameter sets. Jitted,
    its outputs replicated, as `ascent_step`'s."""

    @functools.partial(jax.jit, out_shardings=replicated())
    def step(params, thetas, opt_state):
        def total(thetas):
            costs = _costs_of_each(attack, space, params, thetas)
            value, surrogate = attack_scores(costs, attack)
            return jnp.sum(surrogate), (value, costs.diverged)

        ascend = projected_ascent(total, optimizer, space.project)
        thetas, opt_state, (value, diverged) = ascend(thetas, opt_state)
        return thetas, opt_state, value, diverged

    return step


def ascent_start(optimizer, thetas):
    """(thetas, optimizer.init(thetas)) replicated over the devices, where an ascent step
    puts its outputs: every step, the first too, runs the one compiled program. Start a
    loop of your own over `ascent_step` or `ascent_of_each` from it."""
    return replicate((thetas, optimizer.init(thetas)))


def worst_of_each(step, optimizer, space: ScenarioSpace, params, key: Array, restarts, steps):
    """(worst (m,), diverged (m,)) of the same search against m parameter sets (a paired
    comparison): from the same `restarts` uniform points for every set, `steps`
    projected steps of `ascent_of_each`'s `step`, each set's points moving up its own
    rollouts. worst: per parameter set, the largest value found at the points visited
    whose rollout did not diverge (-inf if none; a NaN value is skipped); diverged:
    whether any diverged."""
    if restarts < 1 or steps < 1:
        raise ValueError(f"need restarts >= 1 and steps >= 1, got {restarts} and {steps}")
    m = jax.tree.leaves(params)[0].shape[0]
    thetas = jnp.broadcast_to(space.sample(key, restarts), (m, restarts, space.size))
    thetas, opt_state = ascent_start(optimizer, thetas)
    worst, diverged = np.full(m, -np.inf), np.zeros(m, dtype=bool)
    for _ in range(steps):
        thetas, opt_state, value, lost = step(params, thetas, opt_state)
        value, lost = np.asarray(value), np.asarray(lost)
        healthy = np.where(lost | np.isnan(value), -np.inf, value)
        worst = np.maximum(worst, healthy.max(axis=1))
        diverged |= lost.any(axis=1)
    return worst, diverged


class SearchResult(NamedTuple):
    """A search's rollouts in the order it ran them.

    Attributes:
        values: (n,) the attack's value of each rollout (+inf: diverged).
        diverged: (n,) bool.
        rollouts: (n,) the rollouts spent when each was known (a value-and-gradient
            counts as `cost_ratio` rollouts).
        thetas: (n, size) the points.
        wall_s: s, the search's wall time, compilation excluded.
    """

    values: np.ndarray
    diverged: np.ndarray
    rollouts: np.ndarray
    thetas: np.ndarray
    wall_s: float

    def worst(self) -> int:
        """Index of the worst point found: a divergence if any, else the largest value
        (`wmrjax._infra.numerics.worst_index`: a NaN is skipped; 0 if every value is NaN)."""
        index = worst_index(np.where(self.diverged, np.inf, self.values))
        return 0 if index is None else index

    def rollouts_to(self, threshold: float) -> float | None:
        """Rollouts spent when a value first reached threshold (inf: any divergence);
        None if none did."""
        hit = np.nonzero(self.values >= threshold)[0]
        return float(self.rollouts[hit[0]]) if hit.size else None


def random_search(evaluate, space: ScenarioSpace, key: Array, budget: int, chunk: int = 256):
    """`budget` points uniform in the box, evaluated at most `chunk` at a time, in chunks
    of one size (`wmrjax._infra.devices.map_chunks`: `chunk_size(budget, chunk)` points, the
    last padded), so that a jitted `evaluate` compiles once."""
    thetas = np.asarray(space.sample(key, budget))
    started = time.perf_counter()
    values, diverged = map_chunks(evaluate, thetas, chunk)
    rollouts = np.arange(1, budget + 1, dtype=float)
    wall = time.perf_counter() - started
    return SearchResult(values, diverged, rollouts, thetas, wall)


def gradient_search(
    step, optimizer, space: ScenarioSpace, key: Array, budget: float, restarts: int, cost_ratio
):
    """Projected Adam ascent from `restarts` uniform points, vmapped over them, for as
    many steps as `budget` rollouts buy (a step costs restarts × cost_ratio; never more:
    `affordable_restarts` says how many restarts a budget buys one step of).

    Raises:
        ValueError: if the budget buys no step (or restarts < 1, or cost_ratio is not a
            finite positive number).
    """
    _check_step_cost(restarts, cost_ratio)
    steps = int(budget // (restarts * cost_ratio))
    if steps < 1:
        raise ValueError(
            f"a budget of {budget:g} rollouts buys no ascent step of {restarts} restarts at "
            f"{cost_ratio:.3g} rollouts per restart's value-and-gradient: raise the budget or "
            "lower the restarts"
        )
    thetas = space.sample(key, restarts)
    thetas, opt_state = ascent_start(optimizer, thetas)
    started, rows = time.perf_counter(), []
    for k in range(steps):
        before = np.asarray(thetas)
        thetas, opt_state, value, diverged = step(thetas, opt_state)
        rows.append((before, np.asarray(value), np.asarray(diverged), (k + 1) * cost_ratio))
    wall = time.perf_counter() - started
    return SearchResult(
        values=np.concatenate([r[1] for r in rows]),
        diverged=np.concatenate([r[2] for r in rows]),
        rollouts=np.concatenate([np.full(restarts, r[3] * restarts) for r in rows]),
        thetas=np.concatenate([r[0] for r in rows]),
        wall_s=wall,
    )


def affordable_restarts(budget: float, restarts: int, cost_ratio: float) -> int:
    """The most restarts, up to `restarts`, of which `budget` rollouts buy one ascent step
    at `cost_ratio` rollouts per value-and-gradient (0: not even one)."""
    _check_step_cost(restarts, cost_ratio)
    return min(restarts, int(budget // cost_ratio))


def _check_step_cost(restarts: int, cost_ratio: float) -> None:
    if restarts < 1 or not (math.isfinite(cost_ratio) and cost_ratio > 0):
        raise ValueError(
            f"need restarts >= 1 and a finite cost_ratio > 0, got {restarts} and {cost_ratio}"
        )


def cmaes_search(
    evaluate, space: ScenarioSpace, seed: int, budget: int, popsize: int = 16, sigma0=0.3
):
    """CMA-ES in the box scaled to [0, 1] per entry, from a uniform start, for as many
    whole generations of `popsize` as `budget` rollouts buy; a diverged rollout ranks as
    the worst (+inf). ValueError if the budget buys no generation."""
    if budget < popsize:
        raise ValueError(f"a budget of {budget} rollouts buys no generation of {popsize}")
    low, high = space.box()
    rng = np.random.default_rng(seed)
    options = {"bounds": [0.0, 1.0], "popsize": popsize, "seed": seed + 1, "verbose": -9}
    es = cma.CMAEvolutionStrategy(rng.uniform(size=space.size), sigma0, options)
    started, values, diverged, thetas = time.perf_counter(), [], [], []
    while (len(values) + 1) * popsize <= budget:
        units = np.asarray(es.ask())
        theta = low + units * (high - low)
        value, div = (np.asarray(x) for x in evaluate(jnp.asarray(theta)))
        es.tell(list(units), list(-np.nan_to_num(value, posinf=1e300)))  # cma minimises
        values.append(value)
        diverged.append(div)
        thetas.append(theta)
    n = len(values) * popsize
    return SearchResult(
        values=np.concatenate(values),
        diverged=np.concatenate(diverged),
        rollouts=np.arange(1, n + 1, dtype=float),
        thetas=np.concatenate(thetas),
        wall_s=time.perf_counter() - started,
    )


def gradient_cost_ratio(evaluate, step, optimizer, space, key, restarts: int, repeats=3):
    """Wall time of one ascent step over that of evaluating as many points, both compiled
    here (a search then times no compilation): how many rollouts a value-and-gradient
    costs."""
    thetas = space.sample(key, restarts)
    thetas, opt_state = ascent_start(optimizer, thetas)
    jax.block_until_ready(evaluate(thetas))
    thetas, opt_state, *_ = jax.block_until_ready(step(thetas, opt_state))

    def best_of(fn):
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            jax.block_until_ready(fn())
            times.append(time.perf_counter() - started)
        return min(times)

    return best_of(lambda: step(thetas, opt_state)) / best_of(lambda: evaluate(thetas))
