import jax
import jax.numpy as jnp
import numpy as np
from helpers import assert_trees_close

from wmrjax.sim.integrators import rk4


def _oscillator(t, y, args):
    return jnp.stack([y[1], -args * y[0] + jnp.sin(t)]), None


def _error(dt):
    step = rk4(_oscillator, dt)
    y = jnp.array([1.0, 0.0])
    n = int(round(2.0 / dt))
    for k in range(n):
        y, _ = step(k * dt, y, 4.0)
    # exact: y'' + 4y = sin t, y(0)=1, y'(0)=0
    t = 2.0
    exact = np.cos(2 * t) + (np.sin(t) - 0.5 * np.sin(2 * t)) / 3
    return abs(float(y[0]) - exact)


def test_rk4_is_fourth_order():
    e1, e2 = _error(0.05), _error(0.025)
    order = np.log2(e1 / e2)
    assert 3.8 < order < 4.2, order


def test_rk4_returns_aux_of_first_stage():
    def f(t, y, args):
        return -y, t

    _, aux = rk4(f, 0.1)(0.3, jnp.ones(1), None)
    assert aux == 0.3


def _written_out(f, dt, t, y, args):
    """The four stages of RK4 written out, on a pytree state."""

    def axpy(a, x, y):
        return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)

    k1, aux = f(t, y, args)
    k2, _ = f(t + dt / 2, axpy(dt / 2, k1, y), args)
    k3, _ = f(t + dt / 2, axpy(dt / 2, k2, y), args)
    k4, _ = f(t + dt, axpy(dt, k3, y), args)
    total = jax.tree.map(lambda a, b, c, d: a + 2 * b + 2 * c + d, k1, k2, k3, k4)
    return axpy(dt / 6, total, y), aux


def _pendulum(t, y, args):
    angle, rate = y["angle"], y["rate"]
    return {"angle": rate, "rate": -args * jnp.sin(angle) + jnp.cos(t)}, (angle, t)


def test_rk4_scanned_stages_match_the_stages_written_out():
    y = {"angle": jnp.array([0.3, -1.2]), "rate": jnp.array([0.5, 2.0])}
    got, aux = rk4(_pendulum, 0.01)(jnp.asarray(0.7), y, 9.81)
    want, want_aux = _written_out(_pendulum, 0.01, jnp.asarray(0.7), y, 9.81)
    assert_trees_close((got, aux), (want, want_aux), rtol=1e-15, atol=1e-15)


def test_rk4_keeps_float32_and_differentiates_like_the_stages_written_out():
    y32 = {"angle": jnp.array([0.3], jnp.float32), "rate": jnp.array([0.5], jnp.float32)}
    out, _ = rk4(_pendulum, 0.01)(jnp.asarray(0.7, jnp.float32), y32, 9.81)
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(out))

    def final_angle(gravity, step):
        y = {"angle": jnp.array([0.3]), "rate": jnp.array([0.5])}
        for k in range(5):
            y, _ = step(jnp.asarray(k * 0.01), y, gravity)
        return y["angle"][0]

    scanned = lambda t, y, g: rk4(_pendulum, 0.01)(t, y, g)  # noqa: E731
    written = lambda t, y, g: _written_out(_pendulum, 0.01, t, y, g)  # noqa: E731
    for transform in (jax.grad, jax.jacfwd):
        np.testing.assert_allclose(
            transform(final_angle)(9.81, scanned),
            transform(final_angle)(9.81, written),
            rtol=1e-13,
        )
