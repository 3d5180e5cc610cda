import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w


def _target_behind():
    sc = w.paper_scenario()
    return sc._replace(target=sc.target._replace(p0=jnp.array([-3.0, 0.4])))


def test_target_behind_the_robot_is_flagged_and_finite():
    tr = w.simulate(w.Gains.paper(), _target_behind(), t_final=10.0)
    assert tr.diverged
    assert int(tr.reason) in (w.Reason.SINGULAR, w.Reason.ERROR_BOUND, w.Reason.STATE_BOUND)
    assert np.isfinite(float(tr.t_diverged))
    for name, leaf in tr._asdict().items():
        assert np.all(np.isfinite(leaf)), name


def test_penalty_counts_the_lost_horizon():
    cost = w.CostConfig(divergence_penalty=10.0)
    c = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), cost, controller="fl", t_final=8.0)
    assert c.diverged
    expected = c.error + cost.effort_weight * c.torque + 10.0 * (8.0 - c.t_diverged)
    np.testing.assert_allclose(c.loss, expected, rtol=1e-12)


def _mixed_batch():
    return w.stack_scenarios([w.paper_scenario(), _target_behind()])


def test_bad_scenario_in_a_batch_is_a_flag_not_a_nan():
    g = w.Gains.paper()
    costs = w.tracking_cost_batch(g, _mixed_batch(), t_final=6.0)
    np.testing.assert_array_equal(costs.diverged, [False, True])
    assert np.all(np.isfinite(costs.loss))

    def batch_loss(gains):
        return jnp.mean(w.tracking_cost_batch(gains, _mixed_batch(), t_final=6.0).loss)

    grad = jax.grad(batch_loss)(g)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(grad))


def test_fl_divergence_gradient_is_finite():
    def loss(gains):
        return w.tracking_cost(gains, w.paper_scenario(), controller="fl", t_final=6.0).loss

    grad = jax.grad(loss)(w.Gains.paper())
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(grad))


def test_nonfinite_state_is_flagged():
    # an absurd adaptation rate with a thin layer makes RK4 unstable: flagged, finite
    g = w.Gains.paper()._replace(psi=jnp.asarray(1e6), kappa=jnp.asarray(1e-3))
    tr = w.simulate(g, w.paper_scenario(), t_final=5.0)
    assert tr.diverged
    assert np.all(np.isfinite(tr.wheel_speed)) and np.all(np.isfinite(tr.torque))
