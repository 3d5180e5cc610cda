"""Comparable metrics: every number says which window of the rollout it covers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
    assert_finite,
    assert_trees_close,
    directional_difference,
    flat,
    with_slip,
    with_target,
)

import wmrjax as w


def _rms_norm(vectors):
    """sqrt(mean ‖row‖²) of the samples' rows."""
    return np.sqrt(np.mean(np.sum(np.asarray(vectors) ** 2, axis=1)))


@pytest.fixture(scope="module")
def runs():
    g, sc = w.Gains.paper(), w.paper_scenario()
    return {c: w.simulate(g, sc, controller=c, t_final=12.0) for c in ("robust", "fl")}


def test_costs_state_their_window_and_their_means():
    g, sc = w.Gains.paper(), w.paper_scenario()
    cost = w.CostConfig(error_start=1.0)
    robust = w.tracking_cost(g, sc, cost, t_final=6.0)
    fl = w.tracking_cost(g, sc, cost, controller="fl", t_final=6.0)
    assert float(robust.t_end) == pytest.approx(6.0)
    assert float(fl.t_end) == float(fl.t_diverged) < 6.0
    for c in (robust, fl):
        np.testing.assert_allclose(c.rms_error, np.sqrt(c.error / (c.t_end - 1.0)), rtol=1e-12)
        np.testing.assert_allclose(c.rms_torque, np.sqrt(c.torque / c.t_end), rtol=1e-12)


def test_rms_error_grows_as_fl_fails_while_the_integral_shrinks():
    # the integral stops at divergence: it falls as FL diverges earlier; the mean does not
    g, sc = w.Gains.paper(), w.paper_scenario()
    costs = []
    for scale in (0.57, 1.0, 2.0):
        scaled = with_slip(sc, amp=sc.slip.amp * scale, bias=sc.slip.bias * scale)
        costs.append(w.tracking_cost(g, scaled, controller="fl", t_final=8.0))
    t_div = [float(c.t_diverged) for c in costs]
    assert t_div == sorted(t_div, reverse=True)
    assert costs[2].error < costs[0].error
    rms = [float(c.rms_error) for c in costs]
    assert rms == sorted(rms)


def test_trajectory_metrics_match_numpy(runs):
    tr = runs["robust"]
    m = w.trajectory_metrics(tr, settle=10.0)
    norm_e = np.linalg.norm(tr.error, axis=1)
    np.testing.assert_allclose(m.max_error_settled, norm_e[tr.t >= 10.0].max(), rtol=1e-12)
    np.testing.assert_allclose(m.rms_error, _rms_norm(tr.error), rtol=1e-12)
    np.testing.assert_allclose(m.peak_torque, np.abs(tr.torque).max(), rtol=1e-12)
    np.testing.assert_allclose(m.rms_torque, _rms_norm(tr.torque))
    assert float(m.t_end) == pytest.approx(12.0)


def test_rms_error_of_a_trajectory_and_of_the_costs_cover_the_same_window(runs):
    g, sc = w.Gains.paper(), w.paper_scenario()
    for error_start in (0.0, 3.0):
        costs = w.tracking_cost(g, sc, w.CostConfig(error_start=error_start), t_final=12.0)
        m = w.trajectory_metrics(runs["robust"], error_start=error_start)
        # samples against RK4 quadrature of the same window: equal to the step's accuracy
        np.testing.assert_allclose(m.rms_error, costs.rms_error, rtol=2e-3)
    with pytest.raises(ValueError, match=r"error_start must be in \[0, t_final\) = \[0, 12\) s"):
        w.trajectory_metrics(runs["robust"], error_start=12.0)
    late = w.trajectory_metrics(runs["robust"], error_start=3.0)
    late_error = runs["robust"].error[runs["robust"].t >= 3.0]
    np.testing.assert_allclose(late.rms_error, _rms_norm(late_error), rtol=1e-12)


def test_trajectory_metrics_of_a_diverged_rollout_cover_its_healthy_part(runs):
    tr = runs["fl"]
    m = w.trajectory_metrics(tr, settle=10.0)
    assert float(m.t_end) == float(tr.t_diverged)
    assert np.isnan(m.max_error_settled)  # diverged before 10 s: nothing to measure
    healthy = tr.t <= float(tr.t_diverged)
    np.testing.assert_allclose(m.rms_error, _rms_norm(tr.error[healthy]), rtol=1e-12)


def test_settle_outside_the_horizon_is_an_error(runs):
    with pytest.raises(ValueError, match="settle"):
        w.trajectory_metrics(runs["robust"], settle=12.0)


@pytest.mark.slow
def test_trajectory_metrics_batch_jit_and_grad():
    g = w.Gains.paper()
    batch = w.sample_scenarios(jax.random.PRNGKey(0), 3)  # as in test_rollout: compiled once
    trs = w.simulate_batch(g, batch, t_final=1.0)
    batched = w.trajectory_metrics(trs, settle=0.5)
    for i in range(3):  # vmap: a loop over the batch
        single = w.trajectory_metrics(jax.tree.map(lambda x, i=i: x[i], trs), settle=0.5)
        assert_trees_close(jax.tree.map(lambda x, i=i: x[i], batched), single, rtol=1e-12)
    jitted = jax.jit(w.trajectory_metrics, static_argnames="settle")(trs, settle=0.5)
    assert_trees_close(jitted, batched, rtol=1e-12)  # jit: eager

    def rms(gains):
        return w.trajectory_metrics(w.simulate(gains, w.scenario_at(batch, 0), t_final=1.0), 0.5)

    grad = jax.grad(lambda gains: rms(gains).rms_error)(g)
    assert_finite(grad)

    def first_rms_error(gains):  # the batch's program, compiled above, for scenario 0
        return w.trajectory_metrics(w.simulate_batch(gains, batch, t_final=1.0), 0.5).rms_error[0]

    # grad: a central difference along the gains themselves (a 1e-5 relative step of each)
    along = directional_difference(first_rms_error, g, g, 1e-5)
    np.testing.assert_allclose(flat(grad) @ flat(g), along, rtol=1e-6)


def test_trajectory_records_the_tracked_point_slips_and_command(runs):
    tr, sc = runs["robust"], w.paper_scenario()
    c = float(sc.estimate.c)
    heading = np.stack([np.cos(tr.pose[:, 2]), np.sin(tr.pose[:, 2])], axis=1)
    np.testing.assert_allclose(tr.point, tr.pose[:, :2] + c * heading, rtol=1e-12)
    # e is the target seen from P, in the body frame: |e| = |p_D - P|
    np.testing.assert_allclose(
        np.linalg.norm(tr.error, axis=1), np.linalg.norm(tr.target - tr.point, axis=1), atol=1e-9
    )
    np.testing.assert_allclose(tr.v_c, tr.wheel_speed - tr.s, rtol=1e-12)
    k = int(np.searchsorted(tr.t, 5.0))
    u = w.signals_at(sc, jnp.asarray(tr.t[k]))
    np.testing.assert_allclose(tr.slip[k], u.slip_vel, rtol=1e-12)
    np.testing.assert_allclose(tr.disturbance[k], u.disturbance, rtol=1e-12)
    assert np.all(tr.slip[tr.t < 2.0] == 0)  # the paper's slips start at 2 s


def test_an_empty_window_has_no_rms_and_error_start_must_be_inside_the_horizon():
    g, sc = w.Gains.paper(), w.paper_scenario()
    sc = with_target(sc, p0=jnp.zeros(2))  # SINGULAR at t = 0
    c = w.tracking_cost(g, sc, w.CostConfig(error_start=0.5), t_final=1.0)
    assert np.isnan(c.rms_error) and np.isnan(c.rms_torque) and np.isfinite(c.loss)
    with pytest.raises(ValueError, match="error_start"):
        w.tracking_cost(g, w.paper_scenario(), w.CostConfig(error_start=2.0), t_final=1.0)


def test_default_settle_is_inside_short_horizons():
    tr = w.simulate(w.Gains.paper(), w.paper_scenario(), t_final=1.0)
    m = w.trajectory_metrics(tr)
    assert float(m.settle) == pytest.approx(0.5)
    norm_e = np.linalg.norm(tr.error, axis=1)
    np.testing.assert_allclose(m.max_error_settled, norm_e[tr.t >= 0.5].max(), rtol=1e-12)


def test_costs_split_the_error_and_take_the_maxima_of_the_recorded_samples(runs):
    tr = runs["robust"]
    cost = w.CostConfig(error_start=3.0, settle=10.0)
    c = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), cost, t_final=12.0)
    whole = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), t_final=12.0)
    np.testing.assert_allclose(c.error + c.transient_error, whole.error, rtol=1e-12)
    error_sq = np.sum(tr.error**2, axis=1)
    before = tr.t <= 3.0
    trapezoid = np.sum(np.diff(tr.t[before]) * (error_sq[before][1:] + error_sq[before][:-1]) / 2)
    np.testing.assert_allclose(c.transient_error, trapezoid, rtol=1e-4)  # RK4 against trapezoids
    steps = slice(0, -1)  # the samples at the start of each step: all but the last
    np.testing.assert_allclose(c.peak_torque, np.abs(tr.torque[steps]).max(), rtol=1e-12)
    norm_e = np.linalg.norm(tr.error[steps], axis=1)
    np.testing.assert_allclose(c.max_error_settled, norm_e[tr.t[steps] >= 10.0].max(), rtol=1e-12)
    assert np.isnan(
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), t_final=8.0).max_error_settled
    )


def test_the_maxima_of_a_diverged_rollout_stop_at_its_divergence(runs):
    tr = runs["fl"]
    cost = w.CostConfig(settle=1.0)
    c = w.tracking_cost(w.Gains.paper(), w.paper_scenario(), cost, controller="fl", t_final=12.0)
    healthy = tr.t < float(tr.t_diverged)
    np.testing.assert_allclose(c.peak_torque, np.abs(tr.torque[healthy]).max(), rtol=1e-12)
    settled = healthy & (tr.t >= 1.0)
    np.testing.assert_allclose(
        c.max_error_settled, np.linalg.norm(tr.error[settled], axis=1).max(), rtol=1e-12
    )
