"""How the rollouts of a study are run: one `Settings` object for the rollout, the tuner,
the worst-case search and the certificate."""

import dataclasses

from wmrjax.control.saturation import HardSaturation, Saturation
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.sim.costs import CostConfig
from wmrjax.sim.divergence import DivergenceLimits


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
    """

    plant: Plant = PaperPlant()
    saturation: Saturation = HardSaturation()
    dt: float = 1e-3
    t_final: float = 20.0
    cost: CostConfig = CostConfig()
    limits: DivergenceLimits = DivergenceLimits()

    def replace(self, **changes) -> "Settings":
        """These settings with the fields in `changes` replaced (`dataclasses.replace`)."""
        return with_options(self, changes, "Settings.replace")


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
