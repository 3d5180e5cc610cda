"""The tuning objective: per-scenario metrics, each normalised by the initial gains' value.

Every scenario is scored by the user-facing metrics of its rollout (`wmrjax.Costs`:
tracking in the transient, tracking under slip, the settled error, RMS and peak
torque, divergence). Each metric is divided by its value for the initial gains
on the same scenario, so that each term is 1 at the start whatever its units
and size, and the weights say how much a 1 % change of each is worth. The
batch objective mixes the mean over scenarios with the mean of the worst ones
(CVaR), so that no scenario is sacrificed for the mean, and adds a soft
penalty on every metric whose batch mean is not at least 1 % better than the
initial gains', so that a metric is not given up lightly for the others.
A stiffness term keeps the inner loop integrable at the rollout's step: past
RK4's limit the torque chatters at dt and the gradient follows the chatter.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax import Controller, Costs, ParamSpace, Scenario, Settings, rollout_batch
from wmrjax._infra.numerics import safe_sqrt
from wmrjax.sim.settings import described
from wmrjax.sim.stiffness import RK4_REAL_LIMIT


def reference_settings(settings: Settings) -> Settings:
    """The settings of the references (the initial gains' `Costs`): dt/4.

    At the tuner's dt the initial gains can chatter (`Costs.stiffness` past RK4's
    limit), which inflates their torque, and a tuned rollout that merely stopped
    chattering would look better than it is. Converged references count real
    changes only, and are the "before" of the report's dt/4 check. How often and
    by how much at the defaults: docs/tuner.md, "What it optimises".
    """
    return settings.replace(dt=settings.dt / 4)


class Weights(NamedTuple):
    """Weights of the normalised terms of one scenario's score, and of the worst scenarios.

    The approach (transient) and the RMS torque pull against each other, so both
    weigh most. `no_worse` makes "no metric worse than the initial gains" a soft
    constraint: at 30, each 1 % by which a metric's batch mean falls short of 1 %
    better than the start costs 0.3 more, as much as 12 % of tracking under slip
    (at 2.5) is worth. `stiffness` keeps the gains integrable at the rollout's step
    (and a digital controller at that period stable): at 0.3, a scenario at RK4's
    limit costs 0.3. Under a torque limit `tuning.optimize` weighs it 1
    (`STIFFNESS_UNDER_LIMIT`). Why these defaults, with the runs that chose them:
    docs/tuner.md, "What it optimises".

    Attributes:
        transient: ∫‖e‖²dt before `CostConfig.error_start` (the approach to the target).
        tracking: ∫‖e‖²dt from error_start on (tracking under slip).
        settled: max ‖e‖ from `CostConfig.settle` on.
        rms_torque: RMS ‖τ‖.
        peak_torque: max |τ_R|, |τ_L|.
        divergence: per unit of (barrier + horizon lost) / t_final: a rollout
            that diverges at once scores this much more; not normalised (it is 0
            for healthy initial gains).
        worst: the share of the batch objective given to the mean of the worst
            scenarios (CVaR); 0 for the plain mean.
        worst_fraction: the fraction of the batch that counts as the worst.
        no_worse: per unit of each metric's batch mean term above 1 - WORSE_MARGIN,
            i.e. less than 1 % better than the initial gains' (`worse_penalty`);
            0 for none.
        stiffness: per unit of the stiffness term (`Terms`): 0 up to
            STIFFNESS_FROM, 1 at RK4's limit; not normalised.
    """

    transient: float = 3.0
    tracking: float = 2.5
    settled: float = 1.0
    rms_torque: float = 3.5
    peak_torque: float = 2.0
    divergence: float = 20.0
    worst: float = 0.5
    worst_fraction: float = 0.25
    no_worse: float = 30.0
    stiffness: float = 0.3


# the stiffness weight of runs under a torque limit, where 0.3 let tuned gains chatter
# at 1 ms: docs/model.md, "Under torque limits"
STIFFNESS_UNDER_LIMIT = 1.0


class Floors(NamedTuple):
    """Smallest denominators of the normalised terms: a metric near 0 at the initial
    gains (no slip: no tracking error) is compared with this instead of noise.

    Attributes:
        error: m²·s, for both ∫‖e‖²dt terms.
        settled: m.
        torque: N·m.
    """

    error: float = 1e-3
    settled: float = 5e-3
    torque: float = 1.0


class Terms(NamedTuple):
    """Per-scenario normalised terms: 1 where the metric equals its reference (see `Weights`).

    Attributes:
        transient: transient_error / its reference.
        tracking: error / its reference.
        settled: max_error_settled / its reference.
        rms_torque: rms_torque / its reference.
        peak_torque: peak_torque / its reference.
        divergence: (barrier + t_final - t_end) / t_final.
        stiffness: max(0, Costs.stiffness - STIFFNESS_FROM) / (RK4_REAL_LIMIT -
            STIFFNESS_FROM): 0 well inside RK4's limit, 1 at it.
    """

    transient: Array
    tracking: Array
    settled: Array
    rms_torque: Array
    peak_torque: Array
    divergence: Array
    stiffness: Array


# the stiffness term counts from this `Costs.stiffness` on: a cushion below RK4's limit
STIFFNESS_FROM = 2.4


def normalised_terms(costs: Costs, reference: Costs, t_final: float, floors: Floors) -> Terms:
    """`Terms` of `costs` against `reference` (the initial gains on the same scenarios).

    A settled error that is undefined (the rollout diverged before `settle`)
    counts as its reference: the divergence term charges that rollout instead.
    Where the reference itself diverged, its integrals and maxima cover a
    shorter window and are no yardstick (a rollout that tracks the whole run
    would score its ∫‖e‖² from 3 s against a floor): the five metric terms are
    1 there, and the divergence term alone scores the scenario, so saving it
    pays `Weights.divergence` × the share of the horizon saved.
    """

    def ratio(value, ref, floor):
        return value / jnp.maximum(ref, floor)

    def metric(term):  # neutral where the reference diverged
        return jnp.where(reference.diverged, 1.0, term)

    settled = jnp.where(jnp.isfinite(costs.max_error_settled), costs.max_error_settled, 0.0)
    settled_ref = jnp.where(
        jnp.isfinite(reference.max_error_settled), reference.max_error_settled, floors.settled
    )
    settled_term = ratio(settled, settled_ref, floors.settled)
    torque_ref = jnp.maximum(reference.torque, floors.torque**2 * t_final)
    return Terms(
        transient=metric(ratio(costs.transient_error, reference.transient_error, floors.error)),
        tracking=metric(ratio(costs.error, reference.error, floors.error)),
        settled=metric(jnp.where(jnp.isfinite(costs.max_error_settled), settled_term, 1.0)),
        rms_torque=metric(safe_sqrt(costs.torque / torque_ref)),
        peak_torque=metric(ratio(costs.peak_torque, reference.peak_torque, floors.torque)),
        divergence=(costs.barrier + t_final - costs.t_end) / t_final,
        stiffness=jax.nn.relu(costs.stiffness - STIFFNESS_FROM) / (RK4_REAL_LIMIT - STIFFNESS_FROM),
    )


def scenario_scores(terms: Terms, weights: Weights) -> Array:
    """Weighted sum of the terms of each scenario: the weights' sum at the reference."""
    return sum(getattr(weights, name) * value for name, value in terms._asdict().items())


def batch_objective(scores: Array, weights: Weights) -> Array:
    """(1 - worst)·mean + worst·(mean of the ceil(worst_fraction·n) highest scores)."""
    n = scores.shape[0]
    k = max(1, min(n, int(-(-weights.worst_fraction * n // 1))))
    worst = jnp.mean(jax.lax.top_k(scores, k)[0])
    return (1 - weights.worst) * jnp.mean(scores) + weights.worst * worst


METRIC_TERMS = ("transient", "tracking", "settled", "rms_torque", "peak_torque")
# the penalty counts from a batch mean of 1 - WORSE_MARGIN: a cushion for held-out
# scenarios, and a kink away from the start, where every mean is 1 up to rounding
WORSE_MARGIN = 0.01


def worse_penalty(terms: Terms) -> Array:
    """Σ over the five metrics of max(0, batch mean of its term - (1 - WORSE_MARGIN)):
    how far they fall short of WORSE_MARGIN better than the initial gains, on
    average; 0 once every one is that much better (divergence has its own term)."""
    return sum(
        jax.nn.relu(jnp.mean(getattr(terms, name)) - (1.0 - WORSE_MARGIN)) for name in METRIC_TERMS
    )


def batch_costs(params, scenarios: Scenario, controller: Controller, settings: Settings) -> Costs:
    """Per-scenario `Costs` (leading axis = batch) of `controller` with parameters
    `params`, rolled out with `settings`, the batch split over all devices."""
    return rollout_batch(controller, params, scenarios, settings).costs


class Batch(NamedTuple):
    """A batch to score: scenarios and the initial gains' `Costs` on them (the normalisers);
    index: their places in the training pool (for robust tuning's warm starts), if any."""

    scenarios: Scenario
    reference: Costs
    index: Array | None = None


class Objective(NamedTuple):
    """What the tuners minimise, with everything it needs but the parameters and the batch.

    Attributes:
        controller: the `wmrjax.Controller` tuned.
        settings: how every rollout of the run is made, a `wmrjax.Settings` (plant,
            saturation, dt, t_final, and the `CostConfig` that scores it).
        weights: `Weights`.
        floors: `Floors`.
        space: the parameters' space; the tuners search its coordinates θ.
    """

    controller: Controller
    settings: Settings
    weights: Weights
    floors: Floors
    space: ParamSpace

    def describe_rollouts(self) -> dict:
        """The rollouts' settings as JSON-able values, as a run records them: dt, t_final,
        the controller, plant and saturation, each object as its class name and fields."""
        settings = self.settings.describe()
        return {
            "dt": settings["dt"],
            "t_final": settings["t_final"],
            "controller": described(self.controller),
            "plant": settings["plant"],
            "saturation": settings["saturation"],
        }


def objective_value(costs: Costs, reference: Costs, objective: Objective):
    """(batch objective, per-scenario Terms) of a batch's `Costs` against its reference:
    `batch_objective` of the scores plus `Weights.no_worse` × `worse_penalty`."""
    terms = normalised_terms(costs, reference, objective.settings.t_final, objective.floors)
    weights = objective.weights
    loss = batch_objective(scenario_scores(terms, weights), weights)
    return loss + weights.no_worse * worse_penalty(terms), terms


def batch_loss(theta: Array, scenarios: Scenario, reference: Costs, objective: Objective):
    """(batch objective, (per-scenario Terms, Costs)) at θ, the coordinates of `objective.space`.

    reference: the initial parameters' `Costs` on the same scenarios.
    """
    params = objective.space.to_params(theta)
    costs = batch_costs(params, scenarios, objective.controller, objective.settings)
    loss, terms = objective_value(costs, reference, objective)
    return loss, (terms, costs)


def candidates_loss(objective: Objective):
    """A jitted (thetas (k, size), batch) -> (losses (k,), diverged scenarios (k,)): every
    candidate's `batch_loss` on one `Batch`, in one call vmapped over the candidates (the
    black-box tuners' population, `tuning.cmaes`, `tuning.bayesian`)."""

    @jax.jit
    def losses(thetas, batch: Batch):
        def loss(theta):
            return batch_loss(theta, batch.scenarios, batch.reference, objective)

        values, (_, costs) = jax.vmap(loss)(thetas)
        return values, jnp.sum(costs.diverged, axis=1)

    return losses
