import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import with_slip

import wmrjax as w


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lam", jnp.array([2.0, 0.0])),
        ("k", jnp.array([-1.0, 2.0])),
        ("h", jnp.asarray(0.0)),
        ("psi", jnp.asarray(-5.0)),
        ("varsigma", jnp.asarray(0.0)),
        ("kappa", jnp.asarray(math.nan)),
        ("lam", jnp.array([2.0, 2.0, 2.0])),
    ],
)
def test_bad_gains_name_the_field(field, value):
    gains = w.Gains.paper()._replace(**{field: value})
    with pytest.raises(ValueError, match=f"gains.{field}"):
        w.simulate(gains, w.paper_scenario(), t_final=0.01)


@pytest.mark.parametrize(
    ("dt", "t_final", "name"),
    [(0.0, 1.0, "dt"), (-1e-3, 1.0, "dt"), (1e-3, 1e-4, "t_final"), (math.inf, 1.0, "dt")],
)
def test_bad_timing(dt, t_final, name):
    with pytest.raises(ValueError, match=name):
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), dt=dt, t_final=t_final)


def test_nan_or_inf_in_scenario_names_the_field():
    sc = w.paper_scenario()
    bad = with_slip(sc, amp=jnp.array([math.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="slip.amp"):
        w.simulate(w.Gains.paper(), bad, t_final=0.01)
    bad = sc._replace(disturbance=sc.disturbance._replace(bias=jnp.array([math.inf, 0.0])))
    with pytest.raises(ValueError, match="disturbance.bias"):
        w.tracking_cost(w.Gains.paper(), bad, t_final=0.01)
    bad = sc._replace(estimate=sc.estimate._replace(m_g=jnp.asarray(-1.0)))
    with pytest.raises(ValueError, match="estimate.m_g"):
        w.tracking_cost(w.Gains.paper(), bad, t_final=0.01)


def test_inconsistent_batch_shapes_name_the_field():
    batch = w.stack_scenarios([w.paper_scenario()] * 3)
    bad = batch._replace(pose0=batch.pose0[:2])
    with pytest.raises(ValueError, match="pose0"):
        w.tracking_cost_batch(w.Gains.paper(), bad, t_final=0.01)
    with pytest.raises(ValueError, match="scenario.slip.bias"):
        w.simulate_batch(w.Gains.paper(), w.paper_scenario(), t_final=0.01)


def test_unknown_controller_and_bad_cost():
    with pytest.raises(ValueError, match="controller"):
        w.simulate(w.Gains.paper(), w.paper_scenario(), controller="pid", t_final=0.01)
    with pytest.raises(ValueError, match="layers must be one of"):
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), layers="printed", t_final=0.01)
    with pytest.raises(ValueError, match="cost.effort_weight"):
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), w.CostConfig(effort_weight=-1.0))


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("adaptation", "frozen"),
        ("kinematic_law", "unicycle"),
        ("plant", "printed"),
        ("saturation", "tanh"),
    ],
)
def test_unknown_options_name_the_choices(option, value):
    for fn in (w.simulate, w.tracking_cost_batch):
        scenario = w.paper_scenario()
        if fn is w.tracking_cost_batch:
            scenario = w.stack_scenarios([scenario])
        with pytest.raises(ValueError, match=f"{option} must be one of"):
            fn(w.Gains.paper(), scenario, t_final=0.01, **{option: value})


def test_torque_limits_may_be_infinite_but_not_zero_or_nan():
    base = w.paper_scenario()
    assert math.isinf(base.robot.torque_limit)  # the default: no limit, accepted
    for bad, message in ((0.0, "must be positive"), (-5.0, "must be positive"), (math.nan, "NaN")):
        with pytest.raises(ValueError, match=f"scenario.robot.torque_limit (contains )?{message}"):
            w.simulate(w.Gains.paper(), w.torque_limited(base, limit=bad), t_final=0.01)
    with pytest.raises(ValueError, match="scenario.estimate.torque_limit contains inf"):
        w.simulate(
            w.Gains.paper(), w.torque_limited(base, limit=1.0, model_limit=-math.inf), t_final=0.01
        )


def test_gains_json_roundtrip(tmp_path):
    path = tmp_path / "gains.json"
    w.Gains.paper().save(path)
    back = w.Gains.load(path)
    assert back.to_dict() == w.Gains.paper().to_dict()
    path.write_text('{"lam": [1, 1]}')
    with pytest.raises(ValueError, match="missing"):
        w.Gains.load(path)


def test_a_list_in_a_scenario_names_the_field_and_the_fix():
    sc = w.paper_scenario()
    bad = sc._replace(target=sc.target._replace(p0=[4.0, -0.5]))
    with pytest.raises(
        ValueError, match=r"scenario.target.p0 is a list.*jnp.asarray\(\[4.0, -0.5\]\)"
    ):
        w.simulate(w.Gains.paper(), bad, t_final=0.01)


def test_list_gains_point_to_gains_create():
    gains = w.Gains([2.0, 2.0], [2.0, 2.0], 5.0, 5.0, 0.05, 2.0)
    with pytest.raises(ValueError, match=r"gains.lam is a list.*Gains.create"):
        w.simulate(gains, w.paper_scenario(), t_final=0.01)
    made = w.Gains.create(lam=[2.0, 2.0], k=[2.0, 2.0], h=5.0, psi=5.0, varsigma=0.05, kappa=2.0)
    assert made.to_dict() == w.Gains.paper().to_dict()


def test_a_number_in_place_of_the_cost_explains_the_keywords():
    with pytest.raises(ValueError, match=r"cost must be a wmrjax.CostConfig.*dt=1e-3"):
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), 1e-3)
    with pytest.raises(ValueError, match="limits must be a wmrjax.DivergenceLimits"):
        w.simulate(w.Gains.paper(), w.paper_scenario(), t_final=0.01, limits=(20.0, 0.05))


def test_gains_load_checks_shapes_and_json(tmp_path):
    data = w.Gains.paper().to_dict()
    data["lam"] = 2.0
    path = tmp_path / "scalar.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"scalar.json: gains.lam must have shape \(2,\)"):
        w.Gains.load(path)
    path.write_text('{"lam": [2, 2], "k": ')
    with pytest.raises(ValueError, match="not valid JSON"):
        w.Gains.load(path)


def test_batch_and_single_scenarios_point_to_the_right_function():
    batch = w.sample_scenarios(jax.random.PRNGKey(0), 4)
    with pytest.raises(ValueError, match="batch of 4 scenarios; use simulate_batch"):
        w.simulate(w.Gains.paper(), batch, t_final=0.01)
    with pytest.raises(ValueError, match="single scenario; use simulate"):
        w.tracking_cost_batch(w.Gains.paper(), w.paper_scenario(), t_final=0.01)


def test_negative_ramp_is_refused():
    bad = with_slip(w.paper_scenario(), ramp=jnp.asarray(-0.1))
    with pytest.raises(ValueError, match="slip.ramp"):
        w.tracking_cost(w.Gains.paper(), bad, t_final=0.01)


def test_limits_and_slip_window_arguments():
    tr = w.simulate(
        w.Gains.paper(), w.paper_scenario(), t_final=0.01, limits=w.DivergenceLimits(zeta1_min=0.0)
    )
    assert not tr.diverged  # 0 switches the |ζ1| check off
    with pytest.raises(ValueError, match="limits.error_max"):
        w.simulate(
            w.Gains.paper(), w.paper_scenario(), t_final=0.01, limits=w.DivergenceLimits(0.0)
        )
    with pytest.raises(ValueError, match="t_on < t_off"):
        w.slip_window(t_on=3.0, t_off=2.0)
    sc = w.paper_scenario()
    old_style = w.SlipProfile(*sc.slip[:6])  # six fields, as before the ramp: a hard step
    assert old_style.ramp == 0.0
    w.simulate(w.Gains.paper(), sc._replace(slip=old_style), t_final=0.01)


def test_a_zero_dimensional_array_is_a_step_like_a_number():
    sc, g = w.paper_scenario(), w.Gains.paper()
    from_array = w.tracking_cost(g, sc, dt=jnp.array(1e-3), t_final=0.01)
    from_float = w.tracking_cost(g, sc, dt=1e-3, t_final=0.01)
    np.testing.assert_array_equal(from_array.loss, from_float.loss)
    traj = w.simulate(g, sc, dt=jnp.array(1e-3), t_final=0.01)
    assert traj.t.shape == (11,)
