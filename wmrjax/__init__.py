"""wmrjax: a differentiable JAX simulator and gain tuner for slipping wheeled robots."""

from wmrjax._infra.compile_cache import enable_compile_cache
from wmrjax.control.adaptation import (
    Adaptation,
    BoundedAdaptation,
    ConditionalAdaptation,
    DeadZoneAdaptation,
)
from wmrjax.control.feedback_linearization import FeedbackLinearization
from wmrjax.control.gains import Gains, gain_space
from wmrjax.control.kinematic_law import KinematicLaw, LookAheadLaw, TargetLaw
from wmrjax.control.layers import Layers, PiecewiseLayers, SmoothLayers
from wmrjax.control.protocol import Controller, ControlOutput
from wmrjax.control.robust import AdaptiveGains, Robust
from wmrjax.control.saturation import HardSaturation, Saturation, SmoothSaturation
from wmrjax.identification.identify import identify
from wmrjax.identification.result import Identification
from wmrjax.identification.verdict import Verdict, verdict
from wmrjax.io.csv_log import read_csv
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.ros_bag import read_bag
from wmrjax.io.scenario_file import load_scenario, save_scenario
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory
from wmrjax.model.paper_plant import plant_rates
from wmrjax.model.plants import LagrangianPlant, PaperPlant, Plant, plant_derivative
from wmrjax.model.presets import figure_eight, heavier_robot, slip_window, torque_limited
from wmrjax.model.robot import RobotParams, coriolis_matrix, mass_matrix
from wmrjax.model.scenario import (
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
from wmrjax.model.signals import Signals, TargetState, signals_at
from wmrjax.params.space import ParamSpace, Positive, Real
from wmrjax.registry import build_controller, register_controller
from wmrjax.search.certificate import Spec, certify
from wmrjax.search.scenario_space import ScenarioSpace
from wmrjax.shorthands import simulate, simulate_batch, tracking_cost, tracking_cost_batch
from wmrjax.sim.costs import CostConfig, Costs
from wmrjax.sim.divergence import DivergenceLimits, Reason
from wmrjax.sim.metric import Metric, Sample
from wmrjax.sim.metrics import Metrics, trajectory_metrics
from wmrjax.sim.rollout import SaveAt, rollout, rollout_batch
from wmrjax.sim.settings import Settings
from wmrjax.sim.solution import Solution, Trajectory

__all__ = [
    "Adaptation",
    "AdaptiveGains",
    "BoundedAdaptation",
    "ConditionalAdaptation",
    "ControlOutput",
    "Controller",
    "CostConfig",
    "Costs",
    "DeadZoneAdaptation",
    "DivergenceLimits",
    "FeedbackLinearization",
    "Gains",
    "HardSaturation",
    "Identification",
    "KinematicLaw",
    "LagrangianPlant",
    "Layers",
    "LogNoise",
    "LookAheadLaw",
    "Metric",
    "Metrics",
    "PaperPlant",
    "PiecewiseLayers",
    "ParamSpace",
    "Plant",
    "Positive",
    "Real",
    "Reason",
    "RobotLog",
    "RobotParams",
    "Robust",
    "Sample",
    "SampleRanges",
    "Saturation",
    "SaveAt",
    "Settings",
    "Scenario",
    "ScenarioSpace",
    "Signals",
    "Sinusoid",
    "SlipProfile",
    "SmoothLayers",
    "SmoothSaturation",
    "Solution",
    "Spec",
    "Target",
    "TargetLaw",
    "TargetState",
    "Trajectory",
    "build_controller",
    "certify",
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
