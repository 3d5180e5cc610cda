"""The one result type (`wmrjax.Solution`), the user's metrics (`wmrjax.Metric`) and the
one settings object (`wmrjax.Settings`)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w

DT = 5e-3  # s: 600 steps over T, the cases compile and run fast
T = 3.0  # s


@dataclasses.dataclass(frozen=True)
class TimeAbove(w.Metric):
    """s, time with ‖e‖ above band (m)."""

    band: float = 0.05

    def init(self, dtype):
        return jnp.zeros((), dtype)

    def update(self, accumulator, sample, dt):
        return accumulator + dt * (jnp.sum(sample.error**2) > self.band**2)

    def value(self, accumulator, t_end):
        return accumulator


@dataclasses.dataclass(frozen=True)
class PeakLateralSlip(w.Metric):
    """m/s, max |η̇|; a field `name` keys it."""

    name: str = "peak_lateral_slip"

    def init(self, dtype):
        return jnp.zeros((), dtype)

    def update(self, accumulator, sample, dt):
        return jnp.maximum(accumulator, jnp.abs(sample.slip[2]))

    def value(self, accumulator, t_end):
        return accumulator


@dataclasses.dataclass(frozen=True)
class MeanITSE(w.Metric):
    """m²·s, ∫ t·‖e‖² dt (left rectangles), over t_end: a smooth metric with a pytree
    accumulator."""

    def init(self, dtype):
        return {"integral": jnp.zeros((), dtype), "steps": jnp.zeros((), jnp.int32)}

    def update(self, accumulator, sample, dt):
        return {
            "integral": accumulator["integral"] + dt * sample.t * jnp.sum(sample.error**2),
            "steps": accumulator["steps"] + 1,
        }

    def value(self, accumulator, t_end):
        return accumulator["integral"] / t_end


METRICS = (TimeAbove(), PeakLateralSlip(), MeanITSE())
SETTINGS = w.Settings(dt=DT, t_final=T, cost=w.CostConfig(error_start=1.0), metrics=METRICS)
CONTROLLER = w.Robust()


def _behind(scenario):
    """The scenario with its target behind the robot: the robust law diverges (SINGULAR)
    within T, not at once."""
    return scenario._replace(target=scenario.target._replace(p0=jnp.array([-3.0, 0.4])))


@pytest.fixture(scope="module")
def batch():
    paper = w.paper_scenario()
    return w.stack_scenarios([paper, _behind(paper)])


@pytest.fixture(scope="module")
def recorded(batch):
    return w.rollout_batch(CONTROLLER, w.Gains.paper(), batch, SETTINGS, save=w.SaveAt(steps=True))


@pytest.fixture(scope="module")
def plain(batch):
    return w.rollout_batch(CONTROLLER, w.Gains.paper(), batch, SETTINGS)


def test_rollout_returns_a_solution_in_both_save_modes(recorded, plain):
    for solution in (recorded, plain):
        assert isinstance(solution, w.Solution) and isinstance(solution.costs, w.Costs)
        assert sorted(solution.metrics) == sorted(m.name for m in METRICS)
        np.testing.assert_array_equal(solution.reason, solution.costs.reason)
    assert plain.trajectory is None
    assert isinstance(recorded.trajectory, w.Trajectory)
    assert recorded.trajectory.t.shape == (2, round(T / DT) + 1)
    assert not bool(plain.costs.diverged[0]) and 0 < float(plain.costs.t_diverged[1]) < T
    none = w.rollout(CONTROLLER, w.Gains.paper(), w.paper_scenario(), SETTINGS.replace(metrics=()))
    assert none.metrics == {} and none.trajectory is None


def test_the_old_attribute_access_still_works(recorded, plain):
    for name in w.Costs._fields:  # rollout(...).loss: the costs
        np.testing.assert_array_equal(getattr(plain, name), getattr(plain.costs, name))
    # recorded: what rollout returned then, the trajectory, first; then the costs
    np.testing.assert_array_equal(recorded.error, recorded.trajectory.error)
    np.testing.assert_array_equal(recorded.t, recorded.trajectory.t)
    np.testing.assert_array_equal(recorded.loss, recorded.costs.loss)
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        plain.nonsense  # noqa: B018
    with pytest.raises(AttributeError):
        plain._private  # noqa: B018  (not forwarded: copy, pickle and jax probe such names)


def test_recording_changes_no_cost_and_no_metric(recorded, plain):
    """Bit-equal: both programs carry the same state through the same steps and take the
    costs and metrics from it by the same operations; recording only adds outputs."""
    jax.tree.map(np.testing.assert_array_equal, recorded.costs, plain.costs)
    jax.tree.map(np.testing.assert_array_equal, recorded.metrics, plain.metrics)


def test_a_metric_is_the_quantity_of_the_trajectory(recorded):
    """Each metric from the recorded samples by hand: the samples at the start of every
    healthy step, t_k ≤ t_end and k < n_steps."""
    traj = jax.tree.map(np.asarray, recorded.trajectory)
    costs = jax.tree.map(np.asarray, recorded.costs)
    for i in range(2):
        t = traj.t[i]
        counted = (t <= costs.t_end[i]) & (np.arange(t.size) < t.size - 1)
        e2 = np.sum(traj.error[i] ** 2, axis=1)[counted]
        above = DT * np.sum(e2 > 0.05**2)
        np.testing.assert_allclose(recorded.metrics["TimeAbove"][i], above, rtol=1e-12)
        slip = np.abs(traj.slip[i][counted, 2]).max()
        np.testing.assert_allclose(recorded.metrics["peak_lateral_slip"][i], slip, rtol=1e-12)
        itse = np.sum(DT * t[counted] * e2) / costs.t_end[i]
        np.testing.assert_allclose(recorded.metrics["MeanITSE"][i], itse, rtol=1e-10)


def test_metrics_under_jit_vmap_and_grad(batch, plain):
    gains, space = w.Gains.paper(), CONTROLLER.space()

    def itse(theta, scenario):
        solution = w.rollout(CONTROLLER, space.to_params(theta), scenario, SETTINGS)
        return solution.metrics["MeanITSE"]

    singles = [w.rollout(CONTROLLER, gains, w.scenario_at(batch, i), SETTINGS) for i in range(2)]
    for i, single in enumerate(singles):  # vmap: a batch entry is its single rollout
        for name, value in single.metrics.items():
            np.testing.assert_allclose(plain.metrics[name][i], value, rtol=1e-10, atol=1e-12)
    paper = w.scenario_at(batch, 0)
    # the scenario an argument: closed over, it is a constant that XLA folds differently
    jitted = jax.jit(lambda g, s: w.rollout(CONTROLLER, g, s, SETTINGS).metrics)(gains, paper)
    jax.tree.map(np.testing.assert_array_equal, jitted, singles[0].metrics)
    theta = space.to_vector(gains)
    grad = jax.grad(itse)(theta, paper)
    assert np.all(np.isfinite(grad)) and np.any(grad != 0)
    i, h = int(np.argmax(np.abs(grad))), 1e-6
    step = jnp.zeros_like(theta).at[i].set(h)
    difference = (itse(theta + step, paper) - itse(theta - step, paper)) / (2 * h)
    np.testing.assert_allclose(grad[i], difference, rtol=1e-5)


def test_bad_metrics_are_refused_with_a_reason():
    gains, scenario = w.Gains.paper(), w.paper_scenario()

    @dataclasses.dataclass  # not frozen: unhashable
    class Mutable(w.Metric):
        band: float = 0.05
        init, update, value = TimeAbove.init, TimeAbove.update, TimeAbove.value

    cases = [
        ((TimeAbove(), TimeAbove(band=0.1)), "distinct names"),
        ((TimeAbove(), "peak"), "wmrjax.Metric instance"),
        ([TimeAbove()], "must be a tuple"),
        ((Mutable(),), "frozen dataclass"),
    ]
    for metrics, match in cases:
        with pytest.raises(ValueError, match=match):
            w.rollout(CONTROLLER, gains, scenario, t_final=DT, metrics=metrics)
    one = w.stack_scenarios([scenario])
    with pytest.raises(ValueError, match="distinct names"):
        w.rollout_batch(CONTROLLER, gains, one, SETTINGS, metrics=cases[0][0])
    # two of one class under their own names are two metrics
    named = (TimeAbove(), PeakLateralSlip(), PeakLateralSlip(name="again"))
    w.rollout(CONTROLLER, gains, scenario, t_final=DT, metrics=named)


def test_settings_replace_and_unknown_options_raise_clearly():
    settings = w.Settings()
    assert settings.replace(dt=5e-4) == w.Settings(dt=5e-4) and settings.dt == 1e-3
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['t_finl'\].*t_final"):
        settings.replace(t_finl=3.0)
    with pytest.raises(TypeError, match=r"rollout got the unknown option\(s\) \['steps'\]"):
        w.rollout(CONTROLLER, w.Gains.paper(), w.paper_scenario(), steps=True)
    with pytest.raises(ValueError, match="settings must be a wmrjax.Settings"):
        w.rollout(CONTROLLER, w.Gains.paper(), w.paper_scenario(), {"dt": 1e-3})
    with pytest.raises(TypeError):  # keyword-only: no positional fields to mix up
        w.Settings(w.PaperPlant())  # type: ignore[misc]
    described = SETTINGS.describe()
    assert described["metrics"][1] == {"type": "PeakLateralSlip", "name": "peak_lateral_slip"}
    assert described["cost"]["error_start"] == 1.0 and described["plant"] == {"type": "PaperPlant"}
    json.dumps(described)
