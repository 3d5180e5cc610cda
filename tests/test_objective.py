"""The tuning objective: normalised per-scenario terms, weights and the worst-case mix."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from tuning.objective import (
    METRIC_TERMS,
    STIFFNESS_FROM,
    WORSE_MARGIN,
    Floors,
    Objective,
    Terms,
    Weights,
    batch_costs,
    batch_loss,
    batch_objective,
    normalised_terms,
    objective_value,
    reference_settings,
    scenario_scores,
    worse_penalty,
)
from wmrjax.sim.stiffness import RK4_REAL_LIMIT

T, DT = 2.0, 1e-3
COST = w.CostConfig(error_start=0.5, settle=1.0)
SETTINGS = w.Settings(dt=DT, t_final=T, cost=COST)


@pytest.fixture(scope="module")
def pair():
    """Two scenarios, the paper's gains (reference) and other gains, recorded and costed."""
    scenarios = w.sample_scenarios(jax.random.PRNGKey(7), 2)
    g0 = w.Gains.paper()
    g1 = g0._replace(lam=g0.lam * 1.3, k=g0.k * 0.8, varsigma=g0.varsigma * 1.2)
    costs = {
        name: batch_costs(g, scenarios, w.Robust(), SETTINGS)
        for name, g in (("g0", g0), ("g1", g1))
    }
    trajs = {
        name: w.simulate_batch(g, scenarios, t_final=T) for name, g in (("g0", g0), ("g1", g1))
    }
    return scenarios, g1, costs, trajs


def _by_hand(traj, i):
    """The metrics of scenario i from its recorded samples (NumPy, trapezoids)."""
    t = np.asarray(traj.t[i])
    e2 = np.sum(np.asarray(traj.error[i]) ** 2, axis=1)
    tau = np.asarray(traj.torque[i])

    def integral(y, mask):
        return np.sum(np.diff(t[mask]) * (y[mask][1:] + y[mask][:-1]) / 2)

    starts = slice(0, -1)  # the costs' maxima are over the samples at the start of each step
    return {
        "transient": integral(e2, t <= 0.5),
        "settled": np.sqrt(e2[starts][t[starts] >= 1.0].max()),
        "peak_torque": np.abs(tau[starts]).max(),
    }


def test_terms_against_hand_computed_values(pair):
    _, _, costs, trajs = pair
    terms = normalised_terms(costs["g1"], costs["g0"], T, Floors())
    for i in range(2):
        a, b = _by_hand(trajs["g1"], i), _by_hand(trajs["g0"], i)
        np.testing.assert_allclose(terms.transient[i], a["transient"] / b["transient"], rtol=1e-3)
        # the integrals after the slip onset are checked against DOP853 in test_reference;
        # here the normalisation: ratios of the RK4 integrals, computed by hand
        c1, c0 = costs["g1"], costs["g0"]
        floors = Floors()
        tracking = c1.error[i] / max(c0.error[i], floors.error)
        np.testing.assert_allclose(terms.tracking[i], tracking, rtol=1e-12)
        settled = a["settled"] / max(b["settled"], floors.settled)
        np.testing.assert_allclose(terms.settled[i], settled, rtol=1e-9)
        np.testing.assert_allclose(
            terms.rms_torque[i], np.sqrt(c1.torque[i] / c0.torque[i]), rtol=1e-12
        )
        np.testing.assert_allclose(
            terms.peak_torque[i], a["peak_torque"] / b["peak_torque"], rtol=1e-9
        )
    np.testing.assert_array_equal(terms.divergence, 0.0)
    # the reference against itself (no floors): every term is 1, the score is the weights' sum
    own = normalised_terms(costs["g0"], costs["g0"], T, Floors(error=0.0, settled=0.0, torque=0.0))
    for name in METRIC_TERMS:
        np.testing.assert_allclose(getattr(own, name), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(own.stiffness, 0.0)  # 2 s: Ŷ is still small
    weights = Weights()
    total = sum(weights[:5])
    np.testing.assert_allclose(scenario_scores(own, weights), total, rtol=1e-12)


def test_the_stiffness_term_is_a_hinge_from_its_cushion_to_rk4s_limit(pair):
    _, _, costs, _ = pair
    c = costs["g0"]
    values = jnp.array([1.0, STIFFNESS_FROM, (STIFFNESS_FROM + RK4_REAL_LIMIT) / 2])
    stiff = jax.tree.map(lambda x: x[jnp.array([0, 0, 0])], c)._replace(stiffness=values)
    terms = normalised_terms(stiff, stiff, T, Floors())
    np.testing.assert_allclose(terms.stiffness, [0.0, 0.0, 0.5], atol=1e-12)
    at_limit = normalised_terms(
        stiff._replace(stiffness=jnp.full(3, RK4_REAL_LIMIT)), stiff, T, Floors()
    )
    np.testing.assert_allclose(at_limit.stiffness, 1.0, rtol=1e-12)
    slope = jax.grad(
        lambda x: normalised_terms(stiff._replace(stiffness=x), stiff, T, Floors()).stiffness.sum()
    )
    np.testing.assert_allclose(slope(values), [0.0, 0.0, 1 / (RK4_REAL_LIMIT - STIFFNESS_FROM)])


def test_references_are_rolled_out_at_a_quarter_of_the_step():
    settings = w.Settings(dt=1e-3, t_final=20.0, saturation=w.SmoothSaturation())
    assert reference_settings(settings) == settings.replace(dt=2.5e-4)


def test_a_run_records_its_rollouts_as_before():
    """result.json's "rollouts", as the tuner's own settings class wrote it before the one
    `wmrjax.Settings`: dt, t_final and the three objects, in that order."""
    controller = w.Robust(adaptation="bounded")
    objective = Objective(controller, SETTINGS, Weights(), Floors(), controller.space())
    robust = {"kinematic_law": "paper", "layers": "smooth", "adaptation": "bounded"}
    before = (
        f'{{"dt": {DT}, "t_final": {T}, "controller": {json.dumps({"type": "Robust", **robust})}, '
        '"plant": {"type": "PaperPlant"}, "saturation": {"type": "HardSaturation"}}'
    )
    assert json.dumps(objective.describe_rollouts()) == before


def test_floors_and_divergence():
    g = w.Gains.paper()
    no_slip = w.nominal_scenario()  # exact model, no slip, no disturbance: e → 0 after the start
    singular = w.paper_scenario()._replace(
        target=w.paper_scenario().target._replace(p0=jnp.zeros(2))
    )
    batch = w.stack_scenarios([no_slip, singular])
    cost = w.CostConfig(error_start=1.5, settle=1.5)
    costs = batch_costs(g, batch, w.Robust(), SETTINGS.replace(cost=cost))
    floors = Floors(error=1.0)
    terms = normalised_terms(costs, costs, T, floors)
    assert float(costs.error[0]) < 1.0  # below the floor: compared with the floor, not itself
    np.testing.assert_allclose(terms.tracking[0], costs.error[0] / 1.0, rtol=1e-12)
    # diverged at t = 0: the whole horizon is lost; its undefined settled error counts as 1
    assert bool(costs.diverged[1]) and float(costs.t_end[1]) == 0.0
    np.testing.assert_allclose(terms.divergence[1], (costs.barrier[1] + T) / T, rtol=1e-12)
    assert float(terms.settled[1]) == 1.0
    assert all(np.all(np.isfinite(x)) for x in terms)


def test_a_scenario_whose_reference_diverged_is_scored_by_divergence_alone(pair):
    _, _, costs, _ = pair
    healthy = costs["g1"]
    lost = costs["g0"]._replace(  # a reference lost at 0.3 s: its integrals are short
        diverged=jnp.array([True, False]), t_end=jnp.array([0.3, T]), error=jnp.array([0.0, 0.1])
    )
    terms = normalised_terms(healthy, lost, T, Floors())
    for name in METRIC_TERMS:  # no yardstick: neutral, however the tuned rollout tracks
        assert float(getattr(terms, name)[0]) == 1.0
    np.testing.assert_allclose(terms.tracking[1], healthy.error[1] / 0.1, rtol=1e-12)
    np.testing.assert_allclose(terms.divergence, healthy.barrier / T, rtol=1e-12)
    grad = jax.grad(
        lambda e: normalised_terms(healthy._replace(error=e), lost, T, Floors()).tracking.sum()
    )(healthy.error)
    np.testing.assert_allclose(grad, [0.0, 10.0], rtol=1e-12)


def test_batch_objective_mixes_the_mean_and_the_worst():
    scores = jnp.array([1.0, 5.0, 2.0, 4.0, 3.0, 0.5, 7.0, 1.5])
    weights = Weights(worst=0.5, worst_fraction=0.25)  # the worst 2 of 8: 7 and 5
    expected = 0.5 * np.mean(scores) + 0.5 * 6.0
    np.testing.assert_allclose(batch_objective(scores, weights), expected, rtol=1e-12)
    np.testing.assert_allclose(
        batch_objective(scores, weights._replace(worst=0.0)), np.mean(scores), rtol=1e-12
    )
    # at least one scenario counts as the worst
    np.testing.assert_allclose(
        batch_objective(scores, Weights(worst=1.0, worst_fraction=0.01)), 7.0
    )


def test_worse_penalty_counts_each_metric_from_its_margin_below_the_start():
    ones = jnp.ones(4)
    cushion = 1.0 - WORSE_MARGIN  # 0.99: every metric counts from 1 % better than the start
    terms = Terms(
        transient=jnp.array([1.2, 0.9, 1.0, 0.94]),  # mean 1.01
        tracking=jnp.array([0.5, 0.7, 1.3, 0.9]),  # mean 0.85: below the cushion
        settled=ones,  # the start itself: counts its margin
        rms_torque=jnp.array([1.1, 1.0, 1.0, 1.1]),  # mean 1.05
        peak_torque=0.8 * ones,
        divergence=jnp.array([0.0, 5.0, 0.0, 0.0]),  # mean 1.25, not a metric: its own term
        stiffness=jnp.array([0.0, 0.0, 3.0, 0.0]),  # nor is this
    )
    expected = (1.01 - cushion) + (1.0 - cushion) + (1.05 - cushion)
    np.testing.assert_allclose(worse_penalty(terms), expected, rtol=1e-12)
    g = jax.grad(lambda t: worse_penalty(terms._replace(transient=t)))(terms.transient)
    np.testing.assert_allclose(g, 0.25, rtol=1e-12)  # d mean / d each of 4
    better = terms._replace(transient=0.9 * ones, settled=0.9 * ones, rms_torque=0.98 * ones)
    assert float(worse_penalty(better)) == 0.0


def test_objective_value_adds_the_worse_penalty(pair):
    scenarios, g1, costs, _ = pair
    objective = Objective(w.Robust(), SETTINGS, Weights(), Floors(), w.gain_space())
    terms = normalised_terms(costs["g1"], costs["g0"], T, Floors())
    plain = batch_objective(scenario_scores(terms, Weights()), Weights())
    value, _ = objective_value(costs["g1"], costs["g0"], objective)
    penalty = float(worse_penalty(terms))
    assert penalty > 0  # g1 is not 1 % better than the paper's gains in every metric
    np.testing.assert_allclose(value, plain + Weights().no_worse * penalty, rtol=1e-12)
    none = objective._replace(weights=Weights(no_worse=0.0))
    np.testing.assert_allclose(objective_value(costs["g1"], costs["g0"], none)[0], plain)


@pytest.mark.slow
def test_objective_gradient_is_finite_and_moves_every_gain(pair):
    scenarios, g1, costs, _ = pair
    objective = Objective(w.Robust(), SETTINGS, Weights(), Floors(), w.gain_space())

    def loss(theta):
        return batch_loss(theta, scenarios, costs["g0"], objective)[0]

    theta = w.gain_space().to_vector(g1)
    value, grad = jax.value_and_grad(loss)(theta)
    assert np.isfinite(value) and np.all(np.isfinite(grad))
    assert np.all(np.abs(np.asarray(grad)) > 0)
    np.testing.assert_allclose(jax.jacfwd(loss)(theta), grad, rtol=1e-7, atol=1e-12)
    assert w.gain_space().to_params(theta).lam.shape == (2,)


@pytest.mark.slow  # 45 s, most of it compiling the forward-mode update
def test_the_gradient_tuner_returns_the_mean_of_its_last_iterates(pair):
    from tuning.assembly import average_start
    from tuning.gradient import gradient_method
    from tuning.objective import Batch

    assert average_start(40, 0.75) == 11 and average_start(40, 0.0) is None
    assert average_start(3, 0.01) == 3  # at least the last iterate
    scenarios = pair[0]
    short = SETTINGS.replace(t_final=0.6)
    objective = Objective(w.Robust(), short, Weights(), Floors(), w.gain_space())
    method = gradient_method(
        objective,
        learning_rate=0.1,
        clip_norm=1.0,
        box=None,
        decay_steps=4,
        grad_mode="fwd",
        average_from=3,
    )
    reference = batch_costs(w.Gains.paper(), scenarios, w.Robust(), short)
    batch = Batch(scenarios, reference)
    state, iterates = method.init(w.gain_space().to_vector(w.Gains.paper())), []
    for _ in range(4):
        state, _ = method.step(state, batch)
        iterates.append(np.asarray(state[0]))
    np.testing.assert_allclose(method.params(state), np.mean(iterates[2:], axis=0), rtol=1e-12)
    assert not np.allclose(iterates[2], iterates[3])  # the mean is not one of them
