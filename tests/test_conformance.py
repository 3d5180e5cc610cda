"""Every registered controller × plant × saturation honours the protocol (docs/extending.md):
jit, vmap and grad work, the outputs have their shapes and units, bad parameters are refused.

The user's controller of the worked example (docs/examples/pid_feedforward.py) is one of them.
"""

import dataclasses
import itertools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from wmrjax.registry import CONTROLLERS, PLANTS, SATURATIONS, by_name, load_controller

EXAMPLE = Path(__file__).parents[1] / "docs" / "examples" / "pid_feedforward.py"
LIMIT = 20.0  # N·m on the first scenario: every controller's start saturates there
CONTROLLER_CLASSES = {**CONTROLLERS, "pid_feedforward (user's file)": None}


def _controller(name: str) -> w.Controller:
    if CONTROLLER_CLASSES[name] is None:
        return load_controller(f"{EXAMPLE}:PIDFeedforward")()
    return CONTROLLERS[name]()


def _batch():
    """Two scenarios: the first under LIMIT (the saturation matters), the second without
    (its rollout depends on the parameters throughout: a gradient to check)."""
    scenarios = w.sample_scenarios(jax.random.PRNGKey(3), 2)
    first, second = (jax.tree.map(lambda x, i=i: x[i], scenarios) for i in range(2))
    return w.stack_scenarios([w.torque_limited(first, limit=LIMIT), second])


CASES = list(itertools.product(CONTROLLER_CLASSES, PLANTS, SATURATIONS))


@pytest.mark.slow  # 12 cases, each compiling a recorded rollout and a batch's gradient
@pytest.mark.parametrize(("controller", "plant", "saturation"), CASES)
def test_a_controller_plant_and_saturation_conform(controller, plant, saturation):
    ctrl, batch = _controller(controller), _batch()
    params = ctrl.default_params()
    options = dict(plant=PLANTS[plant], saturation=SATURATIONS[saturation], t_final=1.0)
    one = jax.tree.map(lambda x: x[0], batch)

    traj = jax.jit(lambda p, s: w.rollout(ctrl, p, s, save=w.SaveAt(steps=True), **options))(
        params, one
    )
    n = 1001
    shapes = dict(t=(n,), pose=(n, 3), point=(n, 2), target=(n, 2), error=(n, 2), s=(n, 2))
    shapes.update(v_c=(n, 2), wheel_speed=(n, 2), torque=(n, 2), commanded_torque=(n, 2))
    shapes.update(slip=(n, 3), disturbance=(n, 2), diverged=(), t_diverged=(), reason=())
    for field, shape in shapes.items():
        assert np.shape(getattr(traj, field)) == shape, field
    state0 = ctrl.init_state(params, one.estimate)
    for leaf, leaf0 in zip(
        jax.tree.leaves(traj.controller_state), jax.tree.leaves(state0), strict=True
    ):
        assert leaf.shape == (n, *np.shape(leaf0))
    assert not traj.diverged and np.all(np.isfinite(traj.error))
    assert np.max(np.abs(traj.torque)) <= LIMIT * (1 + 1e-12)  # N·m, the motors (to rounding)
    assert np.max(np.abs(traj.commanded_torque)) > LIMIT  # the start saturates: it is tested
    # e in m, in the body frame: R(θ)(p_D - P) with the recorded P
    theta = traj.pose[:, 2]
    d = traj.target - traj.point
    body = jnp.stack(
        [
            jnp.cos(theta) * d[:, 0] + jnp.sin(theta) * d[:, 1],
            -jnp.sin(theta) * d[:, 0] + jnp.cos(theta) * d[:, 1],
        ],
        axis=1,
    )
    np.testing.assert_allclose(traj.error, body, atol=1e-9)
    np.testing.assert_allclose(traj.v_c, traj.wheel_speed - traj.s, atol=1e-12)

    space = ctrl.space()

    def mean_loss(theta):  # and the batch's losses: one compiled program for both
        losses = w.rollout_batch(ctrl, space.to_params(theta), batch, **options).costs.loss
        return jnp.mean(losses), losses

    grad, losses = jax.jit(jax.grad(mean_loss, has_aux=True))(space.to_vector(params))
    assert losses.shape == (2,) and np.all(np.isfinite(losses))
    # a batch entry is its single rollout: the recorded one's costs are the unrecorded ones'
    np.testing.assert_allclose(losses[0], traj.costs.loss, rtol=1e-12)
    assert grad.shape == (space.size,) and np.all(np.isfinite(grad))
    assert np.any(grad != 0)


@pytest.mark.parametrize("controller", list(CONTROLLER_CLASSES))
def test_a_bad_parameter_is_refused_with_its_name(controller):
    ctrl = _controller(controller)
    params = ctrl.default_params()
    leaves, treedef = jax.tree.flatten(params)
    name = ctrl.space().leaf_names[0]
    bad = treedef.unflatten([-leaves[0], *leaves[1:]])
    with pytest.raises(ValueError, match=name):
        w.rollout(ctrl, bad, w.paper_scenario(), t_final=0.01)
    nan = treedef.unflatten([*leaves[:-1], jnp.full_like(leaves[-1], jnp.nan)])
    with pytest.raises(ValueError, match=ctrl.space().leaf_names[-1]):
        w.rollout(ctrl, nan, w.paper_scenario(), t_final=0.01)
    with pytest.raises(ValueError):
        w.rollout(ctrl, {"not": jnp.ones(2)}, w.paper_scenario(), t_final=0.01)


def test_components_must_be_objects_of_their_kind_and_hashable():
    gains, scenario = w.Gains.paper(), w.paper_scenario()
    with pytest.raises(ValueError, match="wmrjax.Controller"):
        w.rollout("robust", gains, scenario)
    with pytest.raises(ValueError, match="wmrjax.Plant"):
        w.rollout(w.Robust(), gains, scenario, plant="paper")
    with pytest.raises(ValueError, match="wmrjax.Saturation"):
        w.rollout(w.Robust(), gains, scenario, saturation=jnp.clip)
    with pytest.raises(ValueError, match="SaveAt"):
        w.rollout(w.Robust(), gains, scenario, save=True)

    @dataclasses.dataclass  # not frozen: eq without a hash
    class Mutable(w.Controller):
        def space(self):
            return w.gain_space()

        def __call__(self, *args):
            raise AssertionError("never called")

    @dataclasses.dataclass(frozen=True)
    class ListOption(w.Robust):
        wheels: list = dataclasses.field(default_factory=lambda: [0, 1])

    with pytest.raises(ValueError, match="frozen=True"):
        w.rollout(Mutable(), gains, scenario)
    with pytest.raises(
        ValueError, match=r"is a frozen dataclass, but .* field wheels is a list \(\[0, 1\]\)"
    ) as refused:
        w.rollout(ListOption(), gains, scenario)
    assert "Use a tuple" in str(refused.value) and "frozen=True" not in str(refused.value)
    with pytest.raises(ValueError, match="adaptation must be one of"):
        w.Robust(adaptation="wound-up")
    with pytest.raises(ValueError, match="controller must be one of"):
        by_name({"controller": "pid"})
    with pytest.raises(ValueError, match="fields of a controller object"):
        by_name({"controller": w.Robust(), "adaptation": "bounded"})
    with pytest.raises(ValueError, match="width"):
        w.SmoothSaturation(width=0.0)


def test_a_controller_is_keyed_by_its_value_not_its_name():
    """Re-registering a name runs the new class; equal options share one compiled rollout."""
    gains, scenario = w.Gains.paper(), w.paper_scenario()

    @dataclasses.dataclass(frozen=True)
    class Doubled(w.Robust):
        def __call__(self, *args):
            out = super().__call__(*args)
            return out._replace(torque=2.0 * out.torque)

    before = dict(CONTROLLERS)
    try:
        w.register_controller("mine", w.Robust)
        first = w.tracking_cost(gains, scenario, controller="mine", t_final=0.1)
        w.register_controller("mine", Doubled)
        second = w.tracking_cost(gains, scenario, controller="mine", t_final=0.1)
    finally:
        CONTROLLERS.clear()
        CONTROLLERS.update(before)
    direct = w.rollout(Doubled(), gains, scenario, t_final=0.1).costs
    jax.tree.map(np.testing.assert_array_equal, second, direct)  # not the old trace
    assert float(second.torque) > 1.5 * float(first.torque)
    assert w.Robust(adaptation="paper") == w.Robust() and hash(w.Robust()) == hash(w.Robust())
    with pytest.raises(ValueError, match="Controller subclass"):
        w.register_controller("bad", object)


def test_the_string_conveniences_are_the_rollout_of_the_named_objects():
    gains, scenario = w.Gains.paper(), w.torque_limited(w.paper_scenario(), limit=LIMIT)
    by_names = w.tracking_cost(
        gains,
        scenario,
        controller="robust",
        adaptation="bounded",
        kinematic_law="point",
        plant="lagrangian",
        saturation="smooth",
        t_final=0.5,
    )
    objects = w.rollout(
        w.Robust(adaptation="bounded", kinematic_law="point"),
        gains,
        scenario,
        plant=w.LagrangianPlant(),
        saturation=w.SmoothSaturation(),
        t_final=0.5,
    ).costs
    jax.tree.map(np.testing.assert_array_equal, by_names, objects)


def test_load_controller_reads_a_users_file_and_names_what_is_wrong(tmp_path):
    cls = load_controller(f"{EXAMPLE}:PIDFeedforward")
    assert load_controller(f"{EXAMPLE}:PIDFeedforward") is cls  # the file runs once
    assert issubclass(cls, w.Controller) and cls().space().names() == (
        "kp1",
        "kp2",
        "ki1",
        "ki2",
        "kd",
    )
    with pytest.raises(ValueError, match="no file"):
        load_controller(f"{tmp_path / 'absent.py'}:X")
    with pytest.raises(ValueError, match="not a wmrjax.Controller"):
        load_controller(f"{EXAMPLE}:PIDGains")
    with pytest.raises(
        ValueError, match="no class Missing in .*pid_feedforward.py; .* defines: PIDFeedforward$"
    ):
        load_controller(f"{EXAMPLE}:Missing")
    assert load_controller("wmrjax.control.robust:Robust") is w.Robust


def test_a_controller_whose_output_does_not_fit_its_state_is_named():
    @dataclasses.dataclass(frozen=True)
    class WrongRate(w.Robust):
        def __call__(self, *args):
            return super().__call__(*args)._replace(state_rate=jnp.zeros(3))

    @dataclasses.dataclass(frozen=True)
    class OneWheel(w.Robust):
        def __call__(self, *args):
            out = super().__call__(*args)
            return out._replace(torque=out.torque[:1])

    with pytest.raises(ValueError, match="state_rate .* must have the structure"):
        w.rollout(WrongRate(), w.Gains.paper(), w.paper_scenario(), t_final=0.01)
    with pytest.raises(ValueError, match="torque, error and s must be"):
        w.rollout(OneWheel(), w.Gains.paper(), w.paper_scenario(), t_final=0.01)


@pytest.mark.parametrize(
    ("wrong", "message"),
    [
        (tuple, r"Bad\(.*\) returned a tuple, not a wmrjax.ControlOutput"),
        (
            lambda out: out._replace(torque=[out.torque[0], out.torque[1]]),
            r"returned torque as a list; torque must be a \(2,\) array, e.g. jnp.stack",
        ),
        (lambda out: out._replace(error=tuple(out.error)), "returned error as a tuple; error"),
        (
            lambda out: out._replace(state_rate=w.AdaptiveGains(0.0, out.state_rate.y_hat)),
            r"state_rate.gamma_hat as a float; it must be an array shaped as state.gamma_hat",
        ),
    ],
    ids=["tuple", "list torque", "tuple error", "float rate"],
)
def test_an_output_that_is_not_a_control_output_of_arrays_is_named(wrong, message):
    @dataclasses.dataclass(frozen=True)
    class Bad(w.Robust):
        def __call__(self, *args):
            return wrong(super().__call__(*args))

    with pytest.raises(ValueError, match=message):
        w.rollout(Bad(), w.Gains.paper(), w.paper_scenario(), t_final=0.01)
