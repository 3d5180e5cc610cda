"""Time-only signals advanced node by node on the RK4 grid; `materialize` an exact identity."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import assert_trees_close, with_slip

import wmrjax as w
from wmrjax._infra.fusion import materialize
from wmrjax.model.scenario import sinusoid_at, slip_at, target_at
from wmrjax.model.signals import clock, phases_at, rk4_nodes
from wmrjax.sim.integrators import rk4
from wmrjax.sim.rollout import BLOCK_STEPS


def test_signals_at_matches_the_scenario_functions():
    sc, t = w.paper_scenario(), jnp.asarray(3.7)
    u = w.signals_at(sc, t)
    np.testing.assert_array_equal(u.slip_vel, slip_at(sc.slip, t)[0])
    np.testing.assert_array_equal(u.slip_acc, slip_at(sc.slip, t)[1])
    np.testing.assert_array_equal(u.disturbance, sinusoid_at(sc.disturbance, t))
    for got, want in zip(u.target, target_at(sc.target, t), strict=True):
        np.testing.assert_array_equal(got, want)


def _advanced_nodes(sc, first: int, dt: float, n: int):
    """The signals at the RK4 nodes of n steps from step `first`, advanced by rotations."""

    def step(phases, k):
        nodes, phases = rk4_nodes(sc, k, dt, phases, clock(sc, dt), jnp.float64)
        return phases, nodes

    start = phases_at(sc, jnp.asarray(first * dt))
    return jax.lax.scan(step, start, first + jnp.arange(n, dtype=jnp.int32))[1]


def test_advanced_node_signals_are_the_signals_at_the_nodes_over_a_block():
    sc, dt, first = w.scenario_at(w.sample_scenarios(jax.random.PRNGKey(1), 1), 0), 1e-3, 2500
    start, middle, end = _advanced_nodes(sc, first, dt, BLOCK_STEPS)
    for i in (0, 1, 57, BLOCK_STEPS - 1):
        k = first + i
        for nodes, t in ((start, k * dt), (middle, (k + 0.5) * dt), (end, (k + 1) * dt)):
            want = w.signals_at(sc, jnp.asarray(t))
            got = jax.tree.map(lambda x, i=i: x[i], nodes)
            assert_trees_close(got, want, rtol=1e-13, atol=1e-13)


def test_advanced_node_signals_have_the_exact_derivative_in_the_frequencies():
    sc, dt, first = w.paper_scenario(), 1e-3, 3000

    def last_end(freq, exact: bool):
        s = with_slip(sc, freq=freq)
        t = (first + BLOCK_STEPS) * dt
        u = (
            w.signals_at(s, jnp.asarray(t))
            if exact
            else jax.tree.map(lambda x: x[-1], _advanced_nodes(s, first, dt, BLOCK_STEPS)[2])
        )
        return jnp.concatenate([u.slip_vel, u.slip_acc])

    freq = sc.slip.freq
    np.testing.assert_allclose(
        jax.jacfwd(last_end)(freq, False), jax.jacfwd(last_end)(freq, True), atol=1e-11
    )


def test_rk4_with_given_nodes_equals_rk4_with_times():
    def f(t, y, args):
        return -args * y + jnp.sin(t), None

    step = rk4(f, 0.1)
    t = jnp.asarray(0.3)
    plain, _ = step(t, jnp.ones(2), 2.0)
    given, _ = step(t, jnp.ones(2), 2.0, (t, t + 0.05, t + 0.1))
    np.testing.assert_array_equal(plain, given)


def test_materialize_is_an_exact_identity_under_transformations():
    def f(x, anchor):
        a, b = materialize((jnp.sin(x), x**2), anchor)
        return jnp.sum(a * b)

    x = jnp.linspace(-1.0, 2.0, 5)
    plain = jnp.sum(jnp.sin(x) * x**2)
    np.testing.assert_array_equal(f(x, 1.0), plain)
    np.testing.assert_array_equal(jax.jit(f)(x, 1.0), plain)
    np.testing.assert_allclose(jax.grad(f)(x, 1.0), jax.grad(lambda x: f(x, 1.0))(x))
    np.testing.assert_allclose(
        jax.grad(f)(x, 1.0), jnp.cos(x) * x**2 + 2 * x * jnp.sin(x), rtol=1e-14
    )
    np.testing.assert_allclose(jax.jacfwd(f)(x, 1.0), jax.grad(f)(x, 1.0), rtol=1e-14)
    batched = jax.vmap(f, in_axes=(0, None))(jnp.stack([x, 2 * x]), 1.0)
    np.testing.assert_allclose(batched[1], jnp.sum(jnp.sin(2 * x) * 4 * x**2), rtol=1e-14)
    assert np.isnan(f(x, jnp.nan))  # the only case where the other branch runs
