import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_trees_equal

from wmrjax import SampleRanges, paper_scenario, sample_scenarios, scenario_at, stack_scenarios
from wmrjax.model.robot import INERTIAL_FIELDS
from wmrjax.model.scenario import sinusoid_at, slip_at, target_at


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


def _drawn(batch) -> dict:
    """Each SampleRanges field's values in a batch, as the sampler drew them."""
    inertial = [getattr(batch.estimate, f) / getattr(batch.robot, f) for f in INERTIAL_FIELDS]
    return {
        "long_amp": batch.slip.amp[:, :2],
        "long_freq": batch.slip.freq[:, :2],
        "lateral": batch.slip.bias[:, 2],
        "t_on": batch.slip.t_on,
        "slip_duration": batch.slip.t_off - batch.slip.t_on,
        "slip_ramp": batch.slip.ramp,
        "dist_bias": batch.disturbance.bias,
        "dist_amp": batch.disturbance.amp,
        "dist_freq": batch.disturbance.freq,
        "estimate_factor": np.stack(inertial, axis=1),
        "target_speed": np.linalg.norm(batch.target.vel, axis=1),
        "target_heading": np.arctan2(batch.target.vel[:, 1], batch.target.vel[:, 0]),
        "target_curve_amp": batch.target.amp,
        "target_curve_freq": batch.target.freq,
        "heading0": batch.pose0[:, 2],
    }


def test_sample_scenarios_shapes_ranges_and_determinism():
    n = 256
    ranges = SampleRanges()
    batch = sample_scenarios(jax.random.PRNGKey(3), n)
    reference = paper_scenario()
    for leaf, ref in zip(jax.tree.leaves(batch), jax.tree.leaves(reference), strict=True):
        assert leaf.shape == (n, *ref.shape)
    drawn = _drawn(batch)
    assert set(drawn) == set(SampleRanges._fields)
    for name, (low, high) in ranges._asdict().items():
        values = np.asarray(drawn[name])
        assert values.min() >= low - 1e-9 and values.max() <= high + 1e-9, name
        # uniform: the batch covers most of the range
        assert values.min() < low + 0.1 * (high - low) and values.max() > high - 0.1 * (
            high - low
        ), name
    # the defaults cover what users test: 1.5x the paper's slips, windows that stop in 20 s
    assert ranges.long_amp[1] >= 1.5 * 2.0 and ranges.lateral[1] >= 1.5 * 0.5
    assert 0.3 < np.mean(np.asarray(batch.slip.t_off) < 20.0) < 0.7
    assert_trees_equal(sample_scenarios(jax.random.PRNGKey(3), n), batch)


def test_stack_and_index_roundtrip():
    sc = paper_scenario()
    batch = stack_scenarios([sc, sc])
    assert_trees_equal(scenario_at(batch, 1), sc)


def _windowed(ramp):
    slip = paper_scenario().slip
    return slip._replace(t_off=jnp.asarray(9.0), ramp=jnp.asarray(ramp))


def test_ramp_zero_is_the_hard_step():
    slip = _windowed(0.0)
    for t in (1.999, 2.001, 5.0, 8.999, 9.001):
        vel, acc = slip_at(slip, jnp.asarray(t))
        base = slip.bias + slip.amp * jnp.sin(slip.freq * t + slip.phase)
        rate = slip.amp * slip.freq * jnp.cos(slip.freq * t + slip.phase)
        on = 2.0 < t < 9.0
        np.testing.assert_allclose(vel, base if on else 0.0, rtol=1e-14)
        np.testing.assert_allclose(acc, rate if on else 0.0, rtol=1e-14)


def test_ramped_window_is_smooth_with_exact_acceleration():
    slip = _windowed(0.5)
    for t in (1.9, 2.1, 2.4, 3.0, 8.7):
        _, acc = slip_at(slip, jnp.asarray(t))
        exact = jax.jacfwd(lambda s: slip_at(slip, s)[0])(jnp.asarray(t))
        np.testing.assert_allclose(acc, exact, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(slip_at(slip, jnp.asarray(2.0))[0], 0.0)
    full = slip.bias + slip.amp * jnp.sin(slip.freq * 2.5 + slip.phase)
    np.testing.assert_allclose(slip_at(slip, jnp.asarray(2.5))[0], full, rtol=1e-14)
    vel_inf = jax.grad(lambda r: jnp.sum(slip_at(slip._replace(ramp=r), 3.0)[0]))(0.5)
    assert np.isfinite(vel_inf)


@pytest.mark.slow
def test_ramp_makes_the_loss_differentiable_in_the_slip_times():
    import wmrjax as w

    base = w.slip_window(t_on=1.0, t_off=2.0, ramp=0.3)

    def error(t_on, t_off):
        slip = base.slip._replace(t_on=t_on, t_off=t_off)
        return w.tracking_cost(w.Gains.paper(), base._replace(slip=slip), t_final=2.5).error

    grad = jax.grad(error, argnums=(0, 1))(1.0, 2.0)
    h = 1e-3
    central = (
        (error(1.0 + h, 2.0) - error(1.0 - h, 2.0)) / (2 * h),
        (error(1.0, 2.0 + h) - error(1.0, 2.0 - h)) / (2 * h),
    )
    np.testing.assert_allclose(grad, central, rtol=1e-3)
    assert min(abs(g) for g in grad) > 0


def test_narrowing_one_range_changes_no_other_draw():
    key = jax.random.PRNGKey(3)
    plain = _drawn(sample_scenarios(key, 4))
    for name in SampleRanges._fields:
        narrowed = _drawn(sample_scenarios(key, 4, SampleRanges(**{name: (0.25, 0.25)})))
        np.testing.assert_allclose(narrowed[name], 0.25, rtol=1e-12)
        for other in set(SampleRanges._fields) - {name}:  # derived values: rounding only
            np.testing.assert_allclose(plain[other], narrowed[other], rtol=1e-12, err_msg=other)


@pytest.mark.parametrize(
    ("ranges", "message"),
    [
        (SampleRanges(long_amp=(3.0, 0.5)), r"ranges.long_amp must be finite with low <= high"),
        (SampleRanges(t_on=(1.0, math.inf)), r"ranges.t_on must be finite"),
        (SampleRanges(estimate_factor=(0.0, 1.0)), r"ranges.estimate_factor must start at >= "),
        (SampleRanges(slip_ramp=(-0.1, 0.5)), r"ranges.slip_ramp must start at >= 0"),
        (SampleRanges(heading0=0.5), r"ranges.heading0 must be a pair"),
        (SampleRanges(long_amp=("0.5", 3.0)), r"ranges.long_amp must be a pair"),
    ],
)
def test_bad_sample_ranges_are_refused_before_drawing(ranges, message):
    with pytest.raises(ValueError, match=message):
        sample_scenarios(jax.random.PRNGKey(0), 4, ranges)
