import jax
import jax.numpy as jnp
import numpy as np

from wmrjax._infra.numerics import safe_norm
from wmrjax.control.layers import dead_zone_rate, layer_direction, paper_direction, paper_rate


def test_layer_direction_limits():
    w = jnp.asarray(0.1)
    np.testing.assert_allclose(layer_direction(jnp.array([1e-6, 0.0]), w), [1e-5, 0.0], rtol=1e-9)
    far = layer_direction(jnp.array([30.0, 40.0]), w)
    np.testing.assert_allclose(far, [0.6, 0.8], rtol=1e-5)


def test_dead_zone_is_frozen_inside_and_exact_outside():
    w = jnp.asarray(0.5)
    assert dead_zone_rate(jnp.array([0.3, 0.0]), w) == 0.0
    np.testing.assert_allclose(dead_zone_rate(jnp.array([0.0, 1.2]), w), 1.2)
    mid = dead_zone_rate(jnp.array([0.75, 0.0]), w)
    assert 0.0 < mid < 0.75


def test_second_derivatives_are_finite_at_zero():
    zero = jnp.zeros(2)
    w = jnp.asarray(0.1)
    for fn in (safe_norm, lambda x: dead_zone_rate(x, w), lambda x: jnp.sum(layer_direction(x, w))):
        hess = jax.hessian(fn)(zero)
        assert np.all(np.isfinite(hess))


def test_paper_layers_are_the_printed_piecewise_law():
    w = jnp.asarray(0.5)
    inside, outside = jnp.array([0.3, 0.0]), jnp.array([0.0, 1.2])
    np.testing.assert_allclose(paper_direction(inside, w), inside / 0.5)
    np.testing.assert_allclose(paper_direction(outside, w), [0.0, 1.0])
    assert paper_rate(inside, w) == 0.0
    assert paper_rate(outside, w) == 1.2  # exactly ‖x‖: no blend


def test_paper_layers_have_finite_second_derivatives_at_zero_and_at_the_switch():
    w = jnp.asarray(0.1)
    for x in (jnp.zeros(2), jnp.array([0.1, 0.0])):
        for fn in (lambda x: paper_rate(x, w), lambda x: jnp.sum(paper_direction(x, w))):
            assert np.all(np.isfinite(jax.hessian(fn)(x)))
