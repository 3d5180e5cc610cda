import numpy as np
import pytest

from wmrjax import RobotParams, coriolis_matrix, mass_matrix
from wmrjax.model.robot import coriolis_force, mass_solve, slip_coupling_entries


def test_mass_matrix_table1_by_hand():
    # m11 = 10(0.000625 + 0.0004) + 0.01·5.1 + 2·0.0025 + 0.1; m12 = 10(0.000625 - 0.0004) - 0.051
    expected = np.array([[0.16625, -0.04875], [-0.04875, 0.16625]])
    np.testing.assert_allclose(mass_matrix(RobotParams()), expected, rtol=1e-12)


def test_coriolis_matrix_table1_by_hand():
    v = np.array([12.0, 4.0])
    mu = 0.05 * (12.0 - 4.0) / 0.5  # 0.8 rad/s
    coef = 10 * 0.2 * 0.05**2 / 0.5 * mu  # m_G a r²/(2b) · μ
    expected = np.array([[0.0, coef], [-coef, 0.0]])
    np.testing.assert_allclose(coriolis_matrix(RobotParams(), v), expected, rtol=1e-12)
    np.testing.assert_allclose(coriolis_force(RobotParams(), v, v), expected @ v, rtol=1e-12)


def test_property2_skew_symmetry():
    # M is constant, so Ṁ - 2B is skew exactly when B is: x^T B x = 0 for all x.
    rng = np.random.default_rng(0)
    for _ in range(5):
        b = np.asarray(coriolis_matrix(RobotParams(), rng.normal(size=2) * 20))
        x = rng.normal(size=2)
        assert abs(x @ b @ x) < 1e-14
        np.testing.assert_allclose(b, -b.T)


def test_q_uses_the_dimensionally_corrected_yaw_term():
    q1, q2 = slip_coupling_entries(RobotParams())
    np.testing.assert_allclose([q1, q2], [1.225, -0.975], rtol=1e-12)


def test_mass_solve_inverts_mass_matrix():
    f = np.array([1.5, -0.3])
    np.testing.assert_allclose(
        mass_solve(RobotParams(), f), np.linalg.solve(mass_matrix(RobotParams()), f), rtol=1e-12
    )


def test_scaled_inertia_keeps_geometry():
    est = RobotParams().scaled_inertia(0.8)
    assert est.m_g == pytest.approx(8.0) and est.i_d == pytest.approx(0.04)
    assert (est.a, est.b, est.c, est.r) == (0.2, 0.25, 0.5, 0.05)
