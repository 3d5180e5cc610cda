"""What a tuning run checks before its first rollout, and what config.json records of
the objects it was given.

`preflight` raises the ValueError of the first setting that cannot work with the
controller and its parameters (a usage error of `python -m tuning.optimize`), so
that nothing fails after a long run. `recorded` gives the config as config.json
holds it: the names of the controller, plant and saturation that ran, so that
`--resume` rebuilds the same run, or an `OBJECT` entry that it refuses by name.
"""

import dataclasses

import jax
import numpy as np

from tuning.bayesian import missing
from tuning.config import OBJECT, TuneConfig, flag
from tuning.families import check_mixture
from wmrjax._infra.named import Named
from wmrjax._infra.validation import check_component
from wmrjax.control.protocol import Controller
from wmrjax.identification.spread import load_identified
from wmrjax.identification.verdict import failure_causes
from wmrjax.io.export import check_exportable
from wmrjax.model.scenario import paper_scenario
from wmrjax.params.space import ParamSpace, load_json
from wmrjax.registry import CONTROLLERS, build_controller
from wmrjax.sim.costs import CostConfig
from wmrjax.sim.rollout import rollout

CONTROLLER_SETTINGS = ("adaptation", "kinematic_law")  # settings that are controller fields


def controller_of(config: TuneConfig) -> Controller:
    """The controller of a config: `controller` with the settings among its fields (the
    robust controller's adaptation and kinematic_law)."""
    options = {name: getattr(config, name) for name in CONTROLLER_SETTINGS}
    return build_controller(config.controller, **options)


def check_precision(config: TuneConfig) -> None:
    """The process's precision must be the config's: a float64 run needs jax_enable_x64."""
    x64 = bool(jax.config.jax_enable_x64)
    if not x64 and not config.float32:
        raise ValueError(
            "jax_enable_x64 is off, so this run would compute in float32 while config.float32 "
            'is False: call jax.config.update("jax_enable_x64", True) at the start of your '
            "script, before any array is made, or set float32=True for a float32 run"
        )
    if x64 and config.float32:
        raise ValueError(
            "config.float32 is True but jax_enable_x64 is on, so this run would compute in "
            'float64: call jax.config.update("jax_enable_x64", False) first, or set float32=False'
        )


def check_applies(config: TuneConfig, controller: Controller) -> None:
    """`check_settings_apply` to the controller settings of config."""
    check_settings_apply(controller, {name: getattr(config, name) for name in CONTROLLER_SETTINGS})


def check_settings_apply(controller: Controller, settings: dict) -> None:
    """Each setting given (not None) must be a field of the controller, of the same
    value where the controller object was made elsewhere; settings: {name: value}."""
    fields = {f.name for f in dataclasses.fields(controller)}
    for name, value in settings.items():
        if value is None:
            continue
        kind = type(controller).__name__
        if name not in fields:
            raise ValueError(
                f"{flag(name)} {value}: the controller {kind} has no field {name!r}, so the "
                "setting would do nothing; leave it out"
            )
        current = getattr(controller, name)
        if _setting(current) != value:
            raise ValueError(
                f"{flag(name)} {value}: the controller given has {name}="
                f"{_setting(current) or current!r}; leave the setting out, or make them agree"
            )


def _setting(value):
    """A controller field as config.json records it: a behaviour object (`Robust.adaptation`,
    ...) by its name, None for one without a name; any other value as it is."""
    return value.shorthand() if isinstance(value, Named) else value


def check_controller(controller: Controller, params) -> None:
    """A ValueError, in the user's terms, unless controller is a frozen, hashable
    `wmrjax.Controller` that params fit and whose output the rollout integrates:
    one step of the paper scenario is traced (`jax.eval_shape`: nothing is compiled
    or computed), so that a faulty controller stops a tool before its first rollout."""
    check_component("controller", controller, Controller)
    controller.check_params(params)
    step = CostConfig(error_start=0.0, settle=0.0)
    try:
        jax.eval_shape(
            lambda p: rollout(controller, p, paper_scenario(), dt=1e-3, t_final=1e-3, cost=step),
            params,
        )
    except ValueError:
        raise
    except Exception as exc:  # the user's code, traced: its own error, named as such
        raise ValueError(
            f"{controller!r} fails when traced for one step: {type(exc).__name__}: {exc}"
        ) from exc


def preflight(config: TuneConfig, controller: Controller, params0) -> None:
    """Raise ValueError naming the first setting of config that cannot run with
    controller from params0 (a config whose presets are not yet applied): the
    controller itself (`check_controller`), its settings, params0, the export of
    parameters of params0's shape (node name and values), --scenario's
    identification, --train-families' mixture, and what --method optuna needs (its
    packages, a finite box)."""
    check_controller(controller, params0)
    check_applies(config, controller)
    check_mixture(config)
    if config.method == "optuna":
        check_optuna(config, controller.space())
    output, data = config.output, config.data
    if output.export:
        try:
            check_exportable(
                controller.space().to_dict(params0), output.export, node=output.ros_node
            )
        except ValueError as exc:
            raise ValueError(f"--export {output.export}: {exc}") from None
    if data.scenario is not None:
        try:
            load_identified(data.scenario, accept_failed=data.accept_failed_identification)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--scenario {data.scenario}: {exc}") from None


def check_optuna(config: TuneConfig, space: ParamSpace) -> None:
    """--method optuna's sampler must be installed, and every parameter bounded."""
    problem = missing(config.optuna.sampler)
    if problem:
        raise ValueError(problem)
    low, high = space.box()
    finite = np.isfinite(low) & np.isfinite(high)
    unbounded = [name for name, ok in zip(space.names(), finite, strict=True) if not ok]
    if unbounded:
        raise ValueError(
            f"--method optuna samples within the parameters' box: {unbounded} have an infinite "
            "bound in the search coordinates (none given, or a Positive from 0, whose log is "
            "-inf): give them finite bounds in the controller's space()"
        )


def accepted_failure(config: TuneConfig) -> list[str]:
    """The line that says a run tunes for a failed identification, as
    --accept-failed-identification asked ([] where it does not)."""
    data = config.data
    if data.scenario is None or not data.accept_failed_identification:
        return []
    causes = failure_causes(load_json(data.scenario, lambda values: values))
    if not causes:
        return []
    return [
        f"--scenario {data.scenario} is a failed identification ({'; '.join(causes)}): "
        "tuned for all the same, as --accept-failed-identification asks"
    ]


def box_warnings(space: ParamSpace, params0) -> list[str]:
    """One line per entry of params0 outside the box of space, which the tuner clips."""
    return [
        f"the initial {name} = {value:g} lies outside its box [{low:g}, {high:g}]: the tuner "
        f"starts from {min(max(value, low), high):g}, and the 'before' numbers are for that value"
        for name, value, low, high in space.outside_box(params0)
    ]


def recorded(config: TuneConfig, controller: Controller, plant, saturation) -> TuneConfig:
    """config as config.json records the run: the registered names of the plant and
    saturation objects, and a controller spec that rebuilds `controller` (with its
    own adaptation and kinematic_law, None where it has no such field); an object
    without such a name is recorded as OBJECT + its repr, which --resume refuses."""
    fields = {f.name for f in dataclasses.fields(controller)}
    options = {
        n: _setting(getattr(controller, n)) if n in fields else None for n in CONTROLLER_SETTINGS
    }
    return dataclasses.replace(
        config,
        controller=_controller_spec(config.controller, controller, options),
        plant=_name(plant),
        saturation=_name(saturation),
        **options,
    )


def _name(value) -> str:
    """The name of a plant or saturation (`Named.shorthand`), else OBJECT + its repr."""
    name = value.shorthand() if isinstance(value, Named) else None
    return name or OBJECT + repr(value)


def _controller_spec(spec: str, controller: Controller, options: dict) -> str:
    """spec, or a registered name, if it builds controller with options; else OBJECT + repr."""
    names = [n for n, cls in CONTROLLERS.items() if cls is type(controller)]
    for candidate in (spec, *names):
        try:
            if build_controller(candidate, **options) == controller:
                return candidate
        except (ValueError, ImportError, TypeError):
            continue
    return OBJECT + repr(controller)
