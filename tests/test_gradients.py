"""Gradients of the tracking cost w.r.t. all eight gain entries."""

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest

import wmrjax as w


def _flat(gains):
    return jnp.concatenate([jnp.ravel(x) for x in gains])


def _unflat(vec):
    return w.Gains(vec[0:2], vec[2:4], vec[4], vec[5], vec[6], vec[7])


def _check_against_finite_differences(t_final):
    sc = w.paper_scenario()

    def loss(vec):
        return w.tracking_cost(_unflat(vec), sc, t_final=t_final).loss

    x = _flat(w.Gains.paper())
    rev = jax.grad(loss)(x)
    fwd = jax.jacfwd(loss)(x)
    np.testing.assert_allclose(fwd, rev, rtol=1e-8)
    fd = np.empty(8)
    for i in range(8):
        step = 1e-5 * float(x[i])
        up, down = x.at[i].add(step), x.at[i].add(-step)
        fd[i] = (float(loss(up)) - float(loss(down))) / (2 * step)
    rel = np.abs(np.asarray(rev) - fd) / np.abs(fd)
    assert np.all(np.isfinite(rev))
    assert rel.max() < 1e-4, rel
    return rel.max()


@pytest.mark.slow
def test_gradient_matches_finite_differences_short_horizon():
    # 4 s covers the transient, the slip onset at 2 s and the adaptation of both gains
    _check_against_finite_differences(4.0)


@pytest.mark.slow
def test_gradient_matches_finite_differences_full_horizon():
    _check_against_finite_differences(20.0)


@pytest.mark.slow
def test_check_grads_both_modes_short_horizon():
    sc = w.paper_scenario()

    def loss(vec):  # the short horizon above: its compiled programs (and cache entries) serve
        return w.tracking_cost(_unflat(vec), sc, t_final=4.0).loss

    jax.test_util.check_grads(
        loss, (_flat(w.Gains.paper()),), order=1, modes=["fwd", "rev"], eps=1e-6, rtol=1e-4
    )


def test_paper_layers_reproduce_the_measured_run():
    # paper-notes: the printed layers with ς = 0.1 m, κ = 1 rad/s give ∫‖e‖²dt ≈ 2.537 over
    # 20 s and an RMS torque ≈ 38 N·m once RK4 is converged (dt ≤ 0.5 ms)
    gains = w.Gains.paper()._replace(varsigma=0.1, kappa=1.0)
    costs = w.tracking_cost(gains, w.paper_scenario(), layers="paper", dt=5e-4)
    assert not costs.diverged
    assert float(costs.error) == pytest.approx(2.537, abs=0.005)
    assert float(costs.rms_torque) == pytest.approx(38.0, abs=1.0)


@pytest.mark.slow
def test_paper_layers_give_finite_gradients_that_differ_from_the_smooth_ones():
    sc, gains = w.paper_scenario(), w.Gains.paper()._replace(varsigma=0.1, kappa=1.0)

    def loss(vec, layers):
        costs = w.tracking_cost(_unflat(vec), sc, layers=layers, dt=5e-4, t_final=6.0)
        return costs.error, costs

    x = _flat(gains)
    grads, errors = {}, {}
    for layers in ("smooth", "paper"):
        grads[layers], costs = jax.jacfwd(loss, has_aux=True)(x, layers)
        errors[layers] = float(costs.error)
        assert np.all(np.isfinite(grads[layers])) and not costs.diverged
    # the variants track alike, but the printed one has no blend: its gradient differs
    assert errors["paper"] == pytest.approx(errors["smooth"], rel=0.01)
    assert not np.allclose(grads["paper"], grads["smooth"], rtol=1e-3)


def test_heading_derivatives_are_exact_under_every_transformation():
    from wmrjax.model.kinematics import heading

    def combo(theta, anchor):
        cos, sin = heading(theta, anchor)
        return 2.0 * cos + 3.0 * sin**2

    theta = jnp.linspace(-3.0, 3.0, 7)
    exact = -2.0 * jnp.sin(theta) + 6.0 * jnp.sin(theta) * jnp.cos(theta)
    grad = jax.vmap(jax.grad(combo), in_axes=(0, None))(theta, 1.0)
    forward = jax.vmap(jax.jacfwd(combo), in_axes=(0, None))(theta, 1.0)
    np.testing.assert_allclose(grad, exact, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(forward, exact, rtol=1e-14, atol=1e-14)
    second = jax.grad(jax.grad(lambda t: heading(t, 1.0)[1]))(0.4)  # d²/dθ² sin θ
    np.testing.assert_allclose(second, -np.sin(0.4), rtol=1e-14)
    assert jax.grad(combo, argnums=1)(0.4, 1.0) == 0.0  # the anchor only places the barrier
