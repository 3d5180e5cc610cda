"""Identification from a logged run: estimates, standard errors, identifiability, and the
files the tuner reads."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wmrjax import Gains, PaperPlant, figure_eight, paper_scenario, simulate
from wmrjax.identification.dynamics import DYNAMICS, dynamics_of
from wmrjax.identification.identify import _covariance, identify
from wmrjax.identification.leaves import default_domain, guess_scenario
from wmrjax.identification.prediction import prediction_error
from wmrjax.identification.replay import replay
from wmrjax.identification.spread import draws_around, load_identified
from wmrjax.identification.verdict import verdict
from wmrjax.identification.windows import Windows
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory


def _guess():
    return figure_eight(guess_scenario())  # turning excites B(v)


@pytest.fixture(scope="module")
def truth():
    paper = figure_eight(paper_scenario())
    return paper._replace(robot=paper.robot.scaled_inertia(1.3))


@pytest.fixture(scope="module")
def log(truth):
    trajectory = simulate(Gains.paper(), truth, dt=1e-3, t_final=20.0)
    return log_from_trajectory(trajectory, seed=3)


@pytest.fixture(scope="module")
def fit(log):
    # the paper's slip and disturbance frequencies known (the default): this module tests
    # the fit, its standard errors and files; tests/test_identify_global.py the search
    return identify(log, _guess())


def _entry(fit, name):
    i = fit.names.index(name)
    return fit.estimate[i], fit.stderr[i], fit.identifiable[i]


@pytest.mark.slow
def test_the_dynamics_and_the_excited_slips_are_found(fit, truth):
    true_dynamics = np.asarray(dynamics_of(truth.robot))
    # 20 s pin them to 5 %, and their standard errors within the verdict's 2.5 %
    assert np.all(np.abs(fit.dynamics / true_dynamics - 1) < 0.05), (fit.dynamics, true_dynamics)
    assert np.all(fit.dynamics_stderr < 0.025 * np.abs(true_dynamics)), fit.dynamics_stderr
    assert np.all(np.abs(fit.dynamics - true_dynamics) <= 4 * fit.dynamics_stderr)
    for name, value in [
        ("robot.m_g", 13.0),
        ("slip.amp1", 2.0),
        ("slip.amp2", 1.5),
        ("slip.bias3", 0.5),
        ("disturbance.bias1", 3.0),
    ]:
        estimate, stderr, identifiable = _entry(fit, name)
        assert identifiable and abs(estimate - value) <= 4 * stderr, (name, estimate, stderr)
    # the model explains the log down to its noise
    assert np.all((0.8 < fit.residual_rms_sigma) & (fit.residual_rms_sigma < 1.25))
    assert fit.windows_left_out >= 1  # the transient's torques are faster than 100 Hz


@pytest.mark.slow
def test_an_entry_the_log_cannot_see_is_flagged(fit):
    estimate, stderr, identifiable = _entry(fit, "slip.amp3")  # η̇'s sinusoid is sin(0)
    assert not identifiable and stderr == np.inf and estimate == 0.0
    assert fit.robot_stderr()["m_g"] > 0 and fit.converged and not fit.at_bound.any()


@pytest.mark.slow
def test_identified_json_round_trips_for_the_tuner(fit, tmp_path):
    data = fit.to_dict()
    text = json.dumps(data, allow_nan=False)  # strict JSON: no inf or NaN
    (tmp_path / "identified.json").write_text(text)
    scenario, spread = load_identified(tmp_path / "identified.json")
    for a, b in zip(jax.tree.leaves(scenario), jax.tree.leaves(fit.scenario), strict=True):
        np.testing.assert_array_equal(a, b)
    assert set(data["robot"]) >= {"m_g", "i_g", "i_w", "a", "b", "r"}
    assert data["robot_stderr"]["m_g"] == pytest.approx(_entry(fit, "robot.m_g")[1])
    assert spread["robot.m_g"]["kind"] == "Positive"
    assert spread["slip.amp"]["stderr"][2] is None  # not identifiable: not spread
    assert set(data["dynamics"]) == set(DYNAMICS)


@pytest.mark.slow
def test_the_identified_model_predicts_closer(fit, log):
    before = prediction_error(_guess(), log)
    after = prediction_error(fit.scenario, log)
    assert after < before / 5, (before, after)
    assert fit.prediction == (2.0, before, after)  # what the verdict compares


@pytest.mark.slow
def test_the_verdict_passes_the_projects_own_log(fit):
    assert verdict(fit) == (False, (), "", ())
    assert np.all(fit.base_residual_rms_sigma > 10)  # the guess does not explain it
    assert fit.to_dict()["verdict"]["failed"] is False


@pytest.mark.slow
def test_draws_around_spread_by_the_standard_errors(fit):
    spread = fit.to_dict()["spread"]
    draws = draws_around(fit.scenario, spread, jax.random.PRNGKey(0), 256, widen=2.0)
    m_g = np.asarray(draws.robot.m_g)
    assert np.all(m_g > 0)
    stderr = fit.robot_stderr()["m_g"]
    assert np.std(m_g) == pytest.approx(2 * stderr, rel=0.2)
    np.testing.assert_array_equal(draws.slip.amp[:, 2], fit.scenario.slip.amp[2])  # kept
    np.testing.assert_array_equal(draws.robot.a, fit.scenario.robot.a)  # not fitted
    same = draws_around(fit.scenario, spread, jax.random.PRNGKey(0), 3, widen=0.0)
    np.testing.assert_array_equal(same.robot.m_g, jnp.full(3, fit.scenario.robot.m_g))


@pytest.mark.slow
def test_bad_settings_are_named(log):
    with pytest.raises(ValueError, match="at least 2 samples per window"):
        Windows.of(log, 0.01, LogNoise())
    with pytest.raises(ValueError, match="does not resolve its torques"):
        Windows.of(log, 0.5, LogNoise(), torque_curvature=-1.0)
    with pytest.raises(ValueError, match="noise level must be > 0"):
        Windows.of(log, 0.5, LogNoise(pose_m=0.0))
    with pytest.raises(ValueError, match="no default box for 'target.p0'"):
        default_domain("target.p0", paper_scenario())


def test_the_covariance_is_that_of_linear_least_squares():
    rng = np.random.default_rng(0)
    jacobian = rng.standard_normal((200, 3)) * np.array([[1.0, 100.0, 0.01]])
    residual = rng.standard_normal(200)
    covariance, identifiable = _covariance(jacobian, residual)
    expected = np.linalg.inv(jacobian.T @ jacobian) * (residual @ residual) / (200 - 3)
    np.testing.assert_allclose(covariance, expected, rtol=1e-10)
    assert identifiable.all()
    collinear = np.column_stack([jacobian, 2 * jacobian[:, 0]])  # one direction unseen
    _, identifiable = _covariance(collinear, residual)
    np.testing.assert_array_equal(identifiable, [False, True, True, False])


@pytest.mark.slow
def test_replay_works_under_jit_vmap_and_grad(log, truth):
    data = Windows.of(log, 0.5, LogNoise())
    t, torque = jnp.asarray(data.t[-1, :8]), jnp.asarray(data.torque[-1, :8])
    x0 = jnp.asarray(data.measured[-1, 0])

    def final_speed(m_g):
        scenario = truth._replace(robot=truth.robot._replace(m_g=m_g))
        return replay(scenario, PaperPlant(), x0, t, torque, 2)[-1, 3]

    gradient = jax.jit(jax.grad(final_speed))(jnp.asarray(13.0))
    assert np.isfinite(gradient) and gradient != 0
    eager = jax.grad(final_speed)(jnp.asarray(13.0))
    np.testing.assert_allclose(gradient, eager, rtol=1e-12)  # jit: eager
    central = (final_speed(13.0 + 1e-4) - final_speed(13.0 - 1e-4)) / 2e-4
    np.testing.assert_allclose(gradient, central, rtol=1e-6)  # grad: a central difference
    starts = jnp.stack([x0, jnp.asarray(data.measured[-2, 0])])
    batched = jax.vmap(lambda x: replay(truth, PaperPlant(), x, t, torque, 2))(starts)
    assert batched.shape == (2, len(t), 5)
    for start, row in zip(starts, batched, strict=True):  # vmap: a loop
        alone = replay(truth, PaperPlant(), start, t, torque, 2)
        np.testing.assert_allclose(row, alone, rtol=1e-12)


@pytest.mark.slow
def test_inertias_the_dynamics_cannot_tell_apart_are_flagged(log):
    # M holds I_G + 2 I_D and m_W r² + I_W only: each pair is one direction of the data
    leaves = ("robot.m_g", "robot.i_g", "robot.i_d", "robot.i_w", "robot.m_w", "slip.amp")
    fit = identify(log, _guess(), leaves)
    flagged = {name for name, ok in zip(fit.names, fit.identifiable, strict=True) if not ok}
    assert flagged == {"robot.i_g", "robot.i_d", "robot.i_w", "robot.m_w", "slip.amp3"}
    assert _entry(fit, "robot.m_g")[2]
