"""The RK4 rollout against scipy's DOP853 on a smooth scenario, and against the NumPy model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import dop853, with_slip, with_target

import wmrjax as w
from experiments import numpy_model


def _smooth_scenario():
    sc = with_slip(
        w.paper_scenario(),
        bias=jnp.array([0.0, 0.0, 0.1]),
        amp=jnp.array([0.3, 0.2, 0.0]),
        t_on=jnp.asarray(-1.0),
    )
    return with_target(
        sc,
        p0=jnp.array([2.0, -0.5]),
        amp=jnp.array([0.5, 0.5]),
        freq=jnp.array([0.5, 0.5]),
        phase=jnp.array([0.0, np.pi / 2]),
    )


def test_rk4_rollout_matches_dop853():
    gains, sc, t_final = w.Gains.paper(), _smooth_scenario(), 5.0
    tr = w.simulate(gains, sc, t_final=t_final)
    assert not tr.diverged
    solution, state = dop853(w.Robust(), gains, sc, w.Settings(t_final=t_final))
    ref = state(solution.y[:, -1])
    np.testing.assert_allclose(tr.pose[-1], ref.pose, atol=1e-6)
    np.testing.assert_allclose(tr.wheel_speed[-1], ref.wheel_speed, atol=1e-6)
    np.testing.assert_allclose(
        [tr.controller_state.gamma_hat[-1], tr.controller_state.y_hat[-1]],
        [ref.control_state.gamma_hat, ref.control_state.y_hat],
        atol=1e-6,
    )


@pytest.mark.slow
def test_numpy_model_gives_the_same_costs_on_slip_windows_that_stop():
    """The benchmark's hand-written baseline: same RK4 steps, so the same numbers to 1e-8.

    Drawn scenarios (curved targets, headings, model mismatch) with slip windows that
    start at 1 s and stop inside the horizon, with a hard and two smooth edges.
    """
    batch = w.sample_scenarios(jax.random.PRNGKey(3), 3)
    slip = batch.slip._replace(
        t_on=jnp.full(3, 1.0), t_off=jnp.array([2.5, 3.5, 4.0]), ramp=jnp.array([0.0, 0.3, 0.5])
    )
    batch = batch._replace(slip=slip)
    dt, t_final = 1e-3, 5.0
    costs = w.tracking_cost_batch(w.Gains.paper(), batch, dt=dt, t_final=t_final)
    assert not np.any(costs.diverged)
    gains = np.concatenate([np.ravel(x) for x in w.Gains.paper()])
    final = numpy_model.rollout(numpy_model.scenario_arrays(batch), gains, dt, round(t_final / dt))
    np.testing.assert_allclose(final[7], costs.error, rtol=1e-8)
    np.testing.assert_allclose(final[8], costs.torque, rtol=1e-8)
