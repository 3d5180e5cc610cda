"""Robust tuning (`--robust adversarial`): the adversary, and a tiny run end to end."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tuning import optimize
from tuning.adversary import (
    attack,
    attacked,
    robust_weights,
    slip_adversary,
    starting_points,
)
from tuning.config import TuneConfig
from tuning.objective import (
    Batch,
    Floors,
    Objective,
    Weights,
    batch_costs,
    normalised_terms,
    scenario_scores,
)
from wmrjax import CostConfig, Gains, Robust, SampleRanges, Settings, gain_space, sample_scenarios
from wmrjax.model.scenario import slip_at

TINY = [  # a run of seconds: 2 scenarios a step, 2.5 s rollouts
    *("--batch-size", "2", "--pool-size", "4", "--heldout-size", "1", "--family-size", "0"),
    *("--t-final", "2.5", "--error-start", "1.0", "--eval-every", "2"),
    *("--no-plots", "--no-compile-cache"),
]


def test_adversarial_needs_the_gradient_tuner():
    with pytest.raises(ValueError, match="--robust adversarial needs --method gradient"):
        TuneConfig(robust="adversarial", method="cmaes").checked()
    with pytest.raises(ValueError, match="--adversary-share"):
        TuneConfig.of(robust="adversarial", adversary_share=1.5).checked()


@pytest.mark.slow
def test_the_attack_raises_every_score_within_the_box():
    pool = sample_scenarios(jax.random.PRNGKey(0), 3)
    pool = pool._replace(slip=pool.slip._replace(t_on=jnp.full(3, 0.5)))  # on inside 3 s
    adversary = slip_adversary(pool, SampleRanges(), steps=3, step_size=0.1)
    cost = CostConfig(error_start=1.0, settle=2.0)
    settings = Settings(dt=5e-3, t_final=3.0, cost=cost)
    objective = Objective(Robust(), settings, Weights(), Floors(), gain_space())
    reference = batch_costs(Gains.paper(), pool, Robust(), settings)
    batch = Batch(pool, reference)
    points0 = starting_points(adversary, pool)
    theta = objective.space.to_vector(Gains.paper())
    moved = np.asarray(jax.jit(lambda p: attack(theta, batch, p, objective, adversary))(points0))

    def scores(points):
        costs = batch_costs(Gains.paper(), attacked(adversary, points, pool), Robust(), settings)
        terms = normalised_terms(costs, reference, settings.t_final, objective.floors)
        return np.asarray(scenario_scores(terms, robust_weights(objective.weights)))

    low, high = adversary.space.box()
    assert np.all((moved >= low - 1e-12) & (moved <= high + 1e-12))
    assert np.all(scores(moved) > scores(points0))


@pytest.mark.slow
def test_a_tiny_adversarial_run_writes_its_result(tmp_path):
    out = tmp_path / "robust"
    check = ("--adversary-check-restarts", "2", "--adversary-check-steps", "2")
    args = [*TINY, *check, "--iterations", "2", "--robust", "adversarial", "--out", str(out)]
    result = optimize.main(args)
    saved = json.loads((out / "config.json").read_text())
    assert saved["robust"] == "adversarial" and saved["adversary_steps"] == 2
    assert saved["adversary_cost_rate"] == 0.02 and saved["adversary_check_steps"] == 2
    run = result["methods"]["gradient"]
    assert run["rollouts"] == 2 * 2 * 4  # iterations × batch × (2 + ascent steps)
    assert np.isfinite(run["heldout_loss_after"])
    selection = run["selection"]  # tuning.robust_choice's, over iterations 0 and 2
    assert [row["iteration"] for row in selection["candidates"]] == [0, 2]
    assert selection["candidates"][0]["attacked"]
    assert selection["fallback"] == result["worse_than_start"]
    assert selection["fallback"] == (selection["returned"] == "initial gains")
    if selection["fallback"]:
        assert run["final_gains"] == result["initial_gains"]
    assert (out / "gains_final.json").exists() == (selection["returned"] != "final")


def test_the_attack_starts_at_the_drawn_scenarios():
    pool = sample_scenarios(jax.random.PRNGKey(2), 16)
    adversary = slip_adversary(pool, SampleRanges())
    start = attacked(adversary, starting_points(adversary, pool), pool)
    times = jnp.linspace(0.0, 20.0, 41)

    def slips(batch):
        return jax.vmap(lambda sc: jax.vmap(lambda t: slip_at(sc.slip, t)[0])(times))(batch)

    np.testing.assert_allclose(slips(start), slips(pool), atol=1e-12)
