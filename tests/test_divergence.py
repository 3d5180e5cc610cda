import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_finite, central_difference, dop853, with_target

import wmrjax as w
from wmrjax.model.signals import signals_at
from wmrjax.sim.divergence import health


def _target_behind():
    return with_target(w.paper_scenario(), p0=jnp.array([-3.0, 0.4]))


def test_target_behind_the_robot_is_flagged_and_finite():
    tr = w.simulate(w.Gains.paper(), _target_behind(), t_final=10.0)
    assert tr.diverged
    assert int(tr.reason) in (w.Reason.SINGULAR, w.Reason.ERROR_BOUND, w.Reason.STATE_BOUND)
    assert np.isfinite(float(tr.t_diverged))
    for name, leaf in tr._asdict().items():
        assert np.all(np.isfinite(leaf)), name


def test_penalty_counts_the_lost_horizon_and_the_barrier():
    cost = w.CostConfig(divergence_penalty=10.0)
    c = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), cost, controller="fl", t_final=8.0)
    assert c.diverged and c.barrier > 0
    expected = c.error + cost.effort_weight * c.torque + 10.0 * (c.barrier + 8.0 - c.t_diverged)
    np.testing.assert_allclose(c.loss, expected, rtol=1e-12)


def _with_lam1(lam1):
    g = w.Gains.paper()
    return g._replace(lam=jnp.stack([jnp.asarray(lam1), g.lam[1]]))


def _fl_with_lam1(lam1, cost=w.CostConfig()):
    return w.tracking_cost(_with_lam1(lam1), w.paper_scenario(), cost, controller="fl", t_final=4.0)


def _singular_margin(t, state):
    """|ζ1| - zeta1_min of a closed-loop state of the paper scenario, as the rollout checks it."""
    sc = w.paper_scenario()
    signals, limits = signals_at(sc, t), w.DivergenceLimits()
    pose, speed, adaptive = state.pose, state.wheel_speed, state.control_state
    return health(signals, pose, speed, adaptive, sc.estimate, limits)[1].zeta1


@pytest.mark.slow
def test_divergence_time_is_placed_between_steps_and_differentiable():
    c = _fl_with_lam1(2.0)
    assert int(c.reason) == w.Reason.SINGULAR
    # the reference crosses |ζ1| = zeta1_min at t_ref; the 1 ms rollout places its
    # crossing within half a step of it, between two steps (not on the grid)
    fl, settings = w.FeedbackLinearization(), w.Settings(t_final=4.0)
    solution, _ = dop853(fl, _with_lam1(2.0), w.paper_scenario(), settings, _singular_margin)
    (t_ref,) = solution.t_events[0]
    steps = float(c.t_diverged) / settings.dt
    assert abs(float(c.t_diverged) - t_ref) < settings.dt / 2 and steps != round(steps)
    grad = jax.grad(lambda lam1: _fl_with_lam1(lam1).t_diverged)(2.0)
    central = central_difference(lambda lam1: _fl_with_lam1(lam1).t_diverged, 2.0, 1e-3)
    np.testing.assert_allclose(grad, central, rtol=1e-3)
    assert grad < 0  # a larger Λ1 diverges earlier


@pytest.mark.parametrize("barrier_width", [0.0, 0.1])
def test_loss_gradient_points_away_from_the_cliff(barrier_width):
    # Λ1 2 -> 3 makes FL diverge earlier: the loss must rise, and its gradient say so
    cost = w.CostConfig(barrier_width=barrier_width)
    before, after = _fl_with_lam1(2.0, cost), _fl_with_lam1(3.0, cost)
    assert after.t_diverged < before.t_diverged and after.loss > before.loss
    assert after.error < before.error  # what hid the cliff from the old loss
    grad = jax.grad(lambda lam1: _fl_with_lam1(lam1, cost).loss)(2.0)
    assert grad > 0


def test_barrier_is_zero_far_from_the_limit():
    healthy = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), t_final=20.0)
    assert not healthy.diverged and float(healthy.barrier) == 0.0
    off = _fl_with_lam1(2.0, w.CostConfig(barrier_width=0.0))
    assert float(off.barrier) == 0.0 and float(_fl_with_lam1(2.0).barrier) > 0


def test_target_at_the_robot_is_singular_at_t0():
    sc = with_target(w.paper_scenario(), p0=jnp.zeros(2))
    c = w.tracking_cost(w.Gains.paper(), sc, t_final=1.0)
    assert int(c.reason) == w.Reason.SINGULAR and float(c.t_diverged) == 0.0
    np.testing.assert_allclose(c.loss, w.CostConfig().divergence_penalty * 1.0)


def _mixed_batch():
    return w.stack_scenarios([w.paper_scenario(), _target_behind()])


@pytest.mark.slow
def test_bad_scenario_in_a_batch_is_a_flag_not_a_nan():
    g = w.Gains.paper()
    costs = w.tracking_cost_batch(g, _mixed_batch(), t_final=6.0)
    np.testing.assert_array_equal(costs.diverged, [False, True])
    assert np.all(np.isfinite(costs.loss))

    def batch_loss(gains):
        return jnp.mean(w.tracking_cost_batch(gains, _mixed_batch(), t_final=6.0).loss)

    assert_finite(jax.grad(batch_loss)(g))


def test_fl_divergence_gradient_is_finite():
    def loss(gains):
        return w.tracking_cost(gains, w.paper_scenario(), controller="fl", t_final=6.0).loss

    assert_finite(jax.grad(loss)(w.Gains.paper()))


def test_nonfinite_state_is_flagged():
    # an absurd adaptation rate with a thin layer makes RK4 unstable: flagged, finite
    g = w.Gains.paper()._replace(psi=jnp.asarray(1e6), kappa=jnp.asarray(1e-3))
    tr = w.simulate(g, w.paper_scenario(), t_final=5.0)
    assert tr.diverged
    assert np.all(np.isfinite(tr.wheel_speed)) and np.all(np.isfinite(tr.torque))
