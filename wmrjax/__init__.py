"""wmrjax: a differentiable JAX simulator and gain tuner for slipping wheeled robots."""

from wmrjax.compile_cache import enable_compile_cache
from wmrjax.control import AdaptiveGains, ControlOutput
from wmrjax.costs import CostConfig, Costs
from wmrjax.divergence import DivergenceLimits, Reason
from wmrjax.gains import Gains
from wmrjax.metrics import Metrics, trajectory_metrics
from wmrjax.plant import plant_rates
from wmrjax.plants import plant_derivative
from wmrjax.presets import figure_eight, heavier_robot, slip_window, torque_limited
from wmrjax.robot import RobotParams, coriolis_matrix, mass_matrix
from wmrjax.rollout import (
    Trajectory,
    simulate,
    simulate_batch,
    tracking_cost,
    tracking_cost_batch,
)
from wmrjax.scenario import (
    SampleRanges,
    Scenario,
    Sinusoid,
    SlipProfile,
    Target,
    nominal_scenario,
    paper_scenario,
    sample_scenarios,
    scenario_at,
    stack_scenarios,
)
from wmrjax.signals import Signals, TargetState, signals_at

__all__ = [
    "AdaptiveGains",
    "ControlOutput",
    "CostConfig",
    "Costs",
    "DivergenceLimits",
    "Gains",
    "Metrics",
    "Reason",
    "RobotParams",
    "SampleRanges",
    "Scenario",
    "Signals",
    "Sinusoid",
    "SlipProfile",
    "Target",
    "TargetState",
    "Trajectory",
    "coriolis_matrix",
    "enable_compile_cache",
    "figure_eight",
    "heavier_robot",
    "mass_matrix",
    "nominal_scenario",
    "paper_scenario",
    "plant_derivative",
    "plant_rates",
    "sample_scenarios",
    "scenario_at",
    "signals_at",
    "simulate",
    "simulate_batch",
    "slip_window",
    "stack_scenarios",
    "torque_limited",
    "tracking_cost",
    "tracking_cost_batch",
    "trajectory_metrics",
]
