"""Auto-tune the robust controller's gains over a distribution of slip scenarios.

    python -m tuning.optimize                    # the default run (README: measured times)
    python -m tuning.optimize --no-compile-cache # the same, compiling everything afresh
    python -m tuning.optimize --config run.json  # settings from a file; flags override it
    python -m tuning.optimize --help             # every option and its default

Tunes Λ, K, H, Ψ, ς, κ (the logs of the eight entries) over 20 s rollouts of
scenarios drawn by `wmrjax.sample_scenarios`. Each scenario is scored by what
users measure (`wmrjax.Costs`): ∫‖e‖²dt in the transient (before
--error-start) and under slip (after it), max ‖e‖ after --settle, RMS and peak
torque, each divided by its value for the initial gains on the same scenario,
plus a divergence term; the batch objective mixes the mean score with the
mean of the worst scenarios and adds a penalty on each metric whose batch
mean is not at least 1 % better than the initial gains' (tuning.objective).
Reports every metric before and after on held-out scenarios (named ones,
several outside the training ranges, and drawn ones), at dt and dt/4.
Everything is written to --out.
"""

import argparse
import datetime
import json
import math
import platform
import sys
import time
from pathlib import Path

import jax

from tuning.objective import STIFFNESS_UNDER_LIMIT, Weights
from wmrjax.compile_cache import add_compile_cache_flag, enable_compile_cache
from wmrjax.devices import configure_cpu
from wmrjax.rollout import CHOICES
from wmrjax.scenario import SampleRanges

EPILOG = """\
files written to --out:
  config.json              every setting of the run: a valid --config file, read by --resume
  result.json              every held-out metric before and after, per scenario and on average,
                           at dt and at dt/4 (the dt/4 check), the objective, gains, wall times
  history.csv              one row per iteration: loss, gradient norm, gains, held-out loss
  gains.json               the tuned gains (wmrjax.Gains.load reads it);
                           gains_cmaes.json as well with --method both
  checkpoint_<method>.pkl  the optimiser state, every --checkpoint-every iterations
  loss_curves.png, paper_tracking_<method>.png, metric_changes_<method>.png   unless --no-plots

the gains returned (gains.json; "final_gains" in result.json): each tuner's final
gains (the gradient tuner's: the mean of its iterates, --average-fraction); if those are
worse than the initial gains on the held-out loss, instead the gains with the lowest
held-out loss among those evaluated every --eval-every steps (the initial gains among
them), with a WARNING and result.json's "selection" saying which. A WARNING also names
every held-out mean (at dt/4) that the returned gains make worse.

exit status: 0 done; 2 a usage error (nothing run); 3 done, but a tuner ended worse
than it started on the held-out loss, so its gains are that fallback; 1 an error.

config file (--config FILE): a JSON object with any of the keys of config.json (the
options' names with "_" for "-", e.g. "t_final", "batch_size", "learning_rate"), plus
"ranges": the scenario distribution, any fields of wmrjax.SampleRanges as [low, high]
(the others keep their defaults), e.g.
  {"iterations": 60, "ranges": {"long_amp": [0.5, 2.5], "t_on": [1.0, 8.0]}}
Options given on the command line override the file; its "out", if any, is ignored
(the output directory comes from --out only).
"""

DEFAULTS = dict(
    method="gradient",  # the differentiable tuner; "cmaes" or "both" for the baseline
    iterations=40,  # Adam steps
    batch_size=8,  # training scenarios per step
    pool_size=64,  # training scenarios, drawn once; their reference costs are computed once
    heldout_size=16,  # drawn held-out scenarios (plus the named ones)
    seed=0,  # training batches and CMA-ES
    heldout_seed=None,  # None: seed + 1000, so held-out never overlaps training
    learning_rate=0.1,  # Adam step in log-gain units (≈ 10 % per step)
    lr_final=0.1,  # the learning rate falls to this fraction of --lr over the run (cosine)
    clip_norm=1.0,  # global-norm clip of the gradient
    average_fraction=0.75,  # the gains returned: the mean of the last 75 % of the iterates
    **{f"weight_{k}": v for k, v in Weights()._asdict().items() if k != "stiffness"},
    weight_stiffness=None,  # None: Weights().stiffness, or STIFFNESS_UNDER_LIMIT under a limit
    error_start=3.0,  # s: the transient ends and tracking under slip starts here
    settle=None,  # s: max ‖e‖ counts from here; None: 10 s, or half the horizon if shorter
    barrier_width=0.1,  # m: the divergence term's barrier on |ζ1| starts this far from the limit
    ranges=None,  # the scenario distribution, wmrjax.SampleRanges fields (config file only)
    t_final=20.0,  # s: horizon of training and held-out rollouts (the paper's)
    dt=1e-3,  # s: RK4 step
    torque_limit=None,  # N·m per wheel on the true robot and the model; None: no limit
    adaptation=None,  # robust adaptive laws; None: see LIMIT_DEPENDENT
    kinematic_law=None,  # the outer law: "paper" (15) or "point"; None: see LIMIT_DEPENDENT
    saturation="hard",  # how the torque limit clips: "hard" (exact) or "smooth" (wmrjax.saturation)
    plant="paper",  # the dynamics: the paper's (12) or "lagrangian" (from the kinetic energy)
    fixed_batch=False,  # True: the same training batch every step
    grad_mode="fwd",  # forward mode, 8 tangents: no memory for the horizon; at this batch, with
    # whole loops as one kernel (wmrjax.devices.configure_cpu), 0.21 s a step against 2.6-19.6 s
    # for "rev" (docs/performance.md)
    init_gains=None,  # JSON path; None: Gains.paper()
    bounds=True,  # clip log-gains into tuning.params.Bounds()
    eval_every=5,  # held-out evaluation every k iterations
    checkpoint_every=10,  # checkpoint every k iterations (0: never)
    cmaes_generations=30,  # CMA-ES generations
    cmaes_sigma=0.3,  # CMA-ES initial step in log-gain units
    cmaes_popsize=None,  # None: cma's default, 4 + 3 ln 8 = 10
    float32=False,  # default float64: gradients through long horizons need it
    plots=True,
    compile_cache=True,  # compiled code kept on disk (wmrjax.compile_cache): fast repeated runs
)


# the settings whose default (None) depends on --torque-limit: (without a limit, with one)
LIMIT_DEPENDENT = {
    "adaptation": ("paper", "bounded"),
    "kinematic_law": ("paper", "point"),
    "weight_stiffness": (Weights().stiffness, STIFFNESS_UNDER_LIMIT),
}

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


def build_parser() -> argparse.ArgumentParser:
    d = DEFAULTS
    p = argparse.ArgumentParser(
        prog="python -m tuning.optimize",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="JSON file of settings (see below); flags given here override it",
    )
    p.add_argument(
        "--method",
        choices=["gradient", "cmaes", "both"],
        default=d["method"],
        help="tuner: optax gradient descent, CMA-ES, or both compared (default: %(default)s)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=d["iterations"],
        help="gradient steps (default: %(default)s)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=d["batch_size"],
        help="training scenarios per step (default: %(default)s)",
    )
    p.add_argument(
        "--heldout-size",
        type=int,
        default=d["heldout_size"],
        help="held-out scenarios, evaluated with the paper scenario (default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=d["seed"], help="seed (default: %(default)s)")
    p.add_argument(
        "--heldout-seed",
        type=int,
        default=d["heldout_seed"],
        help="held-out seed (default: seed + 1000)",
    )
    p.add_argument(
        "--lr",
        dest="learning_rate",
        type=float,
        default=d["learning_rate"],
        help="Adam learning rate on log-gains (default: %(default)s)",
    )
    p.add_argument(
        "--lr-final",
        type=float,
        default=d["lr_final"],
        help="where the learning rate falls to, as a fraction of --lr, along a cosine over"
        " --iterations; 1: constant (default: %(default)s)",
    )
    p.add_argument(
        "--clip-norm",
        type=float,
        default=d["clip_norm"],
        help="gradient global-norm clip (default: %(default)s)",
    )
    p.add_argument(
        "--average-fraction",
        type=float,
        default=d["average_fraction"],
        help="the gradient tuner returns the mean of the log-gains over this last fraction"
        " of its updates (Polyak-Ruppert averaging: less sensitive to the last batches);"
        " 0: the last iterate (default: %(default)s)",
    )
    p.add_argument(
        "--pool-size",
        type=int,
        default=d["pool_size"],
        help="training scenarios drawn once, batches taken from them (default: %(default)s)",
    )
    for name, help_text in WEIGHT_HELP.items():
        p.add_argument(
            f"--weight-{name.replace('_', '-')}",
            type=float,
            default=d[f"weight_{name}"],
            help=f"{help_text} (default: {_limit_dependent_default(f'weight_{name}')})",
        )
    p.add_argument(
        "--error-start",
        type=float,
        default=d["error_start"],
        help="s; end of the transient, start of tracking under slip (default: %(default)s)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=d["settle"],
        help="s; max ‖e‖ counts from here (default: 10, or t_final/2 if shorter)",
    )
    p.add_argument(
        "--barrier-width",
        type=float,
        default=d["barrier_width"],
        help="m; width of the divergence term's barrier on |ζ1|, 0 for none (default: %(default)s)",
    )
    p.add_argument(
        "--t-final",
        type=float,
        default=d["t_final"],
        help="s; rollout horizon (default: %(default)s)",
    )
    p.add_argument("--dt", type=float, default=d["dt"], help="s; RK4 step (default: %(default)s)")
    p.add_argument(
        "--torque-limit",
        type=float,
        default=d["torque_limit"],
        metavar="N_M",
        help="N·m per wheel: the motors of the true robot and of the controller's model "
        "saturate here, in training and in the held-out report (default: no limit)",
    )
    p.add_argument(
        "--adaptation",
        choices=CHOICES["adaptation"],
        default=d["adaptation"],
        help="the robust controller's adaptive laws: the paper's; conditional: frozen while "
        "the torque saturates (anti-windup); bounded: conditional, and the outer loop's "
        "feedback bounded to a braking speed of the model (wmrjax.robust) "
        f"(default: {_limit_dependent_default('adaptation')})",
    )
    p.add_argument(
        "--kinematic-law",
        choices=list(CHOICES["kinematic_law"]),
        default=d["kinematic_law"],
        help="the outer law: the paper's (15), with h singular where the target is on the "
        "axle line; point: h at the set point, which steers the velocity of P and is never "
        f"singular (wmrjax.kinematic_law) (default: {_limit_dependent_default('kinematic_law')})",
    )
    p.add_argument(
        "--plant",
        choices=list(CHOICES["plant"]),
        default=d["plant"],
        help="the robot's dynamics in training and evaluation: the paper's (12), or derived "
        "from the kinetic energy (wmrjax.lagrangian) (default: %(default)s)",
    )
    p.add_argument(
        "--saturation",
        choices=list(CHOICES["saturation"]),
        default=d["saturation"],
        help="how the torque limit clips: exactly, or smoothly so that gradients pass "
        "saturated stretches (wmrjax.saturation) (default: %(default)s)",
    )
    p.add_argument(
        "--fixed-batch",
        action="store_true",
        default=d["fixed_batch"],
        help="reuse one training batch instead of drawing a fresh one per step",
    )
    p.add_argument(
        "--grad-mode",
        choices=["rev", "fwd"],
        default=d["grad_mode"],
        help="reverse or forward-mode gradient (default: %(default)s)",
    )
    p.add_argument(
        "--init-gains",
        default=d["init_gains"],
        help="JSON file of initial gains (default: Gains.paper())",
    )
    p.add_argument(
        "--no-bounds",
        dest="bounds",
        action="store_false",
        help="do not clip the gains into tuning.params.Bounds()",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=d["eval_every"],
        help="held-out evaluation every k iterations (default: %(default)s)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=d["checkpoint_every"],
        help="checkpoint every k iterations, 0 for never (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-generations",
        type=int,
        default=d["cmaes_generations"],
        help="CMA-ES generations (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-sigma",
        type=float,
        default=d["cmaes_sigma"],
        help="CMA-ES initial sigma in log-gain units (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-popsize",
        type=int,
        default=d["cmaes_popsize"],
        help="CMA-ES population (default: cma's, 10 for 8 parameters)",
    )
    p.add_argument(
        "--float32",
        action="store_true",
        default=d["float32"],
        help="run in float32 instead of float64",
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG plots")
    add_compile_cache_flag(p)
    p.set_defaults(ranges=d["ranges"])  # the scenario distribution: from --config only
    p.add_argument(
        "--out", default=None, help="output directory (default: a fresh ./wmrjax-runs/<timestamp>)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint, with its config.json",
    )
    return p


def _option(parser: argparse.ArgumentParser, dest: str) -> str:
    """The command-line spelling of a setting, e.g. "--lr" for learning_rate."""
    for action in parser._actions:
        if action.dest == dest and action.option_strings:
            return action.option_strings[0]
    return dest


def _limit_dependent_default(name: str) -> str:
    """The default of a setting as --help states it."""
    if name not in LIMIT_DEPENDENT:
        return "%(default)s"
    free, limited = LIMIT_DEPENDENT[name]
    return f"{limited} with --torque-limit, else {free}"


def _check_args(parser: argparse.ArgumentParser, args) -> None:
    for name, (free, limited) in LIMIT_DEPENDENT.items():
        if getattr(args, name) is None:
            setattr(args, name, free if args.torque_limit is None else limited)
    positive = [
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
    ]
    nonnegative = [
        "heldout_size",
        "error_start",
        "barrier_width",
        "lr_final",
        "average_fraction",
        "checkpoint_every",
        *(f"weight_{name}" for name in WEIGHT_HELP),
    ]
    for name in positive + nonnegative:
        value = getattr(args, name)
        low_ok = value > 0 if name in positive else value >= 0
        if not (math.isfinite(value) and low_ok):
            bound = "> 0" if name in positive else ">= 0"
            parser.error(f"{_option(parser, name)} must be finite and {bound}, got {value}")
    for name in ("lr_final", "average_fraction", "weight_worst", "weight_worst_fraction"):
        if getattr(args, name) > 1:
            parser.error(f"{_option(parser, name)} must be in [0, 1], got {getattr(args, name)}")
    if args.t_final < args.dt:
        parser.error(f"--t-final {args.t_final} must be at least one step, --dt {args.dt}")
    if args.cmaes_popsize is not None and args.cmaes_popsize < 2:
        parser.error(
            f"--cmaes-popsize must be >= 2 (CMA-ES ranks candidates), got {args.cmaes_popsize}"
        )
    if args.batch_size > args.pool_size:
        parser.error(f"--batch-size {args.batch_size} is larger than --pool-size {args.pool_size}")
    if not args.error_start < args.t_final:
        parser.error(f"--error-start {args.error_start} must be before --t-final {args.t_final}")
    if args.settle is None:
        args.settle = min(10.0, args.t_final / 2)
    if args.torque_limit is None:
        for name, inert in (
            ("adaptation", ("conditional", "bounded")),
            ("saturation", ("smooth",)),
        ):
            if getattr(args, name) in inert:
                parser.error(
                    f"{_option(parser, name)} {getattr(args, name)} needs --torque-limit "
                    "(no effect without)"
                )
    elif not (math.isfinite(args.torque_limit) and args.torque_limit > 0):
        parser.error(f"--torque-limit must be finite and > 0 N·m, got {args.torque_limit}")
    if not 0 <= args.settle < args.t_final:
        parser.error(f"--settle {args.settle} must be in [0, --t-final {args.t_final})")


def _ranges(parser: argparse.ArgumentParser, given) -> dict:
    """The scenario ranges: SampleRanges defaults, updated from the config file's "ranges"."""
    ranges = {name: list(pair) for name, pair in SampleRanges()._asdict().items()}
    if given is None:
        return ranges
    if not isinstance(given, dict):
        parser.error(f'config "ranges" must be a JSON object, got {given!r}')
    unknown = sorted(set(given) - set(ranges))
    if unknown:
        parser.error(f'config "ranges": unknown keys {unknown}; valid keys: {list(ranges)}')
    for name, pair in given.items():
        ok = isinstance(pair, list | tuple) and len(pair) == 2
        if not (ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in pair)):
            parser.error(f'config "ranges.{name}" must be [low, high], two numbers, got {pair}')
        ranges[name] = [float(x) for x in pair]
    try:
        SampleRanges(**{name: tuple(pair) for name, pair in ranges.items()}).check()
    except ValueError as exc:
        parser.error(f"config {exc}")
    return ranges


def _read_config(parser: argparse.ArgumentParser, path: str, option: str = "--config") -> dict:
    """The settings of a config file, checked against DEFAULTS (names, types, choices).

    option: the flag that named the file, for the error messages.
    """
    where = f"{option} {path}"
    try:
        values = json.loads(Path(path).read_text())
    except OSError as exc:
        parser.error(f"{where}: {exc.strerror}")
    except json.JSONDecodeError as exc:
        parser.error(f"{where} is not valid JSON: {exc}")
    if not isinstance(values, dict):
        parser.error(f"{where} must hold a JSON object, got {type(values).__name__}")
    allowed = set(DEFAULTS) | {"out"}
    unknown = sorted(set(values) - allowed)
    if unknown:
        parser.error(f"{where}: unknown keys {unknown}; valid keys: {sorted(allowed)}")
    choices = {a.dest: a.choices for a in parser._actions if a.choices is not None}
    types = {a.dest: a.type for a in parser._actions}  # of the options whose default is None
    for name, value in values.items():
        default = DEFAULTS.get(name)
        if value is None and default is None:  # None: the option's own default, e.g. "auto"
            continue
        if name in choices and value not in choices[name]:
            parser.error(f"{where}: {name} must be one of {list(choices[name])}, got {value!r}")
        if default is None:
            kind = {float: (int, float), int: int}.get(types.get(name))
            if kind and (not isinstance(value, kind) or isinstance(value, bool)):
                parser.error(f"{where}: {name} must be a number, got {value!r}")
            continue
        kind = (int, float) if isinstance(default, float) else type(default)
        if not isinstance(value, kind) or isinstance(value, bool) is not isinstance(default, bool):
            parser.error(f"{where}: {name} must be of type {type(default).__name__}, got {value!r}")
    return values


def parse_args(argv=None, parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """Defaults < --config file < command line; or, with --resume, the run's config.json.

    Every problem ends in `parser.error`: one "error:" line and exit status 2.
    """
    parser = parser or build_parser()
    first, _ = parser.parse_known_args(argv)
    if first.config:
        values = _read_config(parser, first.config)
        values.pop("out", None)  # a run's own config.json names its directory: not reused
        parser.set_defaults(**values)
    args = parser.parse_args(argv)
    if args.resume:
        if not args.out:
            parser.error("--resume needs --out DIR of the run to continue")
        saved = Path(args.out) / "config.json"
        if not saved.is_file():
            parser.error(f"--resume: {args.out} holds no run to continue (no config.json)")
        values = _read_config(parser, str(saved), "--resume")
        values.setdefault("weight_no_worse", 0.0)  # a run started before the penalty existed
        values.setdefault("weight_stiffness", 0.0)  # or before the stiffness term
        values.setdefault("average_fraction", 0.0)  # or before the averaging
        values.setdefault("kinematic_law", "paper")  # or before the point law
        args = argparse.Namespace(**{**DEFAULTS, **values, "resume": True, "out": args.out})
    args.ranges = _ranges(parser, args.ranges)
    _check_args(parser, args)
    return args


def _out_dir(args) -> Path:
    if args.out:
        return Path(args.out)
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("wmrjax-runs") / stamp


def _initial_gains(parser: argparse.ArgumentParser, path: str | None):
    """Gains.paper(), or those of --init-gains; a bad file is a usage error."""
    from wmrjax import Gains
    from wmrjax.validation import check_gains

    if path is None:
        return Gains.paper()
    try:
        gains = Gains.load(path)
        check_gains(gains)
    except OSError as exc:
        parser.error(f"--init-gains {path}: {exc.strerror}")
    except ValueError as exc:
        parser.error(
            f"--init-gains {exc}" if str(exc).startswith(path) else f"--init-gains {path}: {exc}"
        )
    return gains


def main(argv=None) -> dict:
    parser = build_parser()
    args = parse_args(argv, parser)
    out = _out_dir(args)
    configure_cpu(strict=False)  # every core a device, whole loops as one kernel; before any array
    jax.config.update("jax_enable_x64", not args.float32)
    if args.compile_cache:
        enable_compile_cache()
    from tuning.run import tune  # after the precision is set

    gains0 = _initial_gains(parser, args.init_gains)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"--out {out}: cannot create the directory ({exc.strerror})")
    print(f"output directory: {out.resolve()}", flush=True)
    config = {k: v for k, v in vars(args).items() if k not in ("resume", "config")}
    config["out"] = str(out)
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    versions = {"python": platform.python_version(), "jax": jax.__version__}
    started = time.perf_counter()
    result = tune(args, out, versions, gains0)
    print(f"done in {time.perf_counter() - started:.1f} s; results in {out.resolve()}")
    return result


def exit_status(result: dict) -> int:
    """0, or tuning.run.WORSE_THAN_START when a tuner ended worse than it started."""
    from tuning.run import WORSE_THAN_START

    return WORSE_THAN_START if result["worse_than_start"] else 0


if __name__ == "__main__":
    sys.exit(exit_status(main()))
