"""The two kinematic laws: h at ζ (the paper's (15)) and h at ζ_d (the velocity of P)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from tuning.evaluation import named_scenarios
from wmrjax.control.kinematic_law import (
    adaptation_weight,
    target_in_body,
    tracking_error,
    velocity_command,
)
from wmrjax.model.kinematics import heading, pose_rate
from wmrjax.model.signals import TargetState, signals_at
from wmrjax.sim.divergence import health

GAINS = w.Gains.paper()._replace(lam=jnp.array([2.0, 3.0]))  # distinct entries: Λ is no scalar
MODEL = w.RobotParams()
TARGET = TargetState(jnp.array([1.2, 0.7]), jnp.array([0.4, -0.3]), jnp.zeros(2))
GAMMA_HAT = jnp.asarray(0.3)


def command_and_error_rate(law: str, pose: jax.Array):
    """(v_c, e, ė, ω): the command, and the error's rate and the yaw rate if the
    slip-free wheels follow it."""
    law = w.KinematicLaw.of(law)
    v_c, e = velocity_command(TARGET, pose, GAMMA_HAT, GAINS, MODEL, kinematic_law=law)
    pose_dot = pose_rate(v_c, jnp.zeros(3), MODEL, heading(pose[2], GAINS.kappa))

    def error(pose_, target_pos):
        target = TARGET._replace(pos=target_pos)
        zeta, _ = target_in_body(target, pose_, heading(pose_[2], GAINS.kappa))
        return tracking_error(zeta, MODEL)

    _, e_dot = jax.jvp(error, (pose, TARGET.pos), (pose_dot, TARGET.vel))
    return v_c, e, e_dot, pose_dot[2]


@pytest.mark.parametrize("pose", [[0.0, 0.0, 0.3], [0.4, -0.2, -1.1], [1.0, 1.5, 2.0]])
def test_each_law_gives_its_error_dynamics(pose):
    def robust_term(e):
        return GAMMA_HAT * w.SmoothLayers().direction(e, GAINS.varsigma)

    _, e, e_dot, _ = command_and_error_rate("paper", jnp.asarray(pose))
    np.testing.assert_allclose(e_dot, -GAINS.lam * e - robust_term(e), atol=1e-12)
    _, e, e_dot, omega = command_and_error_rate("point", jnp.asarray(pose))
    rotation = omega * jnp.array([e[1], -e[0]])
    assert np.linalg.norm(rotation) > 0.01  # the term the point law leaves is there
    expected = rotation - GAINS.lam * e - robust_term(e)
    np.testing.assert_allclose(e_dot, expected, atol=1e-12)
    assert float(e @ rotation) == pytest.approx(0.0, abs=1e-12)  # it only turns e


def test_the_laws_agree_where_the_error_is_zero():
    theta = 0.4
    tracked = TARGET.pos - MODEL.c * jnp.array([np.cos(theta), np.sin(theta)])  # P on D
    pose = jnp.array([tracked[0], tracked[1], theta])
    v_paper, e, _, _ = command_and_error_rate("paper", pose)
    v_point, _, _, _ = command_and_error_rate("point", pose)
    assert np.abs(np.asarray(e)).max() < 1e-12
    np.testing.assert_allclose(v_point, v_paper, rtol=1e-12)


def test_only_the_paper_law_is_singular_on_the_axle_line():
    pose = jnp.array([TARGET.pos[0], TARGET.pos[1] + 0.8, 0.0])  # D beside M: ζ = (0, -0.8)
    v_paper, _, _, _ = command_and_error_rate("paper", pose)
    v_point, e, e_dot, omega = command_and_error_rate("point", pose)
    assert np.abs(np.asarray(v_paper)).max() > 1e4  # held finite by ZETA1_GUARD only
    assert np.abs(np.asarray(v_point)).max() < 100.0
    assert float(e @ e_dot) < 0.0  # and ‖e‖ falls


def test_the_braking_bound_limits_only_the_point_laws_closing_speed():
    pose, limit = jnp.array([-1.0, 2.5, 0.2]), jnp.asarray(1.5)  # e = (1.3, -2.2) m

    def forward_and_yaw(law, speed_limit):
        v_c, e = velocity_command(
            TARGET,
            pose,
            jnp.asarray(0.0),
            GAINS,
            MODEL,
            speed_limit=speed_limit,
            kinematic_law=w.KinematicLaw.of(law),
        )
        r, b = MODEL.r, MODEL.b
        return np.array([r * (v_c[0] + v_c[1]) / 2, r * (v_c[0] - v_c[1]) / (2 * b)]), e

    (free, e), (bound, _) = forward_and_yaw("point", None), forward_and_yaw("point", limit)
    assert np.all(np.abs(GAINS.lam * e) > limit)  # both components ask for more than the bound
    target_forward = target_in_body(TARGET, pose, heading(pose[2], GAINS.kappa))[1][0]
    assert abs(bound[0] - target_forward) < limit < abs(free[0] - target_forward)
    assert bound[1] == pytest.approx(free[1], rel=1e-12)  # the yaw rate is not braked
    (free, _), (bound, _) = forward_and_yaw("paper", None), forward_and_yaw("paper", limit)
    assert abs(bound[1]) < 0.5 * abs(free[1])  # the paper's law bounds the whole vector


def test_the_point_law_brakes_and_fades_adaptation_on_the_forward_feedback_only():
    feedback = jnp.array([0.2, 9.0])  # m/s: a small closing speed, a large lateral one
    paper, point = w.TargetLaw(), w.LookAheadLaw()
    np.testing.assert_array_equal(paper.braked_part(feedback), feedback)
    np.testing.assert_array_equal(point.braked_part(feedback), feedback[:1])
    limit = jnp.asarray(3.0)
    assert adaptation_weight(point.braked_part(feedback), limit) == 1.0
    assert adaptation_weight(paper.braked_part(feedback), limit) == 0.0
    with pytest.raises(ValueError, match=r"kinematic_law must be one of \['paper', 'point'\]"):
        w.Robust(kinematic_law="unicycle")


def test_the_names_are_the_kinematic_law_objects():
    assert w.KinematicLaw.of("paper") == w.TargetLaw() and w.TargetLaw().singular
    assert w.KinematicLaw.of("point") == w.LookAheadLaw() and not w.LookAheadLaw().singular
    point = w.FeedbackLinearization(kinematic_law="point")
    assert point == w.FeedbackLinearization(kinematic_law=w.LookAheadLaw())
    assert hash(point) == hash(w.FeedbackLinearization(kinematic_law=w.LookAheadLaw()))
    assert not point.singular and w.FeedbackLinearization().singular
    assert point.kinematic_law.shorthand() == "point"


def beside_the_target(gap: float) -> w.Scenario:
    """The paper scenario with the robot started 1 m beside its target, `gap` m behind it."""
    scenario = w.paper_scenario()
    start = signals_at(scenario, jnp.asarray(0.0)).target.pos
    return scenario._replace(pose0=jnp.array([start[0] - gap, start[1] + 1.0, 0.0]))


@pytest.mark.slow
def test_only_the_paper_law_has_a_singular_margin_and_a_barrier():
    scenario = beside_the_target(0.0)
    signals = signals_at(scenario, jnp.asarray(0.0))
    state = (scenario.pose0, jnp.zeros(2), w.AdaptiveGains.zeros(jnp.float64), scenario.estimate)
    reason, margins = health(signals, *state, w.DivergenceLimits())
    assert reason == w.Reason.SINGULAR and margins.zeta1 < 0
    reason, margins = health(signals, *state, w.DivergenceLimits(), singular=False)
    assert reason == w.Reason.NONE and margins.zeta1 == np.inf

    near = beside_the_target(0.1)  # ζ1 = 0.1 m: inside the paper's barrier, not yet singular
    cost = jax.tree.map(jnp.asarray, w.CostConfig())

    def costs(cost, law):
        return w.tracking_cost(GAINS, near, cost, kinematic_law=law, t_final=0.2)

    assert costs(cost, "paper").barrier > 0.0 and costs(cost, "point").barrier == 0.0
    grads = jax.grad(lambda c: costs(c, "point").loss)(cost)
    assert all(np.isfinite(g) for g in jax.tree.leaves(grads))  # barrier_width included


def test_the_point_law_tracks_a_target_that_starts_on_the_axle_line():
    scenario = beside_the_target(0.0)
    paper = w.simulate(GAINS, scenario, t_final=2.0)
    assert paper.diverged and paper.reason == w.Reason.SINGULAR and paper.t_diverged == 0.0
    point = w.simulate(GAINS, scenario, kinematic_law="point", t_final=2.0)
    assert not point.diverged
    distance = np.linalg.norm(np.asarray(point.error), axis=1)
    assert distance[0] > 0.9 and distance[-1] < 0.05


@pytest.mark.slow
def test_the_point_law_keeps_a_slip_onset_that_the_paper_law_loses_at_20_Nm():
    scenario = w.torque_limited(named_scenarios()["slip_6_12s_x1.2"], limit=20.0)
    runs = {
        law: w.simulate(w.Gains.paper(), scenario, adaptation="bounded", kinematic_law=law)
        for law in ("paper", "point")
    }
    paper, point = runs["paper"], runs["point"]
    assert paper.diverged and paper.reason == w.Reason.SINGULAR and 6.0 < paper.t_diverged < 7.0
    assert not point.diverged
    distance = np.linalg.norm(np.asarray(point.error), axis=1)
    assert distance[6_000:12_000].max() < 0.6  # the slip window (6-12 s), a motor at its limit
    assert distance[14_000:].max() < 0.01  # and the target held again 2 s after it
