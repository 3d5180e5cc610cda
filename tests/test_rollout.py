import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w


@pytest.fixture(scope="module")
def paper_runs():
    gains, sc = w.Gains.paper(), w.paper_scenario()
    return {c: w.simulate(gains, sc, controller=c) for c in ("robust", "fl")}


def test_trajectory_layout(paper_runs):
    tr = paper_runs["robust"]
    n = 20001
    assert tr.t.shape == (n,) and tr.pose.shape == (n, 3) and tr.torque.shape == (n, 2)
    assert tr.controller_state.gamma_hat.shape == (n,) and tr.diverged.shape == ()
    np.testing.assert_allclose(tr.t[-1], 20.0)
    np.testing.assert_allclose(tr.error[0], [3.5, -0.5], rtol=1e-12)


def test_robust_controller_tracks_the_paper_scenario(paper_runs):
    tr = paper_runs["robust"]
    assert not tr.diverged and int(tr.reason) == w.Reason.NONE
    late = np.linalg.norm(tr.error[tr.t > 10], axis=1)
    assert late.max() < 0.1
    assert np.all(np.isfinite(tr.torque))


def test_fl_baseline_diverges_on_the_paper_scenario_and_is_flagged(paper_runs):
    tr = paper_runs["fl"]
    assert tr.diverged and int(tr.reason) == w.Reason.SINGULAR
    assert 2.0 < float(tr.t_diverged) < 20.0  # after slip onset
    for leaf in (tr.pose, tr.error, tr.s, tr.torque, tr.wheel_speed):
        assert np.all(np.isfinite(leaf))
    frozen = tr.t >= float(tr.t_diverged)
    np.testing.assert_array_equal(
        tr.pose[frozen], np.broadcast_to(tr.pose[frozen][0], tr.pose[frozen].shape)
    )


@pytest.mark.parametrize("controller", ["robust", "fl"])
def test_exact_model_without_slip_converges(controller):
    tr = w.simulate(w.Gains.paper(), w.nominal_scenario(), controller=controller)
    assert not tr.diverged
    assert np.linalg.norm(tr.error[-1]) < 1e-3


def test_cost_matches_trajectory_quadrature(paper_runs):
    tr = paper_runs["robust"]
    costs = w.tracking_cost(w.Gains.paper(), w.paper_scenario())
    e2 = np.sum(np.asarray(tr.error) ** 2, axis=1)
    tau2 = np.sum(np.asarray(tr.torque) ** 2, axis=1)
    np.testing.assert_allclose(costs.error, np.trapezoid(e2, tr.t), rtol=2e-3)
    np.testing.assert_allclose(costs.torque, np.trapezoid(tau2, tr.t), rtol=2e-3)
    expected = costs.error + w.CostConfig().effort_weight * costs.torque
    np.testing.assert_allclose(costs.loss, expected, rtol=1e-12)


def test_error_start_skips_the_transient():
    g, sc = w.Gains.paper(), w.paper_scenario()
    full = w.tracking_cost(g, sc, t_final=4.0)
    late = w.tracking_cost(g, sc, w.CostConfig(error_start=3.0), t_final=4.0)
    assert 0 < late.error < 0.5 * full.error
    np.testing.assert_allclose(late.torque, full.torque)


@pytest.mark.slow
def test_jit_equals_eager():
    g, sc = w.Gains.paper(), w.paper_scenario()
    jitted = w.tracking_cost(g, sc, t_final=0.003)  # three steps: eager mode is slow
    with jax.disable_jit():
        eager = w.tracking_cost(g, sc, t_final=0.003)
    for a, b in zip(jitted, eager, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10)


def test_vmap_over_scenarios_equals_a_loop():
    g = w.Gains.paper()
    batch = w.sample_scenarios(jax.random.PRNGKey(0), 3)
    batched = w.simulate_batch(g, batch, t_final=1.0)
    for i in range(3):
        single = w.simulate(g, w.scenario_at(batch, i), t_final=1.0)
        np.testing.assert_allclose(batched.pose[i], single.pose, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(batched.torque[i], single.torque, rtol=1e-10, atol=1e-10)


def test_vmap_over_gains_equals_a_loop():
    sc = w.paper_scenario()
    gains = [
        w.Gains.paper(),
        w.Gains.paper()._replace(h=jnp.asarray(8.0), lam=jnp.array([3.0, 1.5])),
    ]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *gains)
    batched = jax.vmap(lambda g: w.tracking_cost(g, sc, t_final=2.5).loss)(stacked)
    for i, g in enumerate(gains):
        np.testing.assert_allclose(batched[i], w.tracking_cost(g, sc, t_final=2.5).loss, rtol=1e-10)


def test_float32_rollout_runs_and_agrees():
    g, sc = w.Gains.paper(), w.paper_scenario()
    g32, sc32 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), (g, sc))
    c32 = w.tracking_cost(g32, sc32, t_final=5.0)
    c64 = w.tracking_cost(g, sc, t_final=5.0)
    assert c32.loss.dtype == jnp.float32
    np.testing.assert_allclose(c32.loss, c64.loss, rtol=1e-3)
