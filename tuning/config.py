"""One typed, versioned configuration of a tuning run: every setting and its default, once.

`TuneConfig` is what `tuning.run.tune` takes: the run's own settings (controller,
tuner, horizon, cost windows, torque limit) and one frozen sub-config per part of the
run: `optimizer` (the gradient tuner), `cmaes`, `optuna` (--method optuna), `adversary`
(--robust adversarial),
`weights` (the objective's), `data` (scenarios, pools, held-out sets, seeds) and
`output` (the files). Every setting also has one flat name: its key in config.json
and its option's name ("batch_size" is `data.batch_size`, `--batch-size`;
"weight_tracking" is `weights.tracking`). `FIELDS` maps the flat names to the fields,
`TuneConfig.of` and `TuneConfig.replace` take them, `TuneConfig.to_dict` gives them,
so config.json stays flat and a run's old one reads as it did. `tuning.optimize`
builds its command line from the fields (`option` metadata: help text, flag,
choices). A setting whose default is None and that a torque limit changes takes it
from a named preset (`PRESETS`, chosen by `torque_limit`; `with_presets`).
"""

import copy
import dataclasses
import math
import types
import typing
from typing import ClassVar

from tuning.objective import STIFFNESS_UNDER_LIMIT, Weights
from wmrjax.io.export import FORMATS
from wmrjax.model.scenario import SampleRanges
from wmrjax.registry import ADAPTATIONS, KINEMATIC_LAWS, PLANTS, SATURATIONS
from wmrjax.sim.settings import Settings

VERSION = 2  # of config.json; 1: the files from before it had one
OBJECT = "object:"  # config.json's prefix of an object given to tune() that has no name
METHODS = ("gradient", "cmaes", "optuna", "both")
SAMPLERS = ("tpe", "cmaes", "gp")
ROBUST = ("none", "adversarial")

# the values of the settings left None, without and with a torque limit (by flat name)
PRESETS = {
    "unlimited": {"adaptation": "paper", "kinematic_law": "paper", "weight_stiffness": 0.3},
    "torque_limited": {
        "adaptation": "bounded",
        "kinematic_law": "point",
        "weight_stiffness": STIFFNESS_UNDER_LIMIT,
    },
}
LIMIT_DEPENDENT = {
    name: (PRESETS["unlimited"][name], PRESETS["torque_limited"][name])
    for name in PRESETS["unlimited"]
}
assert PRESETS["unlimited"]["weight_stiffness"] == Weights().stiffness


def option(
    default, help: str, *, flag=None, choices=None, default_text=None, metavar=None, cli=True
):
    """A setting of `TuneConfig` or of a sub-config, with what its command-line option needs.

    flag: the option's spelling if not --the-flat-name; default_text: how --help states
    the default (else the value); metavar: the value's name in --help; cli: False
    for a setting of the config file only.
    """
    meta = dict(
        help=help, flag=flag, choices=choices, default_text=default_text, metavar=metavar, cli=cli
    )
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True)
class OptimizerConfig:
    """The gradient tuner (`tuning.gradient`): optax Adam on the search coordinates."""

    PREFIX: ClassVar[str] = ""  # of the flat names

    iterations: int = option(40, "gradient steps")
    learning_rate: float = option(
        0.1,
        "Adam learning rate in the search coordinates (the logs of positive parameters)",
        flag="--lr",
    )
    lr_final: float = option(
        0.1,
        "where the learning rate falls to, as a fraction of --lr, along a cosine over "
        "--iterations; 1: constant",
    )
    clip_norm: float = option(1.0, "gradient global-norm clip")
    average_fraction: float = option(
        0.75,
        "the gradient tuner returns the mean of its iterates (in the search coordinates) over "
        "this last fraction of its "
        "updates (Polyak-Ruppert averaging: less sensitive to the last batches); 0: the last "
        "iterate",
    )
    grad_mode: str = option(
        "auto",
        "how the gradient is taken: rev (reverse mode), fwd (forward mode, one tangent per "
        "parameter), auto (forward mode up to 8 parameters, reverse mode above: the one "
        "that tunes faster, compile included, as measured; the log says which; "
        "docs/performance.md)",
        choices=("rev", "fwd", "auto"),
    )


@dataclasses.dataclass(frozen=True)
class CMAESConfig:
    """The CMA-ES baseline (`tuning.cmaes`)."""

    PREFIX: ClassVar[str] = "cmaes_"

    generations: int = option(30, "CMA-ES generations")
    sigma: float = option(
        0.3, "CMA-ES initial sigma in the search coordinates (log units for a positive parameter)"
    )
    popsize: int | None = option(
        None,
        "CMA-ES population",
        default_text="cma's, 4 + 3 ln n for n parameters: 10 for the 8 gains",
    )


@dataclasses.dataclass(frozen=True)
class OptunaConfig:
    """Bayesian optimisation and Optuna's other samplers (`tuning.bayesian`, --method optuna)."""

    PREFIX: ClassVar[str] = "optuna_"

    sampler: str = option(
        "tpe",
        "--method optuna: Optuna's sampler: tpe (tree-structured Parzen estimator, with the "
        "constant liar for its parallel trials), cmaes (Optuna's CMA-ES, with its own start: "
        "the box's centre) or gp (Gaussian-process BO with log expected "
        "improvement; needs PyTorch: pip install -e '.[optuna-gp]')",
        flag="--sampler",
        choices=SAMPLERS,
    )
    steps: int = option(
        30, "--method optuna: iterations, each asking --optuna-trials trials of the sampler"
    )
    trials: int = option(
        4,
        "--method optuna: trials per iteration, asked together and scored in one batched "
        "call on that iteration's training batch",
    )


@dataclasses.dataclass(frozen=True)
class AdversaryConfig:
    """The slip adversary of --robust adversarial (`tuning.adversary`)."""

    PREFIX: ClassVar[str] = "adversary_"

    steps: int = option(2, "--robust adversarial: ascent steps per training step")
    step_size: float = option(
        0.05, "--robust adversarial: each ascent step, as a fraction of each entry's box width"
    )
    share: float = option(
        0.25, "--robust adversarial: the weight of the attacked scenarios' terms, in [0, 1]"
    )
    cost_rate: float = option(
        0.02,
        "--robust adversarial: the nominal cost accepted per unit of attacked improvement. "
        "It returns the evaluated iterate of lowest attacked worst ISE w whose attack finds "
        "no divergence and whose every held-out mean is at most cost_rate × f worse than the "
        "initial gains', f = 1 - w/w0 > 0; where none is, the initial gains and exit status "
        "3 (tuning.robust_choice)",
    )
    check_restarts: int = option(
        4, "--robust adversarial: starting points of the search that attacks the candidates"
    )
    check_steps: int = option(
        40, "--robust adversarial: ascent steps of that search from each starting point"
    )


WEIGHT_HELP = {  # tuning.objective.Weights: each term is 1 for the initial gains
    "transient": "weight of ∫‖e‖²dt before --error-start, the approach",
    "tracking": "weight of ∫‖e‖²dt after --error-start, tracking under slip",
    "settled": "weight of max ‖e‖ after --settle",
    "rms_torque": "weight of RMS torque",
    "peak_torque": "weight of peak torque",
    "divergence": "weight of (|ζ1| barrier + horizon lost to divergence) / t_final",
    "worst": "share of the batch objective given to the mean of the worst scenarios",
    "worst_fraction": "fraction of the batch that counts as the worst",
    "no_worse": "weight of the penalty on each metric's batch mean term above 0.99, i.e. "
    "less than 1 %% better than the initial gains' (a soft constraint)",
    "stiffness": "weight of the inner loop's stiffness for the RK4 step, from 0 at "
    "dt × rate = 2.4 to 1 at RK4's limit 2.785 (past it the torque chatters)",
}


def _weight(name: str):
    limited = f"weight_{name}" in LIMIT_DEPENDENT
    return option(None if limited else getattr(Weights(), name), WEIGHT_HELP[name])


@dataclasses.dataclass(frozen=True)
class WeightsConfig:
    """The objective's weights (`tuning.objective.Weights`, one field each)."""

    PREFIX: ClassVar[str] = "weight_"

    transient: float = _weight("transient")
    tracking: float = _weight("tracking")
    settled: float = _weight("settled")
    rms_torque: float = _weight("rms_torque")
    peak_torque: float = _weight("peak_torque")
    divergence: float = _weight("divergence")
    worst: float = _weight("worst")
    worst_fraction: float = _weight("worst_fraction")
    no_worse: float = _weight("no_worse")
    stiffness: float | None = _weight("stiffness")

    def as_weights(self) -> Weights:
        """These weights as the objective's `Weights` (the presets applied)."""
        return Weights(**{name: getattr(self, name) for name in Weights._fields})


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """The run's scenarios: the training pool and its batches, the held-out set, their seeds."""

    PREFIX: ClassVar[str] = ""

    batch_size: int = option(8, "training scenarios per step")
    pool_size: int = option(
        64, "training scenarios drawn once, batches taken from them (their references once)"
    )
    heldout_size: int = option(16, "held-out scenarios, evaluated with the named ones")
    family_size: int = option(
        16,
        "held-out scenarios drawn from each slip family that the run does not train on "
        "(tuning.families: knot profiles, slip patches), reported apart at dt/4 and never "
        "used to choose the gains; 0: none",
    )
    train_families: str | None = option(
        None,
        "train on a mixture too: comma-separated FAMILY=FRACTION of tuning.families.UNSEEN "
        "(knots, patches), the fraction of the training pool drawn from each family at its "
        "report's slip magnitude, the rest from the ranges; the report then marks those "
        "families as trained on, e.g. patches=0.25",
        default_text="none: the ranges only",
        metavar="SPEC",
    )
    seed: int = option(0, "seed of the training batches and of CMA-ES")
    heldout_seed: int | None = option(None, "held-out seed", default_text="seed + 1000")
    ranges: dict | None = option(
        None, "the scenario distribution: wmrjax.SampleRanges fields as [low, high]", cli=False
    )
    scenario: str | None = option(
        None,
        "tune for one scenario: a JSON scenario file (wmrjax.io.scenario_file) or the "
        "identified.json of python -m tuning.identify; the training pool and the held-out "
        "draws are drawn around it, each identified leaf spread by --scenario-spread × its "
        "standard error, and the held-out set is it and those draws, in place of the "
        "distribution of ranges and the named scenarios",
        default_text="none: the distribution of ranges",
        metavar="FILE",
    )
    accept_failed_identification: bool = option(
        False,
        "--scenario: tune for an identified.json that python -m tuning.identify marked failed "
        "(its fit does not explain its log; refused without this flag)",
    )
    scenario_spread: float = option(
        1.0, "--scenario: the standard deviation of the draws, in standard errors"
    )
    fixed_batch: bool = option(
        False, "reuse one training batch instead of drawing a fresh one per step"
    )


@dataclasses.dataclass(frozen=True)
class OutputConfig:
    """What a run writes, and where."""

    PREFIX: ClassVar[str] = ""

    export: str | None = option(
        None,
        "also write the returned gains in these comma-separated formats: json, yaml, ros2 "
        "(gains.yaml, gains_ros2.yaml: a ROS 2 parameter file with units in comments; "
        "wmrjax.io.export)",
        default_text="gains.json only",
        metavar="FORMATS",
    )
    ros_node: str = option(
        "wmrjax_controller", "--export ros2: the node whose ros__parameters hold the gains"
    )
    checkpoint_every: int = option(10, "checkpoint every k iterations, 0 for never")
    plots: bool = option(True, "skip the PNG plots", flag="--no-plots")
    out: str | None = option(
        None,
        "output directory; one that holds files is refused unless --resume or --overwrite",
        default_text="a fresh ./wmrjax-runs/tune-<time>",
        metavar="DIR",
    )


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Every setting of a tuning run (config.json); see `python -m tuning.optimize --help`.

    The run's own settings are fields here, the others are in the sub-configs
    `optimizer`, `cmaes`, `optuna`, `adversary`, `weights`, `data` and `output`.
    """

    controller: str = option(
        "robust",
        "the controller tuned: a name in wmrjax.registry.CONTROLLERS, or a wmrjax.Controller "
        "subclass in your own file or module, e.g. my_law.py:PDFeedforward "
        "(docs/extending.md); it starts from its default_params() unless --init-gains",
        metavar="NAME|FILE.py:CLASS",
    )
    method: str = option(
        "gradient",
        "tuner: optax gradient descent, CMA-ES, Optuna (--sampler: Bayesian optimisation "
        "and others; pip install -e '.[optuna]'), or both gradient and CMA-ES compared",
        choices=METHODS,
    )
    robust: str = option(
        "none",
        "adversarial: each gradient step first moves every batch scenario's slips toward its "
        "worst case within the slip box of experiments.worst_case --space paper_box, widened to "
        "hold the training distribution's slips (PGD, warm-started from the scenario's last "
        "visit), then descends on the objective of the drawn scenarios plus --adversary-share × "
        "the attacked ones' terms but torque (tuning.adversary); it returns the evaluated "
        "iterate most robust under a fixed attack whose nominal cost --adversary-cost-rate "
        "accepts (tuning.robust_choice)",
        choices=ROBUST,
    )
    error_start: float = option(3.0, "s; end of the transient, start of tracking under slip")
    settle: float | None = option(
        None, "s; max ‖e‖ counts from here", default_text="10, or t_final/2 if shorter"
    )
    barrier_width: float = option(
        0.1, "m; width of the divergence term's barrier on |ζ1|, 0 for none"
    )
    t_final: float = option(Settings.t_final, "s; rollout horizon")
    dt: float = option(Settings.dt, "s; RK4 step")
    torque_limit: float | None = option(
        None,
        "N·m per wheel: the motors of the true robot and of the controller's model saturate "
        "here, in training and in the held-out report; chooses the preset torque_limited",
        default_text="no limit",
        metavar="N_M",
    )
    adaptation: str | None = option(
        None,
        "the robust controller's adaptive laws: the paper's; conditional: frozen while the "
        "torque saturates (anti-windup); bounded: conditional, and the outer loop's feedback "
        "bounded to a braking speed of the model (wmrjax.control.robust)",
        choices=ADAPTATIONS,
    )
    kinematic_law: str | None = option(
        None,
        "the outer law: the paper's (15), with h singular where the target is on the axle "
        "line; point: h at the set point, which steers the velocity of P and is never "
        "singular (wmrjax.control.kinematic_law)",
        choices=KINEMATIC_LAWS,
    )
    saturation: str = option(
        "hard",
        "how the torque limit clips: exactly, or smoothly so that gradients pass saturated "
        "stretches (wmrjax.control.saturation)",
        choices=tuple(SATURATIONS),
    )
    plant: str = option(
        "paper",
        "the robot's dynamics in training and evaluation: the paper's (12), or derived from "
        "the kinetic energy (wmrjax.model.lagrangian)",
        choices=tuple(PLANTS),
    )
    init_gains: str | None = option(
        None,
        "JSON file of initial parameters, as gains.json holds them",
        default_text="the controller's default_params(), for the robust controller Gains.paper()",
        metavar="FILE",
    )
    bounds: bool = option(
        True,
        "do not clip the parameters into the box of the controller's space() (for the robust "
        "controller wmrjax.control.gains.BOUNDS)",
        flag="--no-bounds",
    )
    eval_every: int = option(5, "held-out evaluation every k iterations")
    time_budget: float | None = option(
        None,
        "s; each tuner stops after the iteration during which its tuning time passes this "
        "(history.csv's elapsed_s less eval_s, the held-out evaluations'; compilation "
        "included), and its gains are then evaluated as at a last iteration; the gradient "
        "tuner's schedule (the cosine of --lr-final, the averaging of --average-fraction) "
        "still follows --iterations",
        default_text="none: every iteration",
        metavar="S",
    )
    margin: bool = option(
        False,
        "after tuning, report the robustness margin of the initial and the returned gains "
        "on each slip family (wmrjax.search.margin: the largest slip magnitude at which its "
        "default search finds no divergence; at the run's settings, minutes per family) in "
        "result.json; not with --scenario",
    )
    float32: bool = option(False, "run in float32 instead of float64")
    compile_cache: bool = option(
        True, "compiled code kept on disk (wmrjax._infra.compile_cache)", cli=False
    )
    version: int = option(VERSION, "the version of this format", cli=False)
    optimizer: OptimizerConfig = OptimizerConfig()
    cmaes: CMAESConfig = CMAESConfig()
    optuna: OptunaConfig = OptunaConfig()
    adversary: AdversaryConfig = AdversaryConfig()
    weights: WeightsConfig = WeightsConfig()
    data: DataConfig = DataConfig()
    output: OutputConfig = OutputConfig()

    @classmethod
    def of(cls, **settings) -> "TuneConfig":
        """The config of these settings, by flat name (e.g. `TuneConfig.of(out="DIR",
        iterations=60)`); every other setting its default."""
        return cls().replace(**settings)

    def replace(self, **settings) -> "TuneConfig":
        """This config with the settings named by their flat names replaced; a
        TypeError names an unknown one."""
        unknown = sorted(set(settings) - set(FIELDS))
        if unknown:
            raise TypeError(f"unknown settings {unknown}; the settings are {list(FIELDS)}")
        own, parts = {}, {}
        for name, value in settings.items():
            part, leaf = PLACES[name]
            (own if part is None else parts.setdefault(part, {}))[leaf] = value
        for part, values in parts.items():
            own[part] = dataclasses.replace(getattr(self, part), **values)
        return dataclasses.replace(self, **own)

    def setting(self, name: str):
        """The value of a setting by its flat name, e.g. "weight_tracking"."""
        part, leaf = PLACES[name]
        return getattr(self if part is None else getattr(self, part), leaf)

    def with_presets(self) -> "TuneConfig":
        """The settings left None filled from the preset of the torque limit, settle
        from the horizon, and ranges from `wmrjax.SampleRanges()`."""
        preset = PRESETS["unlimited" if self.torque_limit is None else "torque_limited"]
        filled = {k: v for k, v in preset.items() if self.setting(k) is None}
        if self.settle is None:
            filled["settle"] = min(10.0, self.t_final / 2)
        if self.data.ranges is None:
            filled["ranges"] = {k: list(v) for k, v in SampleRanges()._asdict().items()}
        return self.replace(**filled)

    def checked(self) -> "TuneConfig":
        """`with_presets`, checked: a ValueError names the first bad setting by its option."""
        config = self.with_presets()
        problem = _problem(config)
        if problem:
            raise ValueError(problem)
        return config

    def to_dict(self) -> dict:
        """The settings as config.json holds them: flat, by flat name, in `KEYS`' order."""
        return {name: copy.deepcopy(self.setting(name)) for name in KEYS}


SUBCONFIGS = {  # TuneConfig's field -> its sub-config class
    f.name: f.type for f in dataclasses.fields(TuneConfig) if dataclasses.is_dataclass(f.type)
}
# the flat names, in the order of --help and of config.json (as before the sub-configs)
KEYS = (
    *("controller", "method", "iterations", "batch_size", "pool_size", "heldout_size"),
    *("family_size", "train_families", "seed"),
    *("heldout_seed", "learning_rate", "lr_final", "clip_norm", "average_fraction", "robust"),
    *("adversary_steps", "adversary_step_size", "adversary_share", "adversary_cost_rate"),
    *("adversary_check_restarts", "adversary_check_steps"),
    *(f"weight_{name}" for name in Weights._fields),
    *("error_start", "settle", "barrier_width", "ranges", "scenario"),
    *("accept_failed_identification", "scenario_spread", "export", "ros_node", "t_final", "dt"),
    *("torque_limit", "adaptation", "kinematic_law", "saturation", "plant", "fixed_batch"),
    *("grad_mode", "init_gains", "bounds", "eval_every", "time_budget", "margin"),
    "checkpoint_every",
    *("cmaes_generations", "cmaes_sigma", "cmaes_popsize"),
    *("optuna_sampler", "optuna_steps", "optuna_trials", "float32", "plots"),
    *("compile_cache", "out", "version"),
)


def _places() -> tuple[dict[str, dataclasses.Field], dict[str, tuple[str | None, str]]]:
    """`FIELDS` and `PLACES`, in `KEYS`' order."""
    places = {}
    for field in dataclasses.fields(TuneConfig):
        if field.name not in SUBCONFIGS:
            places[field.name] = (None, field)
            continue
        kind = SUBCONFIGS[field.name]
        for leaf in dataclasses.fields(kind):
            places[kind.PREFIX + leaf.name] = (field.name, leaf)
    if sorted(places) != sorted(KEYS):
        raise AssertionError(f"KEYS misses or repeats settings: {sorted(places)} vs {KEYS}")
    fields = {name: places[name][1] for name in KEYS}
    return fields, {name: (places[name][0], places[name][1].name) for name in KEYS}


# flat name -> its field; flat name -> (the sub-config's name in TuneConfig, None for
# TuneConfig's own settings; the field's name there)
FIELDS, PLACES = _places()


def flag(name: str) -> str:
    """The command-line spelling of a setting, e.g. "--lr" for learning_rate."""
    return FIELDS[name].metadata["flag"] or "--" + name.replace("_", "-")


POSITIVE = (
    "iterations",
    "batch_size",
    "pool_size",
    "learning_rate",
    "clip_norm",
    "t_final",
    "dt",
    "eval_every",
    "cmaes_generations",
    "cmaes_sigma",
    "adversary_step_size",
    "adversary_check_restarts",
    "adversary_check_steps",
    "optuna_steps",
    "optuna_trials",
)
NONNEGATIVE = (
    "heldout_size",
    "family_size",
    "error_start",
    "barrier_width",
    "lr_final",
    "average_fraction",
    "checkpoint_every",
    "adversary_steps",
    "adversary_share",
    "adversary_cost_rate",
    "scenario_spread",
    *(name for name in FIELDS if name.startswith("weight_")),
)


def _problem(config: "TuneConfig") -> str | None:
    """The first thing wrong with a config whose presets are applied (None: nothing),
    naming the command-line option."""
    for name in POSITIVE + NONNEGATIVE:
        value = config.setting(name)
        low_ok = value > 0 if name in POSITIVE else value >= 0
        if not (math.isfinite(value) and low_ok):
            bound = "> 0" if name in POSITIVE else ">= 0"
            return f"{flag(name)} must be finite and {bound}, got {value}"
    data, output = config.data, config.output
    if config.margin and data.scenario is not None:
        return "--margin searches slips of the paper's scenario: not with --scenario"
    if config.robust == "adversarial" and data.scenario is not None:
        return "--robust adversarial searches the slips of --ranges' box: not with --scenario"
    if output.export is not None:
        unknown = sorted(set(output.export.split(",")) - set(FORMATS))
        if unknown:
            return f"--export takes a comma-separated list of {list(FORMATS)}, got {unknown}"
    if data.accept_failed_identification and data.scenario is None:
        return "--accept-failed-identification needs --scenario"
    if config.time_budget is not None and not (
        math.isfinite(config.time_budget) and config.time_budget > 0
    ):
        return f"--time-budget must be finite and > 0 s, got {config.time_budget}"
    if config.method == "optuna" and not config.bounds:
        return "--method optuna samples the parameters' box: not with --no-bounds"
    if config.robust == "adversarial" and config.method != "gradient":
        return f"--robust adversarial needs --method gradient, got --method {config.method}"
    for name in (
        "lr_final",
        "average_fraction",
        "weight_worst",
        "weight_worst_fraction",
        "adversary_share",
    ):
        if config.setting(name) > 1:
            return f"{flag(name)} must be in [0, 1], got {config.setting(name)}"
    if config.t_final < config.dt:
        return f"--t-final {config.t_final} must be at least one step, --dt {config.dt}"
    popsize = config.cmaes.popsize
    if popsize is not None and popsize < 2:
        return f"--cmaes-popsize must be >= 2 (CMA-ES ranks candidates), got {popsize}"
    if data.batch_size > data.pool_size:
        return f"--batch-size {data.batch_size} is larger than --pool-size {data.pool_size}"
    if not config.error_start < config.t_final:
        return f"--error-start {config.error_start} must be before --t-final {config.t_final}"
    if config.torque_limit is None:
        for name, inert in (
            ("adaptation", ("conditional", "bounded")),
            ("saturation", ("smooth",)),
        ):
            if getattr(config, name) in inert:
                return (
                    f"{flag(name)} {getattr(config, name)} needs --torque-limit (no effect without)"
                )
    elif not (math.isfinite(config.torque_limit) and config.torque_limit > 0):
        return f"--torque-limit must be finite and > 0 N·m, got {config.torque_limit}"
    if not 0 <= config.settle < config.t_final:
        return f"--settle {config.settle} must be in [0, --t-final {config.t_final})"
    return None


def base_type(field: dataclasses.Field) -> type:
    """int, float, str, bool or dict: the type of a setting without its None."""
    kind = field.type
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        (kind,) = [k for k in typing.get_args(kind) if k is not type(None)]
    return kind


def check_value(name: str, value) -> str | None:
    """What is wrong with `value` for the setting of flat name `name` (None: nothing)."""
    field = FIELDS[name]
    if value is None:
        return None if field.default is None or name == "out" else f"{name} cannot be null"
    if isinstance(value, str) and value.startswith(OBJECT):
        return (
            f"{name} was {value[len(OBJECT) :]}, an object given to tuning.run.tune that has "
            "no name to rebuild it from: continue the run from a script, with "
            "tune(config, controller, plant=..., saturation=..., resume=True)"
        )
    kind = base_type(field)
    allowed = (int, float) if kind is float else kind
    if not isinstance(value, allowed) or (isinstance(value, bool) and kind is not bool):
        what = "a number" if kind is float else f"of type {kind.__name__}"
        return f"{name} must be {what}, got {value!r}"
    choices = field.metadata["choices"]
    if choices is not None and value not in choices:
        return f"{name} must be one of {list(choices)}, got {value!r}"
    return None


# what a version-1 file (before the field existed) meant by leaving these out
MIGRATIONS = {
    "weight_no_worse": 0.0,  # a run started before the penalty existed
    "weight_stiffness": 0.0,  # or before the stiffness term
    "average_fraction": 0.0,  # or before the averaging
    "kinematic_law": "paper",  # or before the point law
    "controller": "robust",  # or before controllers were objects
}


def from_dict(values: dict, *, saved: bool = False) -> tuple[dict, list[str]]:
    """(settings by flat name, problems) of a config file's object (flat, as config.json
    holds it); saved: a run's own config.json, where a version-1 file's missing settings
    take `MIGRATIONS`."""
    problems = []
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        problems.append(f"unknown keys {unknown}; valid keys: {sorted(FIELDS)}")
    version = values.get("version", 1)
    if not isinstance(version, int) or version > VERSION:
        problems.append(f"version {version!r} is newer than this wmrjax reads ({VERSION})")
    known = {k: v for k, v in values.items() if k in FIELDS}
    problems += [p for p in (check_value(k, v) for k, v in known.items()) if p]
    if saved and version == 1:
        known = {**MIGRATIONS, **known}
    known.pop("version", None)  # read into this version's format
    return known, problems
