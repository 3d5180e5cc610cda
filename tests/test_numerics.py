"""The shared helpers, each written once: finiteness, JSON numbers, the worst index, and
the padded, chunked batch map."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from wmrjax._infra.devices import chunk_size, map_chunks, padded
from wmrjax._infra.numerics import all_finite, finite_or_none, worst_index

NAN, INF = math.nan, math.inf


def test_worst_index_skips_nan_counts_inf_and_takes_the_first_on_a_tie():
    assert worst_index([1.0, NAN, 3.0, 3.0]) == 2
    assert worst_index([NAN, 5.0, INF, INF]) == 2  # +inf: the largest of all
    assert worst_index([-INF, NAN]) == 0  # -inf is a value, NaN is none
    assert worst_index(np.array([NAN, NAN])) is None
    assert worst_index([]) is None


def test_all_finite_over_a_pytree_numpy_and_traced():
    tree = {"a": jnp.ones(3), "b": (jnp.zeros((2, 2)), jnp.asarray(1.0))}
    assert bool(all_finite(tree)) and bool(all_finite(tree, np))
    for bad in (NAN, INF, -INF):
        broken = {**tree, "b": (tree["b"][0].at[1, 0].set(bad), tree["b"][1])}
        assert not bool(all_finite(broken))
        assert not bool(jax.jit(all_finite)(broken))
        assert not all_finite(jax.tree.map(np.asarray, broken), np)
    assert bool(all_finite({})) and bool(all_finite([], np))  # no leaves: nothing is not


def test_finite_or_none_gives_json_numbers():
    assert finite_or_none(None) is None
    assert finite_or_none(np.float64(2.5)) == 2.5 and type(finite_or_none(np.float64(2))) is float
    assert finite_or_none(NAN) is None and finite_or_none(-INF) is None
    assert finite_or_none(np.array([[1.0, NAN], [INF, 0.0]])) == [[1.0, None], [None, 0.0]]


def test_chunk_size_is_as_few_and_as_equal_as_the_most_allows():
    assert [chunk_size(n, 4) for n in (1, 4, 5, 8, 9, 10)] == [1, 4, 3, 4, 3, 4]
    assert chunk_size(64, 256) == 64 and chunk_size(2048, 256) == 256
    with pytest.raises(ValueError, match="at least 1"):
        chunk_size(4, 0)


def test_padded_repeats_the_last_entry():
    batch = {"x": jnp.arange(3.0), "y": jnp.arange(6.0).reshape(3, 2)}
    out = padded(batch, 5)
    np.testing.assert_array_equal(out["x"], [0.0, 1.0, 2.0, 2.0, 2.0])
    np.testing.assert_array_equal(out["y"][3:], [[4.0, 5.0], [4.0, 5.0]])
    assert padded(batch, 3) is batch


def test_map_chunks_pads_the_last_chunk_and_compiles_once():
    traces = []

    @jax.jit
    def fn(batch):
        traces.append(jax.tree.map(jnp.shape, batch))  # runs once per compilation
        return {"double": 2 * batch["x"], "row": jnp.sum(batch["y"], axis=1)}

    n = 10  # chunks of chunk_size(10, 4) = 4: 4, 4 and 2 padded to 4
    batch = {"x": jnp.arange(float(n)), "y": jnp.arange(2.0 * n).reshape(n, 2)}
    done = []
    out = map_chunks(fn, batch, 4, done=done.append)
    assert fn._cache_size() == 1 and len(traces) == 1
    assert traces[0] == {"x": (4,), "y": (4, 2)}
    assert done == [4, 4, 2]
    assert isinstance(out["double"], np.ndarray) and out["double"].shape == (n,)
    np.testing.assert_array_equal(out["double"], 2 * np.arange(n))  # in order, padding cut
    np.testing.assert_array_equal(out["row"], np.arange(2 * n).reshape(n, 2).sum(axis=1))
    again = map_chunks(fn, jax.tree.map(np.asarray, batch), 4)  # NumPy chunks: the same program
    assert fn._cache_size() == 1 and len(traces) == 1
    np.testing.assert_array_equal(again["double"], out["double"])


def test_map_chunks_pads_with_the_batchs_last_entry():
    seen = []

    def fn(batch):
        seen.append(np.asarray(batch))
        return batch

    out = map_chunks(fn, np.arange(5.0), 3)  # chunks of 3: [0, 1, 2], [3, 4, 4]
    np.testing.assert_array_equal(seen[1], [3.0, 4.0, 4.0])
    np.testing.assert_array_equal(out, np.arange(5.0))
    with pytest.raises(ValueError, match="at least 1 entry"):
        map_chunks(fn, np.zeros(0), 3)
