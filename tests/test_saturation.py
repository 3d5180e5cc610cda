"""Motor torque limits: saturation, what trajectories and costs record, anti-windup."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from wmrjax.saturation import SATURATIONS


@pytest.mark.parametrize("name", sorted(SATURATIONS))
def test_saturation_never_exceeds_the_limit_and_is_exact_without_one(name):
    saturate = SATURATIONS[name]
    torque = jnp.asarray(np.random.default_rng(0).normal(size=(200, 2)) * 100)
    for limit in (1.0, 20.0, 50.0):
        applied = jax.vmap(saturate, (0, None))(torque, jnp.asarray(limit))
        assert np.all(np.abs(applied) <= limit)
        inside = np.abs(np.asarray(torque)) <= limit / 2
        np.testing.assert_allclose(applied[inside], torque[inside], rtol=0, atol=2.3e-6 * limit)
    np.testing.assert_array_equal(saturate(torque, jnp.inf), torque)
    slope = jax.grad(lambda x: saturate(x, jnp.inf).sum())(torque)
    np.testing.assert_array_equal(slope, 1.0)


def test_smooth_saturation_passes_a_gradient_where_the_hard_clip_does_not():
    limit, torque = jnp.asarray(20.0), jnp.asarray(21.0)
    assert jax.grad(SATURATIONS["hard"])(torque, limit) == 0.0
    assert 0.0 < jax.grad(SATURATIONS["smooth"])(torque, limit) < 1.0


def test_the_hard_clip_passes_a_torque_at_the_limit_with_slope_one():
    limit = jnp.asarray(20.0)  # a command scaled onto the limit lands exactly here
    for torque in (20.0, -20.0):
        assert jax.grad(SATURATIONS["hard"])(jnp.asarray(torque), limit) == 1.0
    assert jax.grad(SATURATIONS["hard"], argnums=1)(jnp.asarray(-25.0), limit) == -1.0


@pytest.fixture(scope="module")
def limited_runs():
    scenario = w.torque_limited(w.paper_scenario(), limit=50.0)
    return {
        adaptation: w.simulate(w.Gains.paper(), scenario, adaptation=adaptation, t_final=1.0)
        for adaptation in ("paper", "conditional")
    }


def test_trajectory_records_applied_and_commanded_torque(limited_runs):
    tr = limited_runs["paper"]
    applied, commanded = np.asarray(tr.torque), np.asarray(tr.commanded_torque)
    assert np.all(np.abs(applied) <= 50.0)
    assert np.abs(commanded).max() > 100.0  # the start transient asks for ≈ 440 N·m
    np.testing.assert_allclose(applied, np.clip(commanded, -50.0, 50.0))


def test_costs_count_the_applied_torque(limited_runs):
    scenario = w.torque_limited(w.paper_scenario(), limit=50.0)
    costs = w.tracking_cost(w.Gains.paper(), scenario, adaptation="conditional", t_final=1.0)
    tr = limited_runs["conditional"]
    assert not costs.diverged
    assert costs.peak_torque == pytest.approx(np.abs(np.asarray(tr.torque[:-1])).max())
    torque_sq = np.sum(np.asarray(tr.torque) ** 2, axis=1)
    trapezoid = np.sum((torque_sq[1:] + torque_sq[:-1]) / 2) * 1e-3
    assert costs.torque == pytest.approx(trapezoid, rel=1e-3)


def test_conditional_integration_scales_the_torque_and_freezes_the_gains(limited_runs):
    paper, conditional = limited_runs["paper"], limited_runs["conditional"]
    commanded = np.asarray(conditional.commanded_torque)
    assert np.all(np.abs(commanded) <= 50.0 * (1 + 1e-12))  # within the model's limit
    np.testing.assert_allclose(conditional.torque, conditional.commanded_torque, rtol=1e-12)
    scaled = np.isclose(np.abs(commanded).max(axis=1), 50.0, rtol=1e-12, atol=0.0)
    first_free = np.argmin(scaled)  # the start transient asks for more than 50 N·m until here
    assert first_free >= 50
    frozen = slice(0, first_free - 1)  # the last step into first_free may adapt in its stages
    assert np.all(np.asarray(conditional.y_hat[frozen]) == 0.0)
    assert np.all(np.asarray(conditional.gamma_hat[frozen]) == 0.0)
    assert paper.y_hat[first_free] > 0.0  # the paper's law winds up meanwhile,
    assert paper.diverged and not conditional.diverged  # and loses the target within 1 s


def test_without_a_limit_conditional_integration_changes_nothing():
    scenario = w.paper_scenario()
    a = w.tracking_cost(w.Gains.paper(), scenario, t_final=3.0)
    b = w.tracking_cost(w.Gains.paper(), scenario, t_final=3.0, adaptation="conditional")
    np.testing.assert_array_equal(a.loss, b.loss)


@pytest.mark.parametrize("saturation", sorted(SATURATIONS))
def test_gradients_are_finite_through_saturated_stretches(saturation):
    scenario = w.torque_limited(w.paper_scenario(), limit=20.0)

    def loss(gains):
        costs = w.tracking_cost(
            gains,
            scenario,
            adaptation="conditional",
            saturation=saturation,
            t_final=1.0,
        )
        return costs.loss

    grads = jax.jacfwd(loss)(w.Gains.paper())  # forward mode, as the tuner
    flat = np.concatenate([np.ravel(g) for g in grads])
    assert np.all(np.isfinite(flat)) and np.abs(flat).max() > 0


def test_the_controller_scales_to_its_model_and_the_plant_clips_to_the_robot():
    scenario = w.torque_limited(w.paper_scenario(), limit=30.0, model_limit=50.0)
    tr = w.simulate(w.Gains.paper(), scenario, adaptation="conditional", t_final=0.5)
    commanded, applied = np.asarray(tr.commanded_torque), np.asarray(tr.torque)
    assert np.abs(commanded).max() == pytest.approx(50.0, rel=1e-12)
    assert np.abs(applied).max() == pytest.approx(30.0, rel=1e-12)
    np.testing.assert_allclose(applied, np.clip(commanded, -30.0, 30.0))
    assert tr.y_hat[50] == 0.0  # it believes in 50 N·m, and freezes above that
