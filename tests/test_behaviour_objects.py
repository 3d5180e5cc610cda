"""The robust law's behaviours and the tuner's gradient mode are objects; their names are
shorthands that build the same objects, listed in `wmrjax.registry` for the command line."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import wmrjax as w
from tuning import optimize
from tuning.config import OBJECT, TuneConfig
from tuning.gradient import ForwardMode, GradMode, ReverseMode, loss_and_grad
from tuning.preflight import controller_of, recorded
from wmrjax.registry import (
    ADAPTATIONS,
    KINEMATIC_LAWS,
    LAYERS,
    PLANTS,
    SATURATIONS,
    SPACES,
    by_name,
)
from wmrjax.sim.settings import described

NAMES = [  # (field, name, object) of every shorthand of the robust controller
    ("layers", "smooth", w.SmoothLayers()),
    ("layers", "paper", w.PiecewiseLayers()),
    ("adaptation", "paper", w.DeadZoneAdaptation()),
    ("adaptation", "conditional", w.ConditionalAdaptation()),
    ("adaptation", "bounded", w.BoundedAdaptation()),
    ("kinematic_law", "paper", w.TargetLaw()),
    ("kinematic_law", "point", w.LookAheadLaw()),
]


@pytest.mark.parametrize(("field", "name", "obj"), NAMES, ids=lambda x: str(x))
def test_a_name_and_its_object_make_one_controller(field, name, obj):
    by_str, by_obj = w.Robust(**{field: name}), w.Robust(**{field: obj})
    assert by_str == by_obj and hash(by_str) == hash(by_obj)
    assert getattr(by_str, field) == obj and getattr(by_str, field).shorthand() == name


def test_names_and_objects_share_one_compiled_rollout_and_its_costs():
    gains = w.Gains.paper()
    scenario = w.torque_limited(w.paper_scenario(), limit=20.0)
    traces = []

    def costs(gains, controller):
        traces.append(controller)
        return w.tracking_cost(gains, scenario, controller=controller, t_final=0.3)

    costs = jax.jit(costs, static_argnums=1)  # the controller is static, as in the rollout
    names = w.Robust(layers="paper", adaptation="bounded", kinematic_law="point")
    objects = w.Robust(
        layers=w.PiecewiseLayers(), adaptation=w.BoundedAdaptation(), kinematic_law=w.LookAheadLaw()
    )
    first, second = costs(gains, names), costs(gains, objects)
    assert len(traces) == 1  # equal and equally hashed: the second call reuses the first
    jax.tree.map(np.testing.assert_array_equal, first, second)
    options = dict(layers="paper", adaptation="bounded", kinematic_law="point", t_final=0.3)
    by_names = w.tracking_cost(gains, scenario, **options)
    jax.tree.map(np.testing.assert_array_equal, by_names, first)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: w.Robust(layers="printed"), r"layers must be one of \['paper', 'smooth'\]"),
        (
            lambda: w.Robust(adaptation="wound-up"),
            r"adaptation must be one of \['bounded', 'conditional', 'paper'\]",
        ),
        (lambda: w.Robust(kinematic_law=3), r"kinematic_law must be one of \['paper', 'point'\]"),
        (
            lambda: w.FeedbackLinearization(kinematic_law="unicycle"),
            r"kinematic_law must be one of \['paper', 'point'\] or a .*KinematicLaw instance",
        ),
        (lambda: w.Robust(layers=w.BoundedAdaptation()), "layers must be one of"),
        (lambda: w.plant_derivative(0.0, None, None, None, None, "rigid"), "plant must be one"),
        (
            lambda: by_name({"saturation": "soft"}),
            r"saturation must be one of \['hard', 'smooth'\]",
        ),
        (lambda: GradMode.of("sideways"), r"grad_mode must be one of \['auto', 'fwd', 'rev'\]"),
    ],
    ids=["layers", "adaptation", "law", "fl law", "wrong kind", "plant", "saturation", "grad"],
)
def test_a_bad_name_is_a_value_error_listing_the_names(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@dataclasses.dataclass(frozen=True)
class HalfRateLayers(w.Layers):
    """A user's layers: the smooth ones, with the gains adapting at `fraction` of the rate."""

    fraction: float = 0.5

    def direction(self, x, width):
        return w.SmoothLayers().direction(x, width)

    def rate(self, x, width):
        return self.fraction * w.SmoothLayers().rate(x, width)


@dataclasses.dataclass(frozen=True)
class FrozenGains(w.Adaptation):
    """A user's adaptation law: Γ̂ and Ŷ never move."""

    def speed_limit(self, model):
        return None

    def limit(self, torque, gamma_rate, y_rate, model):
        return torque, jnp.zeros_like(gamma_rate), jnp.zeros_like(y_rate)


def test_a_users_layers_and_adaptation_run_without_registering_anything():
    gains, scenario = w.Gains.paper(), w.paper_scenario()
    assert HalfRateLayers().shorthand() is None and HalfRateLayers not in w.Layers.named().values()
    controller = w.Robust(layers=HalfRateLayers(), adaptation=FrozenGains())
    assert controller == w.Robust(layers=HalfRateLayers(0.5), adaptation=FrozenGains())
    state = controller.init_state(gains, scenario.estimate)
    target = w.signals_at(scenario, jnp.asarray(0.0)).target
    out = controller(target, scenario.pose0, jnp.zeros(2), state, gains, scenario.estimate)
    assert float(out.state_rate.gamma_hat) == 0.0 and float(out.state_rate.y_hat) == 0.0

    def loss(gains, controller):
        return w.tracking_cost(gains, scenario, controller=controller, t_final=1.0).loss

    frozen, paper = loss(gains, controller), loss(gains, w.Robust())
    assert np.isfinite(frozen) and frozen != paper
    grad = jax.grad(loss)(gains, w.Robust(layers=HalfRateLayers()))
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(grad))
    assert float(jnp.abs(grad.h)) > 0  # the user's rate carries H's gradient


def test_the_registry_lists_the_names_and_builds_the_objects():
    assert list(LAYERS) == ["smooth", "paper"] and LAYERS["paper"] == w.PiecewiseLayers()
    assert list(ADAPTATIONS) == ["paper", "conditional", "bounded"]
    assert ADAPTATIONS["bounded"] == w.BoundedAdaptation()
    assert list(KINEMATIC_LAWS) == ["paper", "point"]
    assert KINEMATIC_LAWS["point"] == w.LookAheadLaw()
    assert dict(PLANTS) == {"paper": w.PaperPlant(), "lagrangian": w.LagrangianPlant()}
    assert dict(SATURATIONS) == {"hard": w.HardSaturation(), "smooth": w.SmoothSaturation()}
    assert sorted(SPACES) == ["broad", "knots", "paper_box", "patches"]
    parser = optimize.build_parser()
    (grad_mode,) = [a for a in parser._actions if a.dest == "grad_mode"]
    assert list(grad_mode.choices) == list(GradMode.named()) == ["rev", "fwd", "auto"]


def test_a_class_declared_with_a_name_is_that_name_everywhere(monkeypatch):
    monkeypatch.setattr(w.Layers, "_classes", dict(w.Layers.named()))  # restored after

    @dataclasses.dataclass(frozen=True)
    class Mine(w.SmoothLayers, name="mine"):
        pass

    assert list(LAYERS) == ["smooth", "paper", "mine"] and LAYERS["mine"] == Mine()
    assert w.Robust(layers="mine").layers == Mine() and Mine().shorthand() == "mine"
    assert w.SmoothLayers().shorthand() == "smooth"  # its base keeps its own name
    with pytest.raises(ValueError, match="layers 'smooth' is taken by .*SmoothLayers"):

        @dataclasses.dataclass(frozen=True)
        class Impostor(w.Layers, name="smooth"):
            pass


def test_config_json_records_the_names_and_resume_rebuilds_the_controller():
    controller = w.Robust(adaptation="bounded", kinematic_law="point")
    config = recorded(TuneConfig(), controller, w.LagrangianPlant(), w.SmoothSaturation())
    assert (config.controller, config.adaptation, config.kinematic_law) == (
        "robust",
        "bounded",
        "point",
    )
    assert (config.plant, config.saturation) == ("lagrangian", "smooth")
    assert controller_of(config) == controller
    own = recorded(
        TuneConfig(), w.Robust(adaptation=FrozenGains()), w.PaperPlant(), w.HardSaturation()
    )
    assert own.controller.startswith(OBJECT) and own.adaptation is None
    assert described(controller) == {
        "type": "Robust",
        "kinematic_law": "point",
        "layers": "smooth",
        "adaptation": "bounded",
    }


def test_the_gradient_modes_are_objects_with_the_same_gradient():
    assert GradMode.of("rev") == ReverseMode() and GradMode.of("fwd") == ForwardMode()

    def loss(theta, batch):
        value = jnp.sum(batch * jnp.sin(theta) ** 2)
        return value, {"value": value}

    theta, batch = jnp.array([0.3, -1.2, 2.0]), jnp.array([1.0, 2.0, 3.0])
    (v_rev, _), g_rev = loss_and_grad(None, "rev", loss)(theta, batch)
    (v_fwd, aux), g_fwd = loss_and_grad(None, ForwardMode(), loss)(theta, batch)
    assert v_rev == v_fwd and aux["value"] == v_fwd
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-14)


def test_the_automatic_mode_is_forward_for_few_parameters_and_reverse_for_many():
    from tuning.gradient import FORWARD_MODE_MAX_PARAMS, AutoMode, grad_mode_line

    few, many = FORWARD_MODE_MAX_PARAMS, FORWARD_MODE_MAX_PARAMS + 1
    assert GradMode.of("auto") == AutoMode()
    assert AutoMode().for_size(few) == ForwardMode() and AutoMode().for_size(many) == ReverseMode()
    assert ReverseMode().for_size(few) == ReverseMode()  # an explicit mode stays itself

    def loss(theta, batch):  # which mode ran shows in the jaxpr: jvp or transpose
        value = jnp.sum(batch * jnp.sin(theta) ** 2)
        return value, value

    for n, expected in ((few, ForwardMode()), (many, ReverseMode())):
        theta, batch = jnp.linspace(-1.0, 1.0, n), jnp.arange(1.0, n + 1)
        (value, _), grad = jax.jit(loss_and_grad(None, "auto", loss))(theta, batch)
        (value_e, _), grad_e = jax.jit(loss_and_grad(None, expected, loss))(theta, batch)
        assert value == value_e
        np.testing.assert_array_equal(grad, grad_e)
        program = str(jax.make_jaxpr(loss_and_grad(None, "auto", loss))(theta, batch))
        assert program == str(jax.make_jaxpr(loss_and_grad(None, expected, loss))(theta, batch))
    assert grad_mode_line("auto", 8) == (
        f"gradient: forward mode (--grad-mode auto: forward mode up to "
        f"{FORWARD_MODE_MAX_PARAMS} parameters, reverse above; 8 here)"
    )
    assert grad_mode_line("rev", 8) == "gradient: reverse mode (--grad-mode rev)"
