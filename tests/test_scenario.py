import math

import jax
import jax.numpy as jnp
import numpy as np

from wmrjax import SampleRanges, paper_scenario, sample_scenarios, scenario_at, stack_scenarios
from wmrjax.scenario import sinusoid_at, slip_at, target_at


def test_paper_scenario_is_section_4():
    sc = paper_scenario()
    t = 3.7
    vel, _ = slip_at(sc.slip, jnp.asarray(t))
    np.testing.assert_allclose(vel, [2 * math.sin(t), 1.5 * math.cos(0.5 * t), 0.5], rtol=1e-14)
    before, acc_before = slip_at(sc.slip, jnp.asarray(1.9))
    np.testing.assert_array_equal(before, 0.0)
    np.testing.assert_array_equal(acc_before, 0.0)
    tau = sinusoid_at(sc.disturbance, jnp.asarray(t))
    np.testing.assert_allclose(tau, [3 + math.sin(0.5 * t), 2.5 + math.cos(0.4 * t)], rtol=1e-14)
    p, v, _ = target_at(sc.target, jnp.asarray(t))
    np.testing.assert_allclose(p, [4 + 0.5 * t, -0.5 + 0.25 * t], rtol=1e-14)
    np.testing.assert_allclose(v, [0.5, 0.25], rtol=1e-14)
    np.testing.assert_allclose(sc.estimate.m_g, 8.0)
    np.testing.assert_allclose(sc.estimate.r, sc.robot.r)


def test_slip_and_target_derivatives_are_exact():
    sc = paper_scenario()._replace(
        target=paper_scenario().target._replace(
            amp=jnp.array([1.0, 2.0]), freq=jnp.array([0.3, 0.7])
        )
    )
    t = jnp.asarray(5.3)
    _, acc = slip_at(sc.slip, t)
    np.testing.assert_allclose(acc, jax.jacfwd(lambda s: slip_at(sc.slip, s)[0])(t), rtol=1e-12)
    _, vel, acc_d = target_at(sc.target, t)
    np.testing.assert_allclose(vel, jax.jacfwd(lambda s: target_at(sc.target, s)[0])(t))
    np.testing.assert_allclose(acc_d, jax.jacfwd(lambda s: target_at(sc.target, s)[1])(t))


def test_sample_scenarios_shapes_ranges_and_determinism():
    n = 64
    ranges = SampleRanges()
    batch = sample_scenarios(jax.random.PRNGKey(3), n)
    reference = paper_scenario()
    for leaf, ref in zip(jax.tree.leaves(batch), jax.tree.leaves(reference), strict=True):
        assert leaf.shape == (n, *ref.shape)
    amp = np.asarray(batch.slip.amp[:, :2])
    assert amp.min() >= ranges.long_amp[0] and amp.max() <= ranges.long_amp[1]
    speed = np.linalg.norm(np.asarray(batch.target.vel), axis=1)
    assert speed.min() >= ranges.target_speed[0] - 1e-12
    assert speed.max() <= ranges.target_speed[1] + 1e-12
    ratio = np.asarray(batch.estimate.m_g / batch.robot.m_g)
    assert ratio.min() >= 0.6 and ratio.max() <= 1.0 and ratio.std() > 0.05
    again = sample_scenarios(jax.random.PRNGKey(3), n)
    for a, b in zip(jax.tree.leaves(batch), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)


def test_stack_and_index_roundtrip():
    sc = paper_scenario()
    batch = stack_scenarios([sc, sc])
    back = scenario_at(batch, 1)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(sc), strict=True):
        np.testing.assert_array_equal(a, b)
