"""The Numba baseline integrates the NumPy model's closed loop, in its full and its lean
form, and all agree with wmrjax."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from experiments import numba_model, numpy_model

pytest.importorskip("numba")

T_FINAL, DT = 0.55, 1e-3  # s


@pytest.fixture(scope="module")
def case():
    """Four sampled scenarios, the paper's gains flat, and the Numba final states (9, 4)
    of the full form and of the lean one.

    Their slip windows open at 0.1 s and close inside the horizon, with a hard edge and
    three smooth ones, so that the window and its rate take part. The horizon is 5 of
    the lean form's blocks and part of a sixth, so that the sines are evaluated anew and
    a block ends early.
    """
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), 4)
    slip = scenarios.slip._replace(
        t_on=jnp.full(4, 0.1),
        t_off=jnp.array([0.3, 0.35, 0.4, 0.45]),
        ramp=jnp.array([0.0, 0.02, 0.05, 0.1]),
    )
    scenarios = scenarios._replace(slip=slip)
    gains = np.concatenate([np.ravel(x) for x in w.Gains.paper()])
    table = numba_model.parameter_table(numpy_model.scenario_arrays(scenarios))
    final = numba_model.rollout(table, gains, DT, round(T_FINAL / DT))
    lean = numba_model.rollout(table, gains, DT, round(T_FINAL / DT), lean=True)
    return scenarios, gains, final, lean


def test_numba_model_is_the_numpy_model(case):
    scenarios, gains, final, _ = case
    arrays = numpy_model.scenario_arrays(scenarios)
    reference = numpy_model.rollout(arrays, gains, DT, round(T_FINAL / DT))
    assert final.shape == reference.shape == (9, 4)
    np.testing.assert_allclose(final, reference, rtol=1e-10, atol=0)


def test_both_forms_give_the_jax_costs(case):
    scenarios, _, final, lean = case
    costs = w.tracking_cost_batch(w.Gains.paper(), scenarios, t_final=T_FINAL, dt=DT)
    healthy = ~np.asarray(costs.diverged)
    assert healthy.all()
    reference = np.stack([np.asarray(costs.error), np.asarray(costs.torque)])
    for form in (final, lean):
        np.testing.assert_allclose(form[7:9], reference, rtol=1e-10, atol=0)


def test_the_lean_form_is_the_full_one(case):
    _, _, final, lean = case
    np.testing.assert_allclose(lean, final, rtol=1e-10, atol=1e-12)


def test_parameter_table_has_one_column_per_name():
    arrays = numpy_model.scenario_arrays(w.sample_scenarios(jax.random.PRNGKey(1), 3))
    table = numba_model.parameter_table(arrays)
    assert table.shape == (3, len(numba_model.COLUMNS))
    np.testing.assert_array_equal(
        table[:, numba_model.COLUMNS.index("pose0[2]")], arrays["pose0"][:, 2]
    )
    np.testing.assert_array_equal(table[:, numba_model.COLUMNS.index("est_r")], arrays["est_r"])
