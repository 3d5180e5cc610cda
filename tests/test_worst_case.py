"""Scenario spaces, slip knots, and the worst-case searches."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from wmrjax import (
    CostConfig,
    Gains,
    ParamSpace,
    Robust,
    Settings,
    paper_scenario,
    rollout,
    with_knots,
)
from wmrjax.model.checks import check_scenario
from wmrjax.model.scenario import slip_at
from wmrjax.params.space import Real
from wmrjax.registry import SPACES
from wmrjax.search.scenario_space import SLIP_BOX, ScenarioSpace, knot_box, paper_box
from wmrjax.search.worst_case import (
    Attack,
    SearchResult,
    affordable_restarts,
    ascent_step,
    attack_scores,
    cmaes_search,
    evaluator,
    gradient_search,
    projected_ascent,
    random_search,
)

SHORT = Settings(dt=5e-3, t_final=3.0, cost=CostConfig(error_start=1.0))


def test_paper_box_holds_the_papers_slips():
    space = paper_box()
    assert space.size == 12
    low, high = space.box()
    origin = np.asarray(space.origin())
    assert np.all((low <= origin) & (origin <= high))
    scenario = space.scenario(space.origin())  # η̇'s frequency clipped to 0.2: its amp is 0
    for t in np.linspace(0.0, 12.0, 25):
        ours, papers = slip_at(scenario.slip, t), slip_at(paper_scenario().slip, t)
        np.testing.assert_allclose(np.stack(ours), np.stack(papers), rtol=1e-14, atol=1e-14)


def test_scenario_sets_only_the_free_leaves():
    space = paper_box()
    theta = space.project(space.origin() + 10.0)  # every entry at its upper bound
    scenario = space.scenario(theta)
    np.testing.assert_allclose(scenario.slip.amp, 2.0)
    np.testing.assert_allclose(scenario.slip.phase, math.pi)
    np.testing.assert_array_equal(scenario.disturbance.bias, paper_scenario().disturbance.bias)
    np.testing.assert_array_equal(space.coordinates(scenario), theta)


def test_unknown_leaf_and_infinite_box_are_refused():
    with pytest.raises(ValueError, match="no scenario leaves"):
        ScenarioSpace(paper_scenario(), {"slip.amplitude": Real(-1, 1)})
    with pytest.raises(ValueError, match="with_knots"):
        ScenarioSpace(paper_scenario(), {"slip.knots": Real(-1, 1)})
    with pytest.raises(ValueError, match="finite"):
        ScenarioSpace(paper_scenario(), {"slip.amp": Real()})


def test_samples_are_uniform_in_the_box():
    space = paper_box()
    thetas = np.asarray(space.sample(jax.random.PRNGKey(0), 4000))
    low, high = space.box()
    assert np.all((thetas >= low) & (thetas <= high))
    assert np.all(np.abs(thetas.mean(axis=0) - (low + high) / 2) < 0.05 * (high - low))


def test_every_named_space_builds_a_valid_scenario():
    for name, make in SPACES.items():
        space = make()
        scenario = space.scenario(space.sample(jax.random.PRNGKey(1), 1)[0])
        check_scenario(scenario)
        assert len(space.names()) == space.size, name


def test_knots_are_c1_and_their_rate_is_exact():
    values = jnp.array([[0.0, 1.0, -0.5], [2.0, 0.0, 0.5], [-1.0, 1.0, 0.0]])
    slip = with_knots(paper_scenario(), 3, 0.5, values).slip._replace(
        amp=jnp.zeros(3), bias=jnp.zeros(3)
    )
    for i, t in enumerate((0.0, 0.5, 1.0)):  # at the knots: the values, flat
        vel, acc = slip_at(slip, jnp.asarray(t))
        np.testing.assert_allclose(vel, values[i], atol=1e-12)
        np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    vel, acc = slip_at(slip, jnp.asarray(3.0))  # after the last knot: held
    np.testing.assert_allclose(vel, values[-1])
    for t in (0.13, 0.61, 0.9):  # the rate is the derivative of the value
        numeric = jax.jacfwd(lambda s: slip_at(slip, s)[0])(jnp.asarray(t))
        np.testing.assert_allclose(slip_at(slip, jnp.asarray(t))[1], numeric, rtol=1e-10)


@pytest.mark.slow
def test_knot_scenario_is_differentiable_and_checked():
    space = knot_box(count=4, step=1.0)
    attack = Attack("ise", Robust(), Gains.paper(), SHORT)

    def ise(theta):
        return rollout(Robust(), Gains.paper(), space.scenario(theta), attack.settings).costs.error

    grad = jax.grad(ise)(space.origin() + 0.3)
    assert np.all(np.isfinite(grad)) and np.any(grad != 0)
    bad = with_knots(paper_scenario(), 2, 1.0)
    with pytest.raises(ValueError, match="knot_step"):
        check_scenario(bad._replace(slip=bad.slip._replace(knot_step=jnp.asarray(0.0))))
    with pytest.raises(ValueError, match="together"):
        check_scenario(bad._replace(slip=bad.slip._replace(knot_step=None)))


@pytest.mark.slow
def test_a_divergence_is_the_worst_value():
    space = paper_box()
    attack = Attack("ise", Robust(), Gains.paper(), SHORT)
    thetas = space.sample(jax.random.PRNGKey(0), 2)
    scenarios = jax.vmap(space.scenario)(thetas)
    far = scenarios._replace(pose0=scenarios.pose0.at[0, :2].set(jnp.array([4.0, -0.5])))
    costs = jax.vmap(lambda s: rollout(Robust(), Gains.paper(), s, attack.settings).costs)(far)
    value, surrogate = attack_scores(costs, attack)
    assert bool(costs.diverged[0]) and not bool(costs.diverged[1])
    assert value[0] == np.inf and np.isfinite(value[1])
    assert surrogate[0] > surrogate[1]  # the lost horizon is charged


@pytest.mark.slow
def test_searches_spend_their_budget_and_gradient_ascends():
    space = paper_box()
    attack = Attack("ise", Robust(), Gains.paper(), SHORT)
    evaluate = evaluator(attack, space)
    key = jax.random.PRNGKey(3)
    randomly = random_search(evaluate, space, key, budget=8, chunk=4)
    assert randomly.values.shape == (8,) and randomly.rollouts[-1] == 8
    cmaes = cmaes_search(evaluate, space, seed=0, budget=10, popsize=4)
    assert cmaes.values.shape == (8,)  # the whole generations that 10 rollouts buy
    optimizer = optax.adam(0.2)
    step = ascent_step(attack, space, optimizer)
    ascent = gradient_search(step, optimizer, space, key, budget=24, restarts=2, cost_ratio=3.0)
    assert ascent.rollouts[-1] == 24  # 4 steps of 2 restarts at 3 rollouts each
    per_step = ascent.values.reshape(-1, 2)
    assert np.all(per_step[-1] >= per_step[0])  # ascent raises each restart's ISE
    assert ascent.rollouts_to(float(per_step[0].max())) == 6.0
    assert ascent.rollouts_to(math.inf) is None or np.any(ascent.diverged)


def test_the_gradient_search_never_spends_more_than_its_budget():
    assert affordable_restarts(64, 4, 24.5) == 2 and affordable_restarts(64, 4, 10.0) == 4
    assert affordable_restarts(64, 4, 98.0) == 0
    with pytest.raises(ValueError, match="buys no ascent step"):
        gradient_search(None, None, paper_box(), None, budget=64, restarts=4, cost_ratio=24.5)
    with pytest.raises(ValueError, match="finite cost_ratio > 0"):
        affordable_restarts(64, 4, float("nan"))
    with pytest.raises(ValueError, match="buys no generation of 16"):
        cmaes_search(None, paper_box(), seed=0, budget=15, popsize=16)


def test_slip_box_is_the_issue_box():
    assert (SLIP_BOX["slip.amp"].low, SLIP_BOX["slip.amp"].high) == (-2.0, 2.0)
    assert (SLIP_BOX["slip.freq"].low, SLIP_BOX["slip.freq"].high) == (0.2, 2.0)
    assert (SLIP_BOX["slip.bias"].low, SLIP_BOX["slip.bias"].high) == (-0.5, 0.5)


def test_bad_flags_are_usage_errors(capsys):
    from experiments import worst_case

    bad = (["--methods", "gradient,annealing", "--quick"], ["--budget", "0"], ["--settle", "50"])
    bad += (["--budget", "15", "--popsize", "16"],)
    for argv in bad:
        with pytest.raises(SystemExit) as exit_info:
            worst_case.main(argv)
        assert exit_info.value.code == 2
    assert "--methods" in capsys.readouterr().err


@pytest.mark.slow
def test_the_quick_falsification_writes_its_outputs(tmp_path):
    import json

    from experiments import worst_case

    result = worst_case.main(["--quick", "--out", str(tmp_path), "--no-compile-cache"])
    saved = json.loads((tmp_path / "worst_case.json").read_text())
    assert set(saved["methods"]) == {"gradient", "random", "cmaes"}
    for summary in saved["methods"].values():
        assert len(summary["worst_per_seed"]) == 2
        assert summary["rollouts_per_seed"] <= 64 + 1e-9
    assert saved["cost_ratio"] > 1 and result["nominal_value"] > 0
    assert 1 <= saved["gradient_restarts"] <= 2  # --quick's, or fewer where 64 buy no step
    assert (tmp_path / "worst_case.png").stat().st_size > 10_000
    worst = paper_box().params.load(tmp_path / "worst_theta.json")
    assert set(worst) == {"slip.amp", "slip.bias", "slip.freq", "slip.phase"}


def test_a_scenario_space_is_a_param_space_over_its_free_leaves(tmp_path):
    space = paper_box()
    assert isinstance(space, ParamSpace) and space.params is space  # space.params: older code
    assert space.leaf_names == ("slip.amp", "slip.bias", "slip.freq", "slip.phase")
    theta = space.sample(jax.random.PRNGKey(2), 1)[0]
    space.save(space.to_params(theta), tmp_path / "theta.json")
    np.testing.assert_allclose(space.to_vector(space.load(tmp_path / "theta.json")), theta)
    assert space.columns(theta) == space.params.columns(theta)
    thetas = space.sample(jax.random.PRNGKey(2), 3) * 10.0  # (3, size): rows clipped alike
    low, high = space.box()
    np.testing.assert_array_equal(space.project(thetas), np.clip(thetas, low, high))


def test_random_search_pads_its_last_chunk_and_compiles_once():
    space = paper_box()

    @jax.jit
    def evaluate(thetas):  # no rollout: a value per point
        return jnp.sum(thetas**2, axis=1), thetas[:, 0] > 0

    result = random_search(evaluate, space, jax.random.PRNGKey(5), budget=10, chunk=4)
    assert evaluate._cache_size() == 1  # chunks of 4, 4 and 2 padded to 4
    value, diverged = evaluate(jnp.asarray(result.thetas))
    np.testing.assert_array_equal(result.values, value)
    np.testing.assert_array_equal(result.diverged, diverged)
    assert result.rollouts.tolist() == list(range(1, 11))


def test_projected_ascent_climbs_into_the_box_and_ignores_non_finite_gradients():
    def score(theta):  # its top at 3, outside the box [0, 2]; sqrt's gradient at 0 is inf
        return jnp.sum(-((theta - 3.0) ** 2)) + jnp.sqrt(theta[0]), theta

    step = projected_ascent(score, optax.sgd(0.1), lambda t: jnp.clip(t, 0.0, 2.0))
    theta = jnp.array([0.0, 1.0])
    state = optax.sgd(0.1).init(theta)
    moved, state, aux = step(theta, state)
    np.testing.assert_array_equal(aux, theta)  # aux at the theta before the step
    assert float(moved[0]) == 0.0  # an infinite gradient moves nothing
    np.testing.assert_allclose(moved[1], 1.0 + 0.1 * 2 * 2.0, rtol=1e-15)
    for _ in range(20):
        moved, state, _ = step(moved, state)
    assert float(moved[1]) == 2.0  # held at the box's edge


def test_the_worst_point_is_a_divergence_else_the_largest_value_nan_skipped():
    def result(values, diverged):
        n = len(values)
        values = np.array(values, dtype=float)
        return SearchResult(values, np.array(diverged), np.arange(1.0, n + 1), np.zeros((n, 1)), 0)

    assert result([1.0, 5.0, 2.0], [False, False, True]).worst() == 2
    assert result([np.nan, 1.0, 0.5], [False] * 3).worst() == 1
    assert result([np.nan, np.nan], [False, False]).worst() == 0  # none defined: the first
