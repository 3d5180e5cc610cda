"""The Lagrangian plant: constraints, its matrices against (12), zero-slip and energy checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_trees_close, directional_difference, flat, with_slip

import wmrjax as w
from wmrjax.model import lagrangian
from wmrjax.model.robot import coriolis_force, mass_matrix, slip_coupling_entries
from wmrjax.model.signals import signals_at
from wmrjax.sim.integrators import rk4


def _random_states(n=5):
    rng = np.random.default_rng(3)
    robot = w.paper_scenario().robot
    for _ in range(n):
        pose = jnp.asarray(rng.normal(size=3) * [2.0, 2.0, 3.0])
        yield robot, lagrangian.coordinates(pose, robot), jnp.asarray(rng.normal(size=2) * 20)


def test_the_corrected_constraints_annihilate_every_velocity_map():
    for robot, q, _ in _random_states():
        a = lagrangian.constraint_matrix(q, robot)
        np.testing.assert_allclose(a @ lagrangian.velocity_maps(q, robot), 0.0, atol=1e-15)


def test_autodiff_matrices_equal_the_closed_forms():
    for robot, q, v in _random_states():
        mass, q_mat, g_mat = lagrangian.reduced_matrices(q, robot)
        np.testing.assert_allclose(mass, mass_matrix(robot), rtol=1e-12, atol=1e-15)
        g_closed = robot.m_g * robot.a * robot.r / (2 * robot.b)
        np.testing.assert_allclose(g_mat[:, 0], [g_closed, -g_closed], rtol=1e-12)
        q1, q2 = slip_coupling_entries(robot)  # dimension-corrected; the wheels add m_W r on Q1
        wheel = robot.m_w * robot.r
        np.testing.assert_allclose(q_mat, [[q1 + wheel, q2], [q2, q1 + wheel]], rtol=1e-12)
        rolling = jnp.concatenate([v, jnp.zeros(3)])
        np.testing.assert_allclose(
            lagrangian.velocity_force(q, rolling, robot),
            coriolis_force(robot, v, v),
            rtol=1e-12,
            atol=1e-14,
        )


def test_without_slip_both_plants_give_the_same_trajectory():
    sc = with_slip(w.paper_scenario(), amp=jnp.zeros(3), bias=jnp.zeros(3))
    paper = w.simulate(w.Gains.paper(), sc, t_final=3.0)
    derived = w.simulate(w.Gains.paper(), sc, t_final=3.0, plant="lagrangian")
    np.testing.assert_allclose(derived.pose, paper.pose, atol=1e-9)
    np.testing.assert_allclose(derived.wheel_speed, paper.wheel_speed, atol=1e-9)


def test_free_rolling_conserves_kinetic_energy():
    sc = w.nominal_scenario()
    sc = sc._replace(disturbance=sc.disturbance._replace(bias=jnp.zeros(2)))
    robot, zero = sc.robot, jnp.zeros(2)

    def field(t, y, _):
        pose, v = y
        return lagrangian.plant_rates(signals_at(sc, t), pose, v, zero, robot), None

    def energy(y):
        pose, v = y
        q = lagrangian.coordinates(pose, robot)
        rates = lagrangian.coordinate_rates(q, jnp.concatenate([v, jnp.zeros(3)]), robot)
        return lagrangian.kinetic_energy(q, rates, robot)

    step, dt = rk4(field, 1e-3), 1e-3

    def body(y, k):
        return step(k * dt, y, None)[0], None

    y0 = (jnp.zeros(3), jnp.asarray([12.0, -4.0]))
    y_end, _ = jax.lax.scan(body, y0, jnp.arange(5000))
    assert y_end[0][2] != 0.0  # it turned: the Coriolis terms were at work
    assert float(energy(y_end)) == pytest.approx(float(energy(y0)), rel=1e-10)


@pytest.mark.slow
def test_the_lagrangian_plant_under_jit_vmap_and_jacfwd():
    batch, gains = w.sample_scenarios(jax.random.PRNGKey(2), 2), w.Gains.paper()

    def jacobian_and_loss(gains, scenario):  # one program: the loss rides along as aux
        def loss(g):
            value = w.tracking_cost(g, scenario, plant="lagrangian", t_final=1.0).loss
            return value, value

        return jax.jacfwd(loss, has_aux=True)(gains)

    grads, losses = jax.jit(jax.vmap(jacobian_and_loss, in_axes=(None, 0)))(gains, batch)
    for i in range(2):  # jit of vmap: a loop of eager calls
        one = jacobian_and_loss(gains, w.scenario_at(batch, i))
        assert_trees_close(jax.tree.map(lambda x, i=i: x[i], (grads, losses)), one, rtol=1e-12)
    # jacfwd: a central difference along the gains themselves (a 1e-5 relative step of each)
    first = w.scenario_at(batch, 0)
    along = directional_difference(lambda g: jacobian_and_loss(g, first)[1], gains, gains, 1e-5)
    derivative = jax.tree.map(lambda x: x[0], grads)
    np.testing.assert_allclose(flat(derivative) @ flat(gains), along, rtol=1e-6)
    every = flat(grads)
    assert np.all(np.isfinite(every)) and np.abs(every).max() > 0


def test_plant_derivative_by_name():
    sc, pose, v, torque = w.paper_scenario(), jnp.asarray([0.1, 0.2, 0.3]), jnp.ones(2), jnp.ones(2)
    before, after = (
        {p: w.plant_derivative(t, pose, v, torque, sc, p) for p in ("paper", "lagrangian")}
        for t in (1.0, 3.0)  # the paper's slips start at 2 s
    )
    for pose_dot, accel in zip(before["paper"], before["lagrangian"], strict=True):
        np.testing.assert_allclose(accel, pose_dot, rtol=1e-12, atol=1e-12)
    assert not np.allclose(after["paper"][1], after["lagrangian"][1])  # the slip terms differ
    with pytest.raises(ValueError, match="plant must be one of"):
        w.plant_derivative(1.0, pose, v, torque, sc, "printed")


def test_the_plant_solves_the_equation_of_the_autodiff_matrices():
    sc = w.paper_scenario()
    signals = signals_at(sc, 3.0)  # slips on
    for robot, q, v in _random_states(3):
        pose = jnp.stack([q[0] - robot.a * jnp.cos(q[2]), q[1] - robot.a * jnp.sin(q[2]), q[2]])
        torque = jnp.asarray([4.0, -7.0])
        _, accel = lagrangian.plant_rates(signals, pose, v, torque, robot)
        mass, q_mat, g_mat = lagrangian.reduced_matrices(q, robot)
        w_all = jnp.concatenate([v, signals.slip_vel])
        net = (
            torque
            - signals.disturbance
            - q_mat @ signals.slip_acc[:2]
            - g_mat[:, 0] * signals.slip_acc[2]
            - lagrangian.velocity_force(q, w_all, robot)
        )
        np.testing.assert_allclose(accel, np.linalg.solve(mass, net), rtol=1e-12, atol=1e-12)


def test_the_lateral_slip_term_has_the_opposite_sign_and_the_wheels_mass():
    """(12) prints C η̇ = m_G (r/2) ω η̇ [1, 1]; the kinetic energy gives -(m_G + 2 m_W)."""
    for robot, q, v in _random_states(3):
        eta_dot = 0.4
        with_slip = lagrangian.velocity_force(
            q, jnp.concatenate([v, jnp.asarray([0, 0, eta_dot])]), robot
        )
        without = lagrangian.velocity_force(q, jnp.concatenate([v, jnp.zeros(3)]), robot)
        omega = robot.r * (v[0] - v[1]) / (2 * robot.b)
        expected = -(robot.m_g + 2 * robot.m_w) * robot.r / 2 * omega * eta_dot
        np.testing.assert_allclose(with_slip - without, [expected, expected], rtol=1e-12)
