"""Motor torque limits: saturation, what trajectories and costs record, anti-windup."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_finite, flat

import wmrjax as w
from wmrjax.control.kinematic_law import (
    adaptation_weight,
    bounded_feedback,
    braking_speed,
    velocity_command,
    velocity_command_and_rate,
)
from wmrjax.model.kinematics import heading, pose_rate
from wmrjax.model.signals import TargetState, signals_at
from wmrjax.registry import SATURATIONS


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
    assert np.all(np.asarray(conditional.controller_state.y_hat[frozen]) == 0.0)
    assert np.all(np.asarray(conditional.controller_state.gamma_hat[frozen]) == 0.0)
    assert paper.controller_state.y_hat[first_free] > 0.0  # the paper's law winds up meanwhile,
    assert paper.diverged and not conditional.diverged  # and loses the target within 1 s


@pytest.mark.parametrize("adaptation", ["conditional", "bounded"])
def test_without_a_limit_the_saturation_aware_laws_change_nothing(adaptation):
    scenario = w.paper_scenario()
    a = w.tracking_cost(w.Gains.paper(), scenario, t_final=3.0)
    b = w.tracking_cost(w.Gains.paper(), scenario, t_final=3.0, adaptation=adaptation)
    np.testing.assert_array_equal(a.loss, b.loss)


def test_braking_speed_is_sqrt_2aC_and_infinite_without_a_limit():
    model = w.torque_limited(w.paper_scenario(), limit=20.0).estimate
    assert braking_speed(model) == pytest.approx(3.2616, rel=1e-4)  # as docs/model.md says
    assert braking_speed(w.paper_scenario().estimate) == np.inf
    assert_finite(jax.grad(braking_speed)(w.paper_scenario().estimate))  # no inf·0 unlimited


def test_bounded_feedback_is_the_identity_near_zero_and_stays_under_the_limit():
    limit = jnp.asarray(3.0)
    slope = jax.jacfwd(bounded_feedback)(jnp.zeros(2), limit)
    np.testing.assert_array_equal(slope, np.eye(2))  # finite at 0 as well
    for feedback in (jnp.array([30.0, -4.0]), jnp.array([0.1, 0.2]), jnp.array([-1e4, 1e3])):
        bounded = bounded_feedback(feedback, limit)
        assert np.linalg.norm(bounded) < 3.0
        cross = bounded[0] * feedback[1] - bounded[1] * feedback[0]
        assert abs(cross) <= 1e-12 * float(np.linalg.norm(feedback) ** 2)  # direction kept
        assert float(bounded @ feedback) > 0
    feedback = jnp.array([30.0, -4.0])
    np.testing.assert_array_equal(bounded_feedback(feedback, jnp.inf), feedback)
    assert np.isfinite(jax.grad(lambda u: bounded_feedback(feedback, u).sum())(jnp.inf))


def test_adaptation_weight_fades_out_smoothly_as_the_bound_binds():
    limit = jnp.asarray(2.0)
    weight = jax.vmap(adaptation_weight, (0, None))
    norms = jnp.linspace(0.0, 3.0, 3001)
    values = np.asarray(weight(jnp.stack([norms, jnp.zeros_like(norms)], axis=1), limit))
    assert np.all(values[norms <= 1.0] == 1.0) and np.all(values[norms >= 2.0] == 0.0)
    assert np.all(np.diff(values) <= 0) and np.abs(np.diff(values)).max() < 2e-3  # continuous
    slope = jax.grad(adaptation_weight)(jnp.array([1.0, 0.0]), limit)
    np.testing.assert_array_equal(slope, 0.0)  # C¹: flat where it starts to fade
    assert adaptation_weight(jnp.array([1e6, 0.0]), jnp.inf) == 1.0


@pytest.mark.parametrize("kinematic_law", [w.TargetLaw(), w.LookAheadLaw()], ids=["paper", "point"])
def test_bounded_command_derivative_is_exact_where_the_bound_binds(kinematic_law):
    scenario = w.torque_limited(w.paper_scenario(), limit=20.0)
    gains, model = w.Gains.paper(), scenario.estimate
    limit = braking_speed(model)
    pose, wheel_speed, gamma_hat, gamma_rate = (
        jnp.array([0.3, -0.2, 0.1]),
        jnp.array([40.0, 30.0]),
        jnp.asarray(0.4),
        jnp.asarray(0.7),
    )
    target = signals_at(scenario, jnp.asarray(0.5)).target
    pose_dot = pose_rate(wheel_speed, jnp.zeros(3), model, heading(pose[2], gains.kappa))
    _, error = velocity_command(target, pose, gamma_hat, gains, model)
    assert np.linalg.norm(gains.lam * error) > 2 * limit  # the bound binds here

    def command_at(dt):
        moved = TargetState(target.pos + target.vel * dt, target.vel + target.acc * dt, target.acc)
        v_c, _ = velocity_command(
            moved,
            pose + pose_dot * dt,
            gamma_hat + gamma_rate * dt,
            gains,
            model,
            speed_limit=limit,
            kinematic_law=kinematic_law,
        )
        return v_c

    v_c, v_c_dot, _ = velocity_command_and_rate(
        target,
        pose,
        wheel_speed,
        gamma_hat,
        gamma_rate,
        gains,
        model,
        heading(pose[2], gains.kappa),
        speed_limit=limit,
        kinematic_law=kinematic_law,
    )
    np.testing.assert_allclose(v_c, command_at(0.0), rtol=1e-14)
    central = (command_at(1e-6) - command_at(-1e-6)) / 2e-6
    np.testing.assert_allclose(v_c_dot, central, rtol=1e-6)


@pytest.mark.slow
def test_bounded_gradients_are_finite_in_the_model_without_a_limit():
    scenario = w.paper_scenario()

    def loss(estimate):
        costs = w.tracking_cost(
            w.Gains.paper(), scenario._replace(estimate=estimate), adaptation="bounded", t_final=0.5
        )
        return costs.loss

    assert_finite(jax.grad(loss)(scenario.estimate))


def test_bounded_command_keeps_the_approach_short_of_the_target_at_20_Nm():
    scenario = w.torque_limited(w.paper_scenario(), limit=20.0)
    gains = w.Gains.paper()._replace(lam=jnp.full(2, 6.0))
    runs = {
        adaptation: w.simulate(gains, scenario, adaptation=adaptation, t_final=20.0)
        for adaptation in ("conditional", "bounded")
    }
    conditional, bounded = runs["conditional"], runs["bounded"]
    assert conditional.diverged  # runs P past the target onto the axle line
    assert not bounded.diverged and np.abs(np.asarray(bounded.error[10_000:])).max() < 0.1
    feedback = np.linalg.norm(6.0 * np.asarray(bounded.error), axis=1)
    first_free = np.argmax(feedback <= float(braking_speed(scenario.estimate)))
    assert first_free > 500  # the approach binds until here, and meanwhile
    assert np.all(
        np.asarray(bounded.controller_state.gamma_hat[: first_free - 1]) == 0.0
    )  # Γ̂ stays frozen
    assert (
        conditional.controller_state.gamma_hat[first_free - 1] > 0.1
    )  # which conditional integration alone
    assert (
        bounded.controller_state.gamma_hat[first_free + 200] > 0.0
    )  # does not do; it adapts after


@pytest.mark.parametrize(
    "saturation, adaptation, kinematic_law",
    [
        ("hard", "conditional", "paper"),
        ("smooth", "conditional", "paper"),
        ("hard", "bounded", "paper"),
        ("hard", "bounded", "point"),
    ],
)
def test_gradients_are_finite_through_saturated_stretches(saturation, adaptation, kinematic_law):
    scenario = w.torque_limited(w.paper_scenario(), limit=20.0)

    def loss(gains):
        costs = w.tracking_cost(
            gains,
            scenario,
            adaptation=adaptation,
            kinematic_law=kinematic_law,
            saturation=saturation,
            t_final=1.0,
        )
        return costs.loss

    grads = flat(jax.jacfwd(loss)(w.Gains.paper()))  # forward mode, as the tuner
    assert np.all(np.isfinite(grads)) and np.abs(grads).max() > 0


def test_the_controller_scales_to_its_model_and_the_plant_clips_to_the_robot():
    scenario = w.torque_limited(w.paper_scenario(), limit=30.0, model_limit=50.0)
    tr = w.simulate(w.Gains.paper(), scenario, adaptation="conditional", t_final=0.5)
    commanded, applied = np.asarray(tr.commanded_torque), np.asarray(tr.torque)
    assert np.abs(commanded).max() == pytest.approx(50.0, rel=1e-12)
    assert np.abs(applied).max() == pytest.approx(30.0, rel=1e-12)
    np.testing.assert_allclose(applied, np.clip(commanded, -30.0, 30.0))
    assert tr.controller_state.y_hat[50] == 0.0  # it believes in 50 N·m, and freezes above that
