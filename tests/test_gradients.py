"""Gradients of the tracking cost w.r.t. all eight gain entries."""

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest

import wmrjax as w


def _flat(gains):
    return jnp.concatenate([jnp.ravel(x) for x in gains])


def _unflat(vec):
    return w.Gains(vec[0:2], vec[2:4], vec[4], vec[5], vec[6], vec[7])


def _check_against_finite_differences(t_final):
    sc = w.paper_scenario()

    def loss(vec):
        return w.tracking_cost(_unflat(vec), sc, t_final=t_final).loss

    x = _flat(w.Gains.paper())
    rev = jax.grad(loss)(x)
    fwd = jax.jacfwd(loss)(x)
    np.testing.assert_allclose(fwd, rev, rtol=1e-8)
    fd = np.empty(8)
    for i in range(8):
        step = 1e-5 * float(x[i])
        up, down = x.at[i].add(step), x.at[i].add(-step)
        fd[i] = (float(loss(up)) - float(loss(down))) / (2 * step)
    rel = np.abs(np.asarray(rev) - fd) / np.abs(fd)
    assert np.all(np.isfinite(rev))
    assert rel.max() < 1e-4, rel
    return rel.max()


def test_gradient_matches_finite_differences_short_horizon():
    # 4 s covers the transient, the slip onset at 2 s and the adaptation of both gains
    _check_against_finite_differences(4.0)


@pytest.mark.slow
def test_gradient_matches_finite_differences_full_horizon():
    _check_against_finite_differences(20.0)


def test_check_grads_both_modes_short_horizon():
    sc = w.paper_scenario()

    def loss(vec):
        return w.tracking_cost(_unflat(vec), sc, t_final=1.0).loss

    jax.test_util.check_grads(
        loss, (_flat(w.Gains.paper()),), order=1, modes=["fwd", "rev"], eps=1e-6, rtol=1e-4
    )
