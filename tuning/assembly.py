"""What a config builds: the objective of a run, and the tuners it asks for (the gradient
tuner, with the slip adversary of --robust adversarial, CMA-ES, Optuna)."""

from pathlib import Path

from tuning.adversary import slip_adversary, starting_points
from tuning.bayesian import optuna_method
from tuning.cmaes import cmaes_method
from tuning.config import OBJECT, TuneConfig
from tuning.gradient import gradient_method
from tuning.objective import Floors, Objective
from tuning.tuner import Method
from wmrjax import Controller, CostConfig, SampleRanges, Scenario, Settings
from wmrjax.model.plants import Plant
from wmrjax.registry import PLANTS, SATURATIONS


def objective_of(
    config: TuneConfig, controller: Controller, plant: Plant | None = None, saturation=None
) -> Objective:
    """The `Objective` of a config for `controller`; plant, saturation: objects that
    replace the config's named ones."""
    cost = CostConfig(
        error_start=config.error_start, barrier_width=config.barrier_width, settle=config.settle
    )
    weights = config.weights.as_weights()
    settings = Settings(
        dt=config.dt,
        t_final=config.t_final,
        cost=cost,
        plant=plant or _registered("plant", config.plant, PLANTS),
        saturation=saturation or _registered("saturation", config.saturation, SATURATIONS),
    )
    return Objective(controller, settings, weights, Floors(), controller.space())


def _registered(name: str, value: str, registry: dict):
    """registry[value], or a ValueError for a name that config.json recorded as an object."""
    if value.startswith(OBJECT):
        raise ValueError(
            f"config.{name} was {value[len(OBJECT) :]}, an object: pass it again as {name}="
        )
    return registry[value]


def average_start(iterations: int, fraction: float) -> int | None:
    """The first update whose iterate enters the returned mean: the last `fraction`
    of `iterations` are averaged (at least one); None for fraction 0 (the last iterate)."""
    if fraction == 0:
        return None
    return iterations - max(1, round(fraction * iterations)) + 1


def methods(
    config: TuneConfig, objective: Objective, box, pool: Scenario, ranges: SampleRanges
) -> list[tuple[Method, int]]:
    """The tuners of config.method, each with its number of iterations (generations).

    box: (low, high) of the search coordinates, or None; pool: the training pool,
    whose slips the adversary of --robust adversarial attacks within `ranges`.
    """
    adversary = points0 = None
    if config.robust == "adversarial":
        adversary = slip_adversary(
            pool,
            ranges,
            steps=config.adversary.steps,
            step_size=config.adversary.step_size,
            share=config.adversary.share,
        )
        points0 = starting_points(adversary, pool)
    optimizer = config.optimizer
    gradient = gradient_method(
        objective,
        learning_rate=optimizer.learning_rate,
        clip_norm=optimizer.clip_norm,
        box=box,
        decay_steps=optimizer.iterations,
        lr_final=optimizer.lr_final,
        grad_mode=optimizer.grad_mode,
        average_from=average_start(optimizer.iterations, optimizer.average_fraction),
        adversary=adversary,
        points0=points0,
    )
    cmaes = cmaes_method(
        objective,
        sigma0=config.cmaes.sigma,
        popsize=config.cmaes.popsize,
        box=box,
        seed=config.data.seed,
    )
    if config.method == "optuna":
        optuna = optuna_method(
            objective,
            sampler=config.optuna.sampler,
            trials=config.optuna.trials,
            box=box,
            seed=config.data.seed,
            out=Path(config.output.out),
        )
        return [(optuna, config.optuna.steps)]
    iterations = {"gradient": optimizer.iterations, "cmaes": config.cmaes.generations}
    chosen = ["gradient", "cmaes"] if config.method == "both" else [config.method]
    return [(m, iterations[m.name]) for m in (gradient, cmaes) if m.name in chosen]
