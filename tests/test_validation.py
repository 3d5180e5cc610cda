import math

import jax.numpy as jnp
import pytest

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
    bad = sc._replace(slip=sc.slip._replace(amp=jnp.array([math.nan, 0.0, 0.0])))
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
    with pytest.raises(ValueError, match="cost.effort_weight"):
        w.tracking_cost(w.Gains.paper(), w.paper_scenario(), w.CostConfig(effort_weight=-1.0))


def test_gains_json_roundtrip(tmp_path):
    path = tmp_path / "gains.json"
    w.Gains.paper().save(path)
    back = w.Gains.load(path)
    assert back.to_dict() == w.Gains.paper().to_dict()
    path.write_text('{"lam": [1, 1]}')
    with pytest.raises(ValueError, match="missing"):
        w.Gains.load(path)
