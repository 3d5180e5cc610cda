"""ParamSpace: any pytree with bounds, searched in transformed coordinates."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from wmrjax.identification.spread import draws_around
from wmrjax.params.space import DOMAINS


class Mixed(NamedTuple):
    gain: jax.Array  # (2,), positive
    offset: jax.Array  # (), real
    nested: dict  # {"rate": (3,), positive}


def _space():
    default = Mixed(jnp.array([1.0, 2.0]), jnp.asarray(-0.5), {"rate": jnp.array([0.1, 1.0, 10.0])})
    domains = Mixed(w.Positive(0.5, 4.0), w.Real(-1.0, 1.0), {"rate": w.Positive(0.01)})
    return w.ParamSpace(default, domains)


def test_the_gains_space_keeps_the_tuners_order_names_and_box():
    space = w.gain_space()
    assert space.names() == ("lam1", "lam2", "k1", "k2", "h", "psi", "varsigma", "kappa")
    gains = w.Gains.paper()
    theta = space.to_vector(gains)
    np.testing.assert_array_equal(theta, jnp.log(jnp.concatenate([jnp.ravel(x) for x in gains])))
    jax.tree.map(np.testing.assert_array_equal, space.to_params(theta), gains)
    low, high = space.box()
    np.testing.assert_array_equal(low[:2], np.log([0.1, 0.1]))
    np.testing.assert_array_equal(high[-1], np.log(20.0))
    assert space.to_dict(gains) == gains.to_dict()


def test_any_pytree_round_trips_through_its_coordinates():
    space = _space()
    assert space.size == 6
    assert space.names() == (
        "gain1",
        "gain2",
        "offset",
        "nested.rate1",
        "nested.rate2",
        "nested.rate3",
    )
    theta = space.to_vector(space.default)
    np.testing.assert_allclose(theta[:2], np.log([1.0, 2.0]), rtol=1e-15)
    assert float(theta[2]) == -0.5  # a real leaf is searched as it is
    back = space.to_params(theta)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-15), back, space.default)
    low, high = space.box()
    np.testing.assert_allclose(np.exp(low[:2]), 0.5)
    assert low[2] == -1.0 and high[3] == np.inf  # no upper bound: +inf
    clipped = space.to_params(space.project(theta + 10.0))
    np.testing.assert_allclose(clipped.gain, [4.0, 4.0], rtol=1e-15)
    assert float(clipped.offset) == 1.0
    row = space.columns(theta)
    assert row["nested.rate3"] == pytest.approx(10.0) and row["offset"] == -0.5
    np.testing.assert_allclose(space.from_columns(row), theta, rtol=1e-15)
    f = jax.jit(jax.grad(lambda th: jnp.sum(space.to_params(th).gain)))
    np.testing.assert_allclose(f(theta)[:2], [1.0, 2.0], rtol=1e-15)  # d e^u / du = e^u


def test_bad_parameters_and_domains_are_named(tmp_path):
    space = _space()
    with pytest.raises(ValueError, match=r"params.gain must be finite and > 0"):
        space.check(space.default._replace(gain=jnp.array([1.0, 0.0])))
    with pytest.raises(ValueError, match=r"params.nested.rate must have shape \(3,\)"):
        space.check(space.default._replace(nested={"rate": jnp.ones(2)}))
    with pytest.raises(ValueError, match="params.offset must be finite"):
        space.check(space.default._replace(offset=jnp.asarray(jnp.inf)))
    with pytest.raises(ValueError, match="structure"):
        space.check({"gain": 1.0})
    with pytest.raises(ValueError, match="wmrjax.Positive or wmrjax.Real"):
        w.ParamSpace(space.default, Mixed(w.Positive(), w.Real(), {}))
    with pytest.raises(ValueError, match="low <= high"):
        w.ParamSpace(jnp.ones(2), w.Positive(2.0, 1.0))
    with pytest.raises(ValueError, match="default must be finite and > 0"):
        w.ParamSpace(-jnp.ones(2), w.Positive())
    with pytest.raises(ValueError, match="low >= 0"):
        w.Positive(-1.0)
    with pytest.raises(ValueError, match="distinct"):
        w.ParamSpace(
            {"k": jnp.ones(2), "k1": jnp.ones(())}, {"k": w.Positive(), "k1": w.Positive()}
        )
    path = tmp_path / "params.json"
    space.save(space.default, path)
    jax.tree.map(np.testing.assert_array_equal, space.load(path), space.default)
    path.write_text('{"gain": [1.0, 2.0]}')
    with pytest.raises(ValueError, match="missing"):
        space.load(path)


def test_each_domain_perturbs_by_its_own_rule_and_is_named_in_files():
    x, stderr, noise = jnp.array([2.0, 0.5]), jnp.array([0.1, 0.2]), jnp.array([1.5, -2.0])
    positive = w.Positive().perturbed(x, stderr, noise)
    np.testing.assert_array_equal(positive, x * jnp.exp(stderr / x * noise))  # log-normal
    np.testing.assert_array_equal(w.Real().perturbed(x, stderr, noise), x + stderr * noise)
    assert {name: type(d) for name, d in DOMAINS.items()} == {
        "Positive": w.Positive,
        "Real": w.Real,
    }

    class Bounded(w.Positive):  # a subclass keeps its base's kind, and so its rule
        pass

    assert Bounded(1.0, 2.0).kind == "Positive"


def test_draws_around_follows_the_domain_of_each_spread_entry():
    scenario = w.paper_scenario()
    spread = {
        "robot.m_g": {"kind": "Positive", "stderr": 0.5},
        "slip.bias": {"kind": "Real", "stderr": [0.1, None, 0.2]},  # None: not spread
    }
    draws = draws_around(scenario, spread, jax.random.PRNGKey(0), 64)
    assert np.all(draws.robot.m_g > 0) and np.std(draws.robot.m_g) > 0
    np.testing.assert_array_equal(draws.slip.bias[:, 1], scenario.slip.bias[1])
    assert np.any(draws.slip.bias[:, 0] < scenario.slip.bias[0])  # Real: either side
    with pytest.raises(ValueError, match=r"spread.robot.m_g.kind must be one of \['Positive'"):
        draws_around(
            scenario, {"robot.m_g": {"kind": "LogNormal", "stderr": 0.5}}, jax.random.PRNGKey(0), 2
        )
