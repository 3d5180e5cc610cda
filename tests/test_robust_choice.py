"""What --robust adversarial returns (`tuning.robust_choice`), and the paired search behind it."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from tuning.evaluation import METRICS
from tuning.harness import Best
from tuning.robust_choice import Check, choose, improvement
from tuning.selection import warning_lines
from wmrjax import CostConfig, Gains, Robust, Settings, gain_space
from wmrjax.search.scenario_space import paper_box
from wmrjax.search.worst_case import Attack, ascent_of_each, worst_of_each

SPACE = gain_space()
CHECK = Check(cost_rate=0.02, restarts=4, steps=40, seed=0)


def _archive_and_rows(candidates):
    """An archive of iterates 0, 5, 10, ... (θ: a distinct constant each) and evaluate:
    θ -> its row, from candidates: per iterate (the change of every held-out mean, or
    {metric: change} with 0 for the others; held-out scenarios diverged, of 2)."""
    archive, rows = [], {}
    for k, (change, diverged) in enumerate(candidates):
        theta = np.full(SPACE.size, 0.1 * k)
        archive.append(Best(5 * k, theta, 10.0 + k))
        changes = change if isinstance(change, dict) else dict.fromkeys(METRICS, change)
        per_scenario = {m: [1.0 + changes.get(m, 0.0)] * 2 for m in METRICS}
        per_scenario["diverged"] = [True] * diverged + [False] * (2 - diverged)
        rows[theta.tobytes()] = {"per_scenario": per_scenario, "heldout_diverged": diverged}
    return archive, lambda theta: rows[np.asarray(theta).tobytes()]


def _search_of(results):
    """A search that returns results[iteration] = (worst, diverged) of the candidates
    given, in order, and records which it was given."""
    asked = []

    def search(params):
        thetas = np.asarray(jax.vmap(SPACE.to_vector)(params))
        iterations = [int(round(t[0] / 0.1)) * 5 for t in thetas]
        asked.extend(iterations)
        worst, diverged = zip(*(results[i] for i in iterations), strict=True)
        return np.array(worst), np.array(diverged)

    return search, asked


def test_the_most_robust_iterate_within_its_cost_is_returned():
    # iteration: 0 the start, 5 robust but too costly on one mean (peak torque +1.5 %
    # at f = 0.5: 1 % allowed), 10 within its cost (f = 0.4: 0.8 % allowed), 15
    # diverges under attack, 20 costs more than even f = 1 allows (not attacked), 25 a
    # held-out divergence more, 30 no healthy rollout under attack, 35 no improvement
    archive, evaluate = _archive_and_rows(
        [(0.0, 0), ({"peak_torque": 0.015}, 0), (0.007, 0), (0.0, 0), (0.03, 0), (0.0, 1)]
        + [(0.0, 0), (-0.01, 0)]
    )
    results = {0: (0.1, True), 5: (0.05, False), 10: (0.06, False), 15: (0.01, True)}
    results |= {30: (-np.inf, False), 35: (0.1, False)}
    search, asked = _search_of(results)
    selection, theta = choose(archive, evaluate, SPACE, search, CHECK, final_iteration=35)
    assert sorted(asked) == [0, 5, 10, 15, 30, 35]
    verdicts = [row["verdict"] for row in selection["candidates"]]
    assert verdicts[2] == "qualifies" and verdicts.count("qualifies") == 1
    assert verdicts[1] == "nominal cost above 1.00 % (cost_rate × f): peak_torque +1.5 %"
    assert verdicts[3] == "the attack found a divergence"
    assert verdicts[4].startswith("not attacked")
    assert verdicts[5] == "more held-out scenarios diverge"
    assert verdicts[6] == "the attack found no healthy rollout"
    assert verdicts[7] == "no attacked improvement"
    assert selection["iteration"] == 10 and selection["returned"] == "iteration 10"
    assert not selection["fallback"]
    np.testing.assert_array_equal(theta, archive[2].theta)
    assert selection["candidates"][2]["improvement"] == pytest.approx(0.4)


def test_without_a_qualifying_iterate_the_initial_gains_come_back_with_the_reason():
    archive, evaluate = _archive_and_rows([(0.0, 0), (0.015, 0)])
    search, _ = _search_of({0: (0.1, False), 5: (0.05, False)})
    selection, theta = choose(archive, evaluate, SPACE, search, CHECK, 5)
    assert selection["fallback"] and selection["returned"] == "initial gains"
    np.testing.assert_array_equal(theta, archive[0].theta)
    assert "most robust, iteration 5" in selection["why"]
    assert "rms_torque +1.5 %" in selection["why"]
    (line,) = warning_lines("gradient", selection, {})
    assert "WARNING: --robust adversarial returns the initial gains" in line
    assert "status 3" in line
    # too costly to attack at all: the reason names the least costly iterate
    archive, evaluate = _archive_and_rows([(0.0, 0), (0.05, 0), (0.03, 0)])
    search, asked = _search_of({0: (0.1, False)})
    selection, _ = choose(archive, evaluate, SPACE, search, CHECK, 10)
    assert asked == [0] and selection["fallback"]
    assert "least nominal cost, iteration 10 (whole_error +3.0 %)" in selection["why"]


def test_the_final_iterate_is_named_so_and_a_divergent_start_gives_full_credit():
    # every attacked rollout of the initial gains diverged (w0 = -inf): f = 1, so that
    # 2 % on every mean is accepted
    archive, evaluate = _archive_and_rows([(0.0, 0), (0.019, 0)])
    search, _ = _search_of({0: (-np.inf, True), 5: (0.5, False)})
    selection, theta = choose(archive, evaluate, SPACE, search, CHECK, 5)
    assert selection["returned"] == "final" and not selection["fallback"]
    assert selection["candidates"][1]["improvement"] == 1.0
    np.testing.assert_array_equal(theta, archive[1].theta)


def test_the_improvement_is_the_share_of_the_initial_worst_case_removed():
    assert improvement(0.05, 0.1) == pytest.approx(0.5)
    assert improvement(0.05, -np.inf) == 1.0
    assert improvement(0.2, 0.1) == pytest.approx(-1.0)
    assert improvement(0.0, 0.0) == 0.0


@pytest.mark.slow
def test_the_paired_search_treats_every_parameter_set_alike():
    """worst_of_each: each parameter set's result is what a search of it alone finds
    (the others in the batch change nothing), and weak gains fare worse under it."""
    space = paper_box()
    settings = Settings(dt=5e-3, t_final=4.0, cost=CostConfig(error_start=1.0, settle=3.0))
    attack = Attack("ise", Robust(), None, settings)
    optimizer = optax.adam(0.2)
    step = ascent_of_each(attack, space, optimizer)
    weak = Gains.paper()._replace(lam=jnp.array([0.05, 0.05]), k=jnp.array([0.05, 0.05]))
    params = jax.tree.map(lambda *x: jnp.stack(x), Gains.paper(), Gains.paper(), weak)
    key = jax.random.PRNGKey(0)
    worst, diverged = worst_of_each(step, optimizer, space, params, key, 2, 3)
    alone = jax.tree.map(lambda x: x[2:], params)
    worst_alone, diverged_alone = worst_of_each(step, optimizer, space, alone, key, 2, 3)
    np.testing.assert_allclose(worst_alone, worst[2:], rtol=1e-12)
    assert diverged_alone[0] == diverged[2]
    assert worst[0] == worst[1] and diverged[0] == diverged[1]
    assert np.isfinite(worst[0]) and worst[0] > 0
    assert worst[2] > worst[0] or diverged[2]
    with pytest.raises(ValueError, match="restarts >= 1 and steps >= 1"):
        worst_of_each(step, optimizer, space, params, jax.random.PRNGKey(0), 0, 3)
