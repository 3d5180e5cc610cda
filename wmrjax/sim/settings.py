"""How the rollouts of a study are run: one `Settings` object for the rollout, the tuner,
the worst-case search and the certificate."""

import dataclasses

from wmrjax._infra.named import Named
from wmrjax.control.saturation import HardSaturation, Saturation
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.sim.costs import CostConfig
from wmrjax.sim.divergence import DivergenceLimits
from wmrjax.sim.metric import Metric


@dataclasses.dataclass(frozen=True, kw_only=True)
class Settings:
    """Everything of a rollout but the controller, its parameters and the scenario.

    Attributes:
        plant: the true robot's dynamics, a `wmrjax.Plant` (`PaperPlant()`, the
            printed (12), or `LagrangianPlant()`).
        saturation: how `RobotParams.torque_limit` clips the torque, a
            `wmrjax.Saturation` (no effect without a limit).
        dt: s, the RK4 step.
        t_final: s, the horizon (rounded to whole steps).
        cost: `CostConfig`, how a rollout is scored (may hold traced values).
        limits: `DivergenceLimits`, what counts as divergence (may hold traced values).
        metrics: a tuple of `wmrjax.Metric`, the user's metrics, each accumulated at
            every healthy step; their values are `Solution.metrics[name]`. Default
            (): none, and the rollout computes only its `Costs`.
    """

    plant: Plant = PaperPlant()
    saturation: Saturation = HardSaturation()
    dt: float = 1e-3
    t_final: float = 20.0
    cost: CostConfig = CostConfig()
    limits: DivergenceLimits = DivergenceLimits()
    metrics: tuple[Metric, ...] = ()

    def replace(self, **changes) -> "Settings":
        """These settings with the fields in `changes` replaced (`dataclasses.replace`)."""
        return with_options(self, changes, "Settings.replace")

    def describe(self) -> dict:
        """The settings as JSON-able values (what a run records): each object (plant,
        saturation, metric) as its class name and fields, cost and limits as dicts."""
        return {
            "plant": described(self.plant),
            "saturation": described(self.saturation),
            "dt": self.dt,
            "t_final": self.t_final,
            "cost": self.cost._asdict(),
            "limits": self.limits._asdict(),
            "metrics": [described(metric) for metric in self.metrics],
        }


def described(value):
    """A frozen dataclass (a controller, plant, saturation, metric) as JSON-able values:
    its class name and its fields, a behaviour object among them (`Robust.layers`, ...)
    by its name (`Named.shorthand`) where it has one; any other value as it is."""
    if not dataclasses.is_dataclass(value):
        return value
    fields = dataclasses.asdict(value)
    for field in dataclasses.fields(value):
        behaviour = getattr(value, field.name)
        if isinstance(behaviour, Named) and behaviour.shorthand() is not None:
            fields[field.name] = behaviour.shorthand()
    return {"type": type(value).__name__, **fields}


FIELDS = tuple(field.name for field in dataclasses.fields(Settings))


def with_options(settings: Settings | None, options: dict, caller: str) -> Settings:
    """`settings` (default `Settings()`) with the keyword `options` of `caller` replaced.

    An option that is not a field of `Settings` raises a TypeError that names the fields.
    """
    if settings is None:
        settings = Settings()
    if not isinstance(settings, Settings):
        raise ValueError(f"{caller}: settings must be a wmrjax.Settings, got {settings!r}")
    unknown = sorted(set(options) - set(FIELDS))
    if unknown:
        raise TypeError(
            f"{caller} got the unknown option(s) {unknown}; its options are the fields of "
            f"wmrjax.Settings: {', '.join(FIELDS)} (and save)"
        )
    return dataclasses.replace(settings, **options) if options else settings
