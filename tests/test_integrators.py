import jax.numpy as jnp
import numpy as np

from wmrjax.integrators import rk4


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
