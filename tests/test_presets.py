import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_trees_equal

import wmrjax as w
from wmrjax.model.scenario import slip_at, target_at


def test_figure_eight_crosses_its_center_twice_a_lap():
    sc = w.figure_eight(center=(3.0, 1.0), size=(2.0, 1.0), period=8.0)
    for t in (0.0, 4.0, 8.0):
        np.testing.assert_allclose(target_at(sc.target, jnp.asarray(t))[0], [3.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(target_at(sc.target, jnp.asarray(2.0))[0], [5.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(sc.slip.amp, w.paper_scenario().slip.amp)  # slips untouched


def test_slip_window_scales_and_bounds_the_slips():
    sc = w.slip_window(t_on=6.0, t_off=12.0, scale=1.2)
    paper = w.paper_scenario().slip
    for t in (5.9, 12.1):
        np.testing.assert_array_equal(slip_at(sc.slip, jnp.asarray(t))[0], 0.0)
    np.testing.assert_allclose(
        slip_at(sc.slip, jnp.asarray(8.0))[0], 1.2 * slip_at(paper, jnp.asarray(8.0))[0]
    )


def test_heavier_robot_changes_the_plant_not_the_model():
    base = w.paper_scenario()
    sc = w.heavier_robot(factor=1.5)
    np.testing.assert_allclose(sc.robot.m_g, 1.5 * base.robot.m_g)
    np.testing.assert_allclose(sc.robot.r, base.robot.r)
    np.testing.assert_array_equal(sc.estimate.m_g, base.estimate.m_g)


def test_presets_compose_and_vmap_into_a_valid_batch():
    batch = jax.vmap(lambda f: w.heavier_robot(w.figure_eight(), factor=f))(jnp.array([1.0, 2.0]))
    loop = [w.heavier_robot(w.figure_eight(), factor=f) for f in (1.0, 2.0)]
    assert_trees_equal(batch, w.stack_scenarios(loop))  # vmap: a loop, to the bit
    costs = w.tracking_cost_batch(w.Gains.paper(), batch, t_final=0.5)
    assert costs.loss.shape == (2,) and np.all(np.isfinite(costs.loss))
    assert costs.rms_torque[1] > costs.rms_torque[0]  # the heavier robot needs more torque


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: w.figure_eight(period=0), "figure_eight needs a finite period > 0, got 0"),
        (lambda: w.figure_eight(period=float("inf")), "period > 0, got inf"),
        (lambda: w.heavier_robot(factor=-1.0), "heavier_robot needs a finite factor > 0"),
    ],
)
def test_bad_preset_numbers_are_refused_where_given(make, message):
    with pytest.raises(ValueError, match=message):
        make()
