"""Names for controllers, plants, motor models, the robust law's behaviours and the
scenario spaces: what the command line and the string options of `simulate` and
`tracking_cost` read, and what users extend.

`CONTROLLERS` maps a name to a controller class; `build_controller` makes an
instance with the options among its dataclass fields (the robust controller's
layers, adaptation and kinematic_law). `register_controller` adds a name. A
command-line tool also takes "path/to/file.py:ClassName" or "module:ClassName"
(`load_controller`), so a controller in the user's own file needs no registration.

`PLANTS`, `SATURATIONS`, `LAYERS`, `ADAPTATIONS` and `KINEMATIC_LAWS` map a name to the
object it stands for. They are read from the classes themselves: a class declared
with a name, `class MyLayers(wmrjax.Layers, name="mine")`, is in the table from then
on (`wmrjax._infra.named`), and a field such as `Robust(layers="mine")` takes it.
`SPACES` maps a name to a function that makes the scenario space.
"""

import dataclasses
import importlib
import importlib.util
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

from wmrjax._infra.named import Named
from wmrjax._infra.validation import check_option
from wmrjax.control.adaptation import Adaptation
from wmrjax.control.feedback_linearization import FeedbackLinearization
from wmrjax.control.kinematic_law import KinematicLaw
from wmrjax.control.layers import Layers
from wmrjax.control.protocol import Controller
from wmrjax.control.robust import Robust
from wmrjax.control.saturation import Saturation
from wmrjax.model.plants import Plant
from wmrjax.search.scenario_space import ScenarioSpace, broad, knot_box, paper_box, patch_box


class NameTable(Mapping):
    """name -> an instance (with its defaults) of each named class of a behaviour base,
    in the order the classes were declared; read when looked up, so it lists later
    named classes too."""

    def __init__(self, base: type[Named]):
        self.base = base

    def __getitem__(self, name: str):
        return self.base.named()[name]()

    def __iter__(self) -> Iterator[str]:
        return iter(self.base.named())

    def __len__(self) -> int:
        return len(self.base.named())

    def __repr__(self) -> str:
        return f"NameTable({self.base.__name__}: {', '.join(self)})"


CONTROLLERS: dict[str, type[Controller]] = {"robust": Robust, "fl": FeedbackLinearization}
CONTROLLER_OPTIONS = ("layers", "adaptation", "kinematic_law")  # the options a name can take
PLANTS = NameTable(Plant)  # "paper", "lagrangian"
SATURATIONS = NameTable(Saturation)  # "hard", "smooth"
LAYERS = NameTable(Layers)  # "smooth", "paper"
ADAPTATIONS = NameTable(Adaptation)  # "paper", "conditional", "bounded"
KINEMATIC_LAWS = NameTable(KinematicLaw)  # "paper", "point"
SPACES: dict[str, Callable[[], ScenarioSpace]] = {  # experiments.worst_case --space
    "paper_box": paper_box,
    "knots": knot_box,
    "patches": patch_box,
    "broad": broad,
}


def register_controller(name: str, cls: type[Controller]) -> None:
    """Make `cls` (a frozen-dataclass `Controller` subclass) available as `name`."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"register_controller needs a Controller subclass, got {cls!r}")
    CONTROLLERS[name] = cls


def load_controller(spec: str) -> type[Controller]:
    """The controller class of a registered name, "file.py:ClassName" or "module:ClassName"."""
    if spec in CONTROLLERS:
        return CONTROLLERS[spec]
    if ":" not in spec:
        raise ValueError(
            f"controller must be one of {sorted(CONTROLLERS)}, or FILE.py:CLASS or "
            f"MODULE:CLASS for a controller of your own, got {spec!r}"
        )
    where, _, name = spec.rpartition(":")
    if where.endswith(".py"):
        module = _load_file(Path(where), spec)
    else:
        module = importlib.import_module(where)
    if not hasattr(module, name):
        defined = ", ".join(
            sorted(
                key
                for key, value in vars(module).items()
                if isinstance(value, type)
                and issubclass(value, Controller)
                and value.__module__ == module.__name__
            )
        )
        raise ValueError(
            f"controller {spec!r}: there is no class {name} in {where}; the Controller "
            f"subclasses it defines: {defined or 'none'}"
        )
    cls = getattr(module, name)
    if not (isinstance(cls, type) and issubclass(cls, Controller)):
        raise ValueError(f"controller {spec!r}: {name} in {where} is not a wmrjax.Controller class")
    return cls


_FILES = {}  # resolved path -> module: a file is executed once, so its classes stay the same


def _load_file(path: Path, spec: str):
    if not path.is_file():
        raise ValueError(f"controller {spec!r}: no file {path}")
    key = path.resolve()
    if key not in _FILES:
        module_spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[path.stem] = module  # dataclasses and pickle look classes up here
        module_spec.loader.exec_module(module)
        _FILES[key] = module
    return _FILES[key]


def build_controller(spec: str = "robust", **options) -> Controller:
    """An instance of the controller `spec` (`load_controller`) with the options it has.

    options: any of `CONTROLLER_OPTIONS`; those that are not fields of the class
    are ignored (FL has no layers or adaptation), a None is the class default.
    """
    cls = load_controller(spec)
    fields = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else ()
    return cls(**{k: v for k, v in options.items() if k in fields and v is not None})


def by_name(options: dict) -> dict:
    """The keyword arguments of `wmrjax.rollout` for string options.

    options: controller (a name, default "robust"), layers, adaptation,
    kinematic_law, plant ("paper" or "lagrangian") and saturation ("hard" or
    "smooth") as names, and any other arguments of `rollout`, passed through.
    """
    rest = dict(options)
    named = {k: rest.pop(k) for k in CONTROLLER_OPTIONS if k in rest}
    controller = rest.pop("controller", "robust")
    if isinstance(controller, str):
        check_option("controller", controller, CONTROLLERS)
        controller = build_controller(controller, **named)
    elif named:
        raise ValueError(f"the options {sorted(named)} are fields of a controller object")
    for name, registry in (("plant", PLANTS), ("saturation", SATURATIONS)):
        if isinstance(rest.get(name), str):
            check_option(name, rest[name], registry)
            rest[name] = registry[rest[name]]
    return {"controller": controller, **rest}
