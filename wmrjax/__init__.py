"""wmrjax: a differentiable JAX simulator and gain tuner for slipping wheeled robots."""

from wmrjax.compile_cache import enable_compile_cache
from wmrjax.control import AdaptiveGains, Controller, ControlOutput
from wmrjax.costs import CostConfig, Costs
from wmrjax.divergence import DivergenceLimits, Reason
from wmrjax.feedback_linearization import FeedbackLinearization
from wmrjax.gains import Gains, gain_space
from wmrjax.identify import Identification, Verdict, identify, verdict
from wmrjax.logs import LogNoise, RobotLog, log_from_trajectory, read_bag, read_csv
from wmrjax.metrics import Metrics, trajectory_metrics
from wmrjax.plant import plant_rates
from wmrjax.plants import LagrangianPlant, PaperPlant, Plant, plant_derivative
from wmrjax.presets import figure_eight, heavier_robot, slip_window, torque_limited
from wmrjax.registry import build_controller, register_controller
from wmrjax.robot import RobotParams, coriolis_matrix, mass_matrix
from wmrjax.robust import Robust
from wmrjax.rollout import (
    SaveAt,
    Trajectory,
    rollout,
    rollout_batch,
    simulate,
    simulate_batch,
    tracking_cost,
    tracking_cost_batch,
)
from wmrjax.saturation import HardSaturation, Saturation, SmoothSaturation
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
    with_knots,
)
from wmrjax.scenario_file import load_scenario, save_scenario
from wmrjax.scenario_space import ScenarioSpace
from wmrjax.signals import Signals, TargetState, signals_at
from wmrjax.space import ParamSpace, Positive, Real

__all__ = [
    "AdaptiveGains",
    "ControlOutput",
    "Controller",
    "CostConfig",
    "Costs",
    "DivergenceLimits",
    "FeedbackLinearization",
    "Gains",
    "HardSaturation",
    "Identification",
    "LagrangianPlant",
    "LogNoise",
    "Metrics",
    "PaperPlant",
    "ParamSpace",
    "Plant",
    "Positive",
    "Real",
    "Reason",
    "RobotLog",
    "RobotParams",
    "Robust",
    "SampleRanges",
    "Saturation",
    "SaveAt",
    "Scenario",
    "ScenarioSpace",
    "Signals",
    "Sinusoid",
    "SlipProfile",
    "SmoothSaturation",
    "Target",
    "TargetState",
    "Trajectory",
    "build_controller",
    "coriolis_matrix",
    "enable_compile_cache",
    "figure_eight",
    "gain_space",
    "heavier_robot",
    "identify",
    "verdict",
    "Verdict",
    "load_scenario",
    "log_from_trajectory",
    "mass_matrix",
    "nominal_scenario",
    "paper_scenario",
    "plant_derivative",
    "plant_rates",
    "read_bag",
    "read_csv",
    "register_controller",
    "rollout",
    "rollout_batch",
    "sample_scenarios",
    "save_scenario",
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
    "with_knots",
]
