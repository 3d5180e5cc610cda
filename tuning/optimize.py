"""Auto-tune a controller's parameters over a distribution of slip scenarios.

    python -m tuning.optimize                    # the default run (README: measured times)
    python -m tuning.optimize --no-compile-cache # the same, compiling everything afresh
    python -m tuning.optimize --config run.json  # settings from a file; flags override it
    python -m tuning.optimize --controller my_law.py:MyLaw   # your own controller
    python -m tuning.optimize --scenario identified.json --export ros2   # your robot's log
    python -m tuning.optimize --help             # every option and its default

By default tunes the robust controller's Λ, K, H, Ψ, ς, κ (the logs of the eight
entries) over 20 s rollouts of scenarios drawn by `wmrjax.sample_scenarios`;
--controller tunes any `wmrjax.Controller` on its own parameter space. Each
scenario is scored by what users measure (`wmrjax.Costs`): ∫‖e‖²dt in the
transient (before --error-start) and under slip (after it), max ‖e‖ after
--settle, RMS and peak torque, each divided by its value for the initial gains
on the same scenario, plus a divergence term; the batch objective mixes the mean
score with the mean of the worst scenarios and adds a penalty on each metric
whose batch mean is not at least 1 % better than the initial gains'
(tuning.objective). Reports every metric before and after on held-out scenarios
(named ones, several outside the training ranges, and drawn ones), at dt and
dt/4. Everything is written to --out. The options are the fields of
`tuning.config.TuneConfig`, which `tuning.run.tune` takes in a script.
"""

import argparse
import copy
import dataclasses
import json
import sys
from pathlib import Path

import jax

from tuning import config as settings
from tuning.cli import (
    AFTER_RUN_FAILED,
    DONE,
    EXIT_HELP,
    FALLBACK,
    OutputDirError,
    add_quiet_flag,
    output_dir,
    params_from_flag,
)
from tuning.config import LIMIT_DEPENDENT, TuneConfig, flag
from wmrjax._infra.compile_cache import add_compile_cache_flag, enable_compile_cache
from wmrjax._infra.devices import configure_cpu
from wmrjax.model.scenario import SampleRanges

EPILOG = (
    """\
files written to --out:
  config.json              every setting of the run: a valid --config file, read by --resume
  result.json              every held-out metric before and after, per scenario and on average,
                           at dt and at dt/4 (the dt/4 check), the objective, gains, wall times,
                           the controller model tuned with ("controller_model")
  history.csv              one row per iteration: loss, gradient norm, the parameters (named
                           by path, e.g. lam1), held-out loss
  gains.json               the tuned parameters, by field (wmrjax.Gains.load reads the
                           robust controller's; ParamSpace.load any controller's);
                           gains_cmaes.json as well with --method both; where the
                           returned gains are not the final ones (below),
                           gains_final.json: the tuner's own final ones
  gains.yaml, gains_ros2.yaml   with --export yaml,ros2: the returned gains as YAML and as a
                           ROS 2 parameter file, units in comments (wmrjax.io.export), the
                           controller model tuned with in the header; written after
                           result.json and history.csv, as the plots are
  checkpoint_<method>.pkl  the optimiser state, every --checkpoint-every iterations
  optuna_study.db          with --method optuna: its Optuna study, in SQLite (study "wmrjax":
                           optuna.load_study, optuna-dashboard), which --resume continues
  loss_curves.png, paper_tracking_<method>.png, metric_changes_<method>.png   unless --no-plots

the gains returned (gains.json; "final_gains" in result.json): each tuner's final
gains (the gradient tuner's: the mean of its iterates, --average-fraction); if those are
worse than the initial gains on the held-out loss, instead the gains with the lowest
held-out loss among those evaluated every --eval-every steps (the initial gains among
them), with a WARNING and result.json's "selection" saying which. --robust adversarial
chooses by its own criterion instead (--adversary-cost-rate). A WARNING also names
every held-out mean (at dt/4) that the returned gains make worse.

"""
    + EXIT_HELP
    + """
  When both 3 and 5 apply, the status is 5.

config file (--config FILE): a JSON object with any of the keys of config.json (the
fields of tuning.config.TuneConfig: the options' names with "_" for "-", e.g. "t_final",
"batch_size"; --lr is "learning_rate", and a --no-X switch is the field X set to false,
e.g. "plots": false for --no-plots; "version" is the format's, 2), plus
"ranges": the scenario distribution, any fields of wmrjax.SampleRanges as [low, high]
(the others keep their defaults), e.g.
  {"iterations": 60, "ranges": {"long_amp": [0.5, 2.5], "t_on": [1.0, 8.0]}}
Options given on the command line override the file; its "out", if any, is ignored
(the output directory comes from --out only).
"""
)


def _help(name: str, field: dataclasses.Field) -> str:
    """The help of the option of setting `name` (its flat name): its text and how its
    default is stated."""
    text, default = field.metadata["help"], field.metadata["default_text"]
    if settings.base_type(field) is bool:
        return text
    if name in LIMIT_DEPENDENT:
        free, limited = LIMIT_DEPENDENT[name]
        default = f"{limited} with --torque-limit, else {free}"
    return f"{text} (default: {default or '%(default)s'})"


def build_parser() -> argparse.ArgumentParser:
    """The command line: one option per setting of `TuneConfig` (`tuning.config.FIELDS`,
    each under its flat name), then --config, --resume."""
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
    for name, field in settings.FIELDS.items():
        if not field.metadata["cli"]:
            continue
        kind = settings.base_type(field)
        if kind is bool:
            action = "store_false" if field.default else "store_true"
            p.add_argument(flag(name), dest=name, action=action, help=_help(name, field))
            continue
        choices = field.metadata["choices"]
        p.add_argument(
            flag(name),
            dest=name,
            type=kind,
            default=field.default,
            choices=list(choices) if choices else None,
            metavar=field.metadata["metavar"],
            help=_help(name, field),
        )
    add_compile_cache_flag(p)
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint, with its config.json (no "
        "other settings: a flag that sets one is refused)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a --out that holds files: first remove the files a tuning run "
        "writes there (nothing else); without it such a --out is refused",
    )
    add_quiet_flag(p)
    return p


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


def _read_config(
    parser: argparse.ArgumentParser, path: str, option: str = "--config", saved: bool = False
) -> dict:
    """The settings of a config file, checked against `TuneConfig` (names, types, choices).

    option: the flag that named the file, for the error messages; saved: a run's own
    config.json (`tuning.config.from_dict`).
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
    values, problems = settings.from_dict(values, saved=saved)
    if problems:
        parser.error(f"{where}: {problems[0]}")
    return values


def parse_args(argv=None, parser: argparse.ArgumentParser | None = None) -> TuneConfig:
    """Defaults < --config file < command line; or, with --resume, the run's config.json;
    with the presets applied (`TuneConfig.checked`).

    Every problem ends in `parser.error`: one "error:" line and exit status 2.
    """
    return read_config(argv, parser).checked()


def read_config(argv=None, parser: argparse.ArgumentParser | None = None) -> TuneConfig:
    """`parse_args` before the presets: a setting not given is None where a preset
    fills it (so a controller setting given can be told from one filled in)."""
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
        given = _settings_given(parser, argv)
        if given:
            parser.error(
                f"--resume continues the run in {args.out} with the settings of its "
                f"config.json, and takes no others: drop {', '.join(given)} (or start a new "
                "run with them)"
            )
        saved = Path(args.out) / "config.json"
        if not saved.is_file():
            parser.error(f"--resume: {args.out} holds no run to continue (no config.json)")
        values = _read_config(parser, str(saved), "--resume", saved=True)
        config = TuneConfig.of(**{**values, "out": args.out})
    else:
        config = TuneConfig.of(
            **{name: getattr(args, name) for name in settings.FIELDS if hasattr(args, name)}
        )
    config = config.replace(ranges=_ranges(parser, config.data.ranges))
    try:
        config.checked()
    except ValueError as exc:
        parser.error(str(exc))
    return config


def _settings_given(parser: argparse.ArgumentParser, argv) -> list[str]:
    """The flags of argv that set a setting (--config, or the flag of any setting of
    `tuning.config.FIELDS` but --out), whatever their values: what a --resume would
    ignore. --no-compile-cache, --quiet and --overwrite change no result: not these."""
    names = [n for n, field in settings.FIELDS.items() if field.metadata["cli"] and n != "out"]
    probe, unset = copy.deepcopy(parser), object()
    probe.set_defaults(config=unset, **dict.fromkeys(names, unset))
    args = probe.parse_args(argv)
    return [
        f"--config {args.config}" if name == "config" else flag(name)
        for name in ("config", *names)
        if getattr(args, name, unset) is not unset
    ]


def _controller(parser: argparse.ArgumentParser, config: TuneConfig):
    """The controller of --controller and its options; a bad one is a usage error."""
    from tuning.preflight import controller_of

    try:
        return controller_of(config)
    except (ValueError, ImportError, TypeError) as exc:
        parser.error(f"--controller {config.controller}: {exc}")


def main(argv=None, controller=None) -> dict:
    """Run the tuner with the command line argv (default: sys.argv); returns result.json's dict.

    controller: a `wmrjax.Controller` object to tune instead of --controller's (for a
    script that defines its own; config.json then records its name, or its repr if it
    has none, and --resume needs the same object again). Every setting is checked
    before the first rollout: a problem is a usage error, with nothing written.
    """
    parser = build_parser()
    config = read_config(argv, parser)
    args = parser.parse_known_args(argv)[0]
    if controller is None and ".py:" in config.controller:  # found again from any directory
        where, _, name = config.controller.rpartition(":")
        config = config.replace(controller=f"{Path(where).resolve()}:{name}")
    out = Path(config.output.out) if config.output.out else None
    configure_cpu(strict=False)  # every core a device, whole loops as one kernel; before any array
    jax.config.update("jax_enable_x64", not config.float32)
    if config.compile_cache:
        enable_compile_cache()
    from tuning.preflight import preflight
    from tuning.run import RUN_FILES, tune  # after the precision is set

    controller = controller or _controller(parser, config.checked())  # with the presets
    params0 = params_from_flag(parser, controller, config.init_gains, "--init-gains")
    try:
        preflight(config, controller, params0)
        out = output_dir(out, "tune", RUN_FILES, overwrite=args.overwrite, resume=args.resume)
    except (ValueError, OutputDirError) as exc:
        parser.error(str(exc))
    config = config.replace(out=str(out))
    print(f"output directory: {out.resolve()}", flush=True)
    result = tune(
        config, controller, params0, resume=args.resume, overwrite=args.overwrite, quiet=args.quiet
    )
    print(f"done in {result['wall_time_s']:.1f} s; results in {out.resolve()}")
    return result


def exit_status(result: dict) -> int:
    """The exit status of a run (tuning.cli): AFTER_RUN_FAILED when an export or plot
    failed, else FALLBACK when a tuner ended worse than it started or returned the
    initial gains unchanged, else DONE."""
    if result.get("after_run_failures"):
        return AFTER_RUN_FAILED
    return FALLBACK if result["worse_than_start"] or result.get("unchanged") else DONE


if __name__ == "__main__":
    sys.exit(exit_status(main()))
