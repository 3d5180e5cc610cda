"""Held-out evaluation: a fixed batch plus the paper's scenario, for either controller."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from tuning.objective import Horizon, batch_costs
from tuning.params import to_gains
from wmrjax import (
    CostConfig,
    Gains,
    SampleRanges,
    Scenario,
    paper_scenario,
    sample_scenarios,
    simulate,
    trajectory_metrics,
)


def heldout_batch(seed: int, n: int, ranges: SampleRanges = SampleRanges()) -> Scenario:
    """n scenarios drawn from `ranges` (seed) with `paper_scenario()` appended last."""
    sampled = sample_scenarios(jax.random.PRNGKey(seed), n, ranges)
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]]), sampled, paper_scenario())


@functools.partial(jax.jit, static_argnames=("horizon", "controller"))
def _costs(gains, scenarios, cost, horizon, controller):
    return batch_costs(gains, scenarios, cost, horizon, controller)


def _mean_of_defined(values: np.ndarray) -> float:
    """Mean over the scenarios whose value is defined (an RMS over an empty window is NaN)."""
    defined = values[np.isfinite(values)]
    return float(defined.mean()) if defined.size else float("nan")


def evaluate(
    gains: Gains, heldout: Scenario, cost: CostConfig, horizon: Horizon, controller: str = "robust"
) -> dict:
    """Losses on the held-out batch (all but the last entry) and the paper scenario (last).

    Errors and torques are RMS values over each rollout's healthy window (its
    whole horizon unless it diverged), averaged over the rollouts where that
    window is not empty; the loss charges the horizon lost.
    """
    costs = jax.tree.map(np.asarray, _costs(gains, heldout, cost, horizon, controller))
    return {
        "heldout_loss": float(costs.loss[:-1].mean()),
        "heldout_error": float(costs.error[:-1].mean()),
        "heldout_rms_error": _mean_of_defined(costs.rms_error[:-1]),
        "heldout_rms_torque": _mean_of_defined(costs.rms_torque[:-1]),
        "heldout_diverged": int(costs.diverged[:-1].sum()),
        "paper_loss": float(costs.loss[-1]),
        "paper_error": float(costs.error[-1]),
        "paper_rms_error": float(costs.rms_error[-1]),
        "paper_rms_torque": float(costs.rms_torque[-1]),
        "paper_diverged": bool(costs.diverged[-1]),
        "per_scenario_loss": [float(x) for x in costs.loss[:-1]],
        "per_scenario_diverged": [bool(x) for x in costs.diverged[:-1]],
    }


def evaluate_theta(theta, heldout, cost, horizon) -> dict:
    """`evaluate` of the robust controller at log-parameters theta."""
    return evaluate(to_gains(theta), heldout, cost, horizon)


def paper_run(gains: Gains, dt: float, t_final: float = 20.0, settle: float = 10.0):
    """The paper scenario over t_final s with the robust controller, and max ‖e‖ after settle s.

    The maximum is NaN if the rollout diverged before `settle`.
    """
    traj = simulate(gains, paper_scenario(), dt=dt, t_final=t_final)
    return traj, float(trajectory_metrics(traj, settle).max_error_settled)
