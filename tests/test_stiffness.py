"""The inner loop's stiffness for the RK4 step: formula, rollout value, what it predicts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from wmrjax.control.robust import AdaptiveGains
from wmrjax.model.robot import mass_matrix
from wmrjax.sim.stiffness import RK4_REAL_LIMIT, step_stiffness

DT = 1e-3


def test_step_stiffness_is_dt_times_the_largest_eigenvalue_of_m_inverse_gain():
    robot = w.paper_scenario().robot
    m = np.asarray(mass_matrix(robot))
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.normal(size=(2, 2))
        gain = a @ a.T + 0.1 * np.eye(2)  # symmetric positive definite: real eigenvalues
        expected = DT * np.linalg.eigvals(np.linalg.solve(m, gain)).real.max()
        np.testing.assert_allclose(
            step_stiffness(jnp.asarray(gain), robot, DT), expected, rtol=1e-12
        )


def test_inner_gains_of_both_controllers():
    scenario = w.paper_scenario()
    gains = w.Gains.paper()._replace(k=jnp.array([1.5, 3.0]))
    adaptive = AdaptiveGains(jnp.asarray(0.2), jnp.asarray(300.0))
    np.testing.assert_allclose(
        w.Robust().inner_gain(gains, adaptive, scenario.estimate),
        np.diag([1.5, 3.0]) + 300.0 / 2.0 * np.eye(2),
        rtol=1e-15,
    )
    # FL on an exact model cancels M: its rates are K itself
    fl = w.FeedbackLinearization().inner_gain(gains, (), scenario.robot)
    np.testing.assert_allclose(step_stiffness(fl, scenario.robot, DT), 3.0 * DT, rtol=1e-12)


def test_the_robust_gain_is_the_torque_laws_slope_in_s_at_zero():
    """∂τ/∂v of (19) + (36) at s = 0 with the outer law frozen: diag(K) + Ŷ/κ."""
    gains, adaptive = w.Gains.paper(), AdaptiveGains(jnp.asarray(0.0), jnp.asarray(250.0))

    def s_law(s):
        return -gains.k * s - adaptive.y_hat * s / jnp.sqrt(jnp.sum(s**2) + gains.kappa**2)

    np.testing.assert_allclose(
        -jax.jacfwd(s_law)(jnp.zeros(2)),
        w.Robust().inner_gain(gains, adaptive, w.paper_scenario().estimate),
        rtol=1e-12,
    )


def test_the_stiffness_has_a_finite_gradient_where_its_eigenvalues_meet():
    robot = w.paper_scenario().robot
    double = 300.0 * mass_matrix(robot)  # M⁻¹ gain = 300·I: a double eigenvalue
    np.testing.assert_allclose(step_stiffness(double, robot, DT), 300.0 * DT, rtol=1e-12)
    assert np.isfinite(jax.grad(lambda g: step_stiffness(g, robot, DT))(double)).all()


@pytest.fixture(scope="module")
def pool_pair():
    """Two of seed 0's training scenarios under Gains.paper(): one stiff, one not (20 s)."""
    pool = w.sample_scenarios(jax.random.PRNGKey(0), 64)
    batch = jax.tree.map(lambda x: x[jnp.array([3, 43])], pool)
    coarse = w.tracking_cost_batch(w.Gains.paper(), batch, dt=DT)
    fine = w.tracking_cost_batch(w.Gains.paper(), batch, dt=DT / 4)
    traj = w.simulate_batch(w.Gains.paper(), batch, dt=DT)
    return batch, coarse, fine, traj


def test_costs_stiffness_is_that_of_the_final_adaptive_gain(pool_pair):
    batch, coarse, _, traj = pool_pair
    gains = w.Gains.paper()
    for i in range(2):
        adaptive = jax.tree.map(lambda x, i=i: x[i, -1], traj.controller_state)
        robot, model = jax.tree.map(lambda x, i=i: x[i], (batch.robot, batch.estimate))
        expected = step_stiffness(w.Robust().inner_gain(gains, adaptive, model), robot, DT)
        np.testing.assert_allclose(coarse.stiffness[i], expected, rtol=1e-12)
    assert np.all(
        np.diff(np.asarray(traj.controller_state.y_hat), axis=1) >= 0
    )  # Ŷ only grows: its end is its max


def test_past_rk4s_limit_the_torque_chatters_and_inside_it_it_does_not(pool_pair):
    _, coarse, fine, _ = pool_pair
    stiff, calm = np.asarray(coarse.stiffness)
    assert stiff > RK4_REAL_LIMIT and calm < 2.0
    ratio = np.asarray(coarse.rms_torque) / np.asarray(fine.rms_torque)
    assert ratio[0] > 1.1  # the 1 ms rollout's torque is inflated by chattering
    np.testing.assert_allclose(ratio[1], 1.0, rtol=1e-3)
    assert float(fine.stiffness[0]) < RK4_REAL_LIMIT  # the same gains at dt/4: inside
