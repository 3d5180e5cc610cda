import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w
from wmrjax._infra.numerics import safe_norm

SMOOTH, PIECEWISE = w.SmoothLayers(), w.PiecewiseLayers()


def test_layer_direction_limits():
    width = jnp.asarray(0.1)
    near = SMOOTH.direction(jnp.array([1e-6, 0.0]), width)
    np.testing.assert_allclose(near, [1e-5, 0.0], rtol=1e-9)
    far = SMOOTH.direction(jnp.array([30.0, 40.0]), width)
    np.testing.assert_allclose(far, [0.6, 0.8], rtol=1e-5)


def test_dead_zone_is_frozen_inside_and_exact_outside():
    width = jnp.asarray(0.5)
    assert SMOOTH.rate(jnp.array([0.3, 0.0]), width) == 0.0
    np.testing.assert_allclose(SMOOTH.rate(jnp.array([0.0, 1.2]), width), 1.2)
    mid = SMOOTH.rate(jnp.array([0.75, 0.0]), width)
    assert 0.0 < mid < 0.75


def test_second_derivatives_are_finite_at_zero():
    zero = jnp.zeros(2)
    width = jnp.asarray(0.1)
    for fn in (
        safe_norm,
        lambda x: SMOOTH.rate(x, width),
        lambda x: jnp.sum(SMOOTH.direction(x, width)),
    ):
        hess = jax.hessian(fn)(zero)
        assert np.all(np.isfinite(hess))


def test_paper_layers_are_the_printed_piecewise_law():
    width = jnp.asarray(0.5)
    inside, outside = jnp.array([0.3, 0.0]), jnp.array([0.0, 1.2])
    np.testing.assert_allclose(PIECEWISE.direction(inside, width), inside / 0.5)
    np.testing.assert_allclose(PIECEWISE.direction(outside, width), [0.0, 1.0])
    assert PIECEWISE.rate(inside, width) == 0.0
    assert PIECEWISE.rate(outside, width) == 1.2  # exactly ‖x‖: no blend


def test_paper_layers_have_finite_second_derivatives_at_zero_and_at_the_switch():
    width = jnp.asarray(0.1)
    for x in (jnp.zeros(2), jnp.array([0.1, 0.0])):
        for fn in (
            lambda x: PIECEWISE.rate(x, width),
            lambda x: jnp.sum(PIECEWISE.direction(x, width)),
        ):
            assert np.all(np.isfinite(jax.hessian(fn)(x)))


def test_the_names_are_the_layers_objects():
    assert w.Layers.of("smooth") == SMOOTH and w.Layers.of("paper") == PIECEWISE
    assert w.Layers.of(PIECEWISE) is PIECEWISE
    assert (SMOOTH.shorthand(), PIECEWISE.shorthand()) == ("smooth", "paper")
    assert w.Robust(layers="paper").layers == PIECEWISE and w.Robust().layers == SMOOTH
