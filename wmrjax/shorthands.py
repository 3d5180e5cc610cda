"""The rollout with its controller, plant and saturation given by name: `simulate`,
`tracking_cost` and their `_batch` forms (`wmrjax.registry.by_name` reads the names).

They sit above the simulation layer, at the edge with the registries: the rollout
itself knows only the protocols (`wmrjax.Controller`, `wmrjax.Plant`, `wmrjax.Saturation`).
"""

from wmrjax.model.scenario import Scenario
from wmrjax.registry import by_name
from wmrjax.sim.costs import CostConfig, Costs
from wmrjax.sim.rollout import SaveAt, rollout, rollout_batch
from wmrjax.sim.solution import Trajectory


def simulate(gains, scenario: Scenario, **options) -> Trajectory:
    """`rollout` recording every step, with the controller, plant and saturation by name
    (`wmrjax.registry.by_name`: controller="robust", layers="smooth", ..., plant="paper"):
    its `Solution.trajectory`."""
    solution = rollout(params=gains, scenario=scenario, save=SaveAt(steps=True), **by_name(options))
    return solution.trajectory


def tracking_cost(gains, scenario: Scenario, cost: CostConfig = CostConfig(), **options) -> Costs:
    """`rollout`'s integrated `Costs` (its `Solution.costs`), with the options by name as
    in `simulate`."""
    return rollout(params=gains, scenario=scenario, cost=cost, **by_name(options)).costs


def simulate_batch(gains, scenarios: Scenario, **options) -> Trajectory:
    """`simulate` over a batch of scenarios: `rollout_batch` with the options by name."""
    return rollout_batch(
        params=gains, scenarios=scenarios, save=SaveAt(steps=True), **by_name(options)
    ).trajectory


def tracking_cost_batch(
    gains, scenarios: Scenario, cost: CostConfig = CostConfig(), **options
) -> Costs:
    """`tracking_cost` over a batch of scenarios: `rollout_batch` with the options by name."""
    return rollout_batch(params=gains, scenarios=scenarios, cost=cost, **by_name(options)).costs
