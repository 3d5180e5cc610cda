"""One tuning run end to end (`tune`): set up, tune, evaluate, check at dt/4, write outputs."""

import platform
import time

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np
import optax

from tuning.after_run import after_run, controller_model
from tuning.assembly import methods, objective_of
from tuning.cli import AFTER_RUN_FAILED, output_dir
from tuning.comparison import compare_tuners
from tuning.config import TuneConfig
from tuning.datasets import family_sets, scenario_sets, training_batches
from tuning.dt_check import dt_check
from tuning.evaluation import (
    compare,
    costs_of,
    evaluate_theta,
    mean_of_defined,
    user_metrics,
)
from tuning.families import family_reports, family_warnings, format_families
from tuning.gradient import GradMode, grad_mode_line
from tuning.harness import run
from tuning.margins import format_margins, margins
from tuning.objective import batch_loss, reference_settings
from tuning.outputs import write_history, write_json
from tuning.preflight import (
    accepted_failure,
    box_warnings,
    check_precision,
    preflight,
    recorded,
)
from tuning.report import (
    STAR_LEGEND,
    format_baseline,
    format_comparison,
    format_dt_check,
    format_loss,
    format_report,
    format_robust_choice,
    format_scenarios,
    format_worst,
    star_legend,
)
from tuning.robust_choice import Check, check_search, choose
from tuning.selection import select, stem, warning_lines, worse_metrics
from wmrjax import Controller, FeedbackLinearization, Robust, SampleRanges
from wmrjax._infra.devices import replicate
from wmrjax.control.saturation import Saturation
from wmrjax.model.plants import Plant

RUN_FILES = (  # what a run writes into its directory (tuning.cli.output_dir's --overwrite)
    "config.json",
    "result.json",
    "history.csv",
    "gains*.json",
    "gains.yaml",
    "gains_ros2.yaml",
    "checkpoint_*.pkl",
    "checkpoint_*.tmp",
    "optuna_study.db",
    "loss_curves.png",
    "paper_tracking_*.png",
    "metric_changes_*.png",
)


def tune(
    config: TuneConfig,
    controller: Controller,
    params0=None,
    *,
    plant: Plant | None = None,
    saturation: Saturation | None = None,
    resume: bool = False,
    overwrite: bool = False,
    quiet: bool = False,
) -> dict:
    """Tune `controller` from params0 (default: its `default_params()`) as `config` says;
    write config.json and everything else to `config.output.out`; return what
    result.json holds.

    **Arguments:**
    - config: a `TuneConfig`, with its presets applied here (`TuneConfig.checked`);
      a controller setting (adaptation, kinematic_law) left None takes the preset.
    - plant, saturation: your own objects in place of the config's named ones.
    - resume: continue from the checkpoints in config.output.out; overwrite: write into
      a config.output.out that holds files, removing the files a run writes
      (`RUN_FILES`) first.
    - quiet: no line per step.

    Before anything is written or run, a ValueError names the first setting that
    cannot run (`tuning.preflight`; a precision other than config.float32's: set
    jax_enable_x64 before calling), or an output directory that holds files.
    config.json records the objects that ran (`tuning.preflight.recorded`). The
    results (result.json, history.csv, gains.json) are written before the steps after
    them (--export, plots: `tuning.after_run`); a failure of those is a WARNING and
    result["after_run_failures"].
    """
    started = time.perf_counter()
    check_precision(config)
    params0 = controller.default_params() if params0 is None else params0
    preflight(config, controller, params0)
    config = config.checked()
    if config.output.out is None:
        raise ValueError("config.output.out: the output directory, is needed")
    objective = objective_of(config, controller, plant, saturation)
    config = recorded(config, controller, objective.settings.plant, objective.settings.saturation)
    out = output_dir(config.output.out, "tune", RUN_FILES, overwrite=overwrite, resume=resume)
    write_json(out / "config.json", config.to_dict())
    space, data = objective.space, config.data
    box = space.box() if config.bounds else None
    warnings = [f"WARNING: {line}" for line in (box_warnings(space, params0) if box else [])]
    warnings += [f"WARNING: {line}" for line in accepted_failure(config)]
    for warning in warnings:
        print(warning, flush=True)
    theta0 = space.to_vector(params0)
    theta0 = replicate(theta0 if box is None else jnp.clip(theta0, *box))  # compile once
    params0 = space.to_params(theta0)
    heldout_seed = data.seed + 1000 if data.heldout_seed is None else data.heldout_seed
    ranges = SampleRanges(**{k: tuple(v) for k, v in data.ranges.items()})
    names, heldout, pool = scenario_sets(config, ranges, heldout_seed)
    print(
        f"evaluating the initial parameters on {len(names)} held-out scenarios (at dt and "
        f"dt/4) and {data.pool_size} training scenarios (at dt/4)",
        flush=True,
    )
    fine_settings = reference_settings(objective.settings)  # also the dt/4 check's step
    reference = costs_of(params0, heldout, objective, fine_settings)
    train_batch = training_batches(config, pool, params0, objective)

    evaluations = {}  # theta bytes -> evaluation: the harness and the report ask for the same ones

    def heldout_eval(theta):
        key = np.asarray(theta).tobytes()
        if key not in evaluations:
            evaluations[key] = evaluate_theta(theta, heldout, reference, objective)
        return evaluations[key]

    first = train_batch(-1)  # draw 0: the batch of --fixed-batch
    train_loss = jax.jit(lambda th: batch_loss(th, first.scenarios, first.reference, objective)[0])
    train_loss_before = float(train_loss(theta0))
    before = heldout_eval(theta0)
    print(f"before: held-out loss {before['heldout_loss']:.4f}", flush=True)
    fl_before = None  # the paper's baseline, FL with the initial gains: beside the robust law only
    if isinstance(controller, Robust):
        fl = FeedbackLinearization(kinematic_law=config.kinematic_law)
        fl_objective = objective._replace(controller=fl)
        fl_before = user_metrics(costs_of(params0, heldout, fl_objective))
        print(format_baseline(fl_before, names), flush=True)

    grad_mode = None  # the gradient tuner's mode, --grad-mode auto resolved
    if config.method in ("gradient", "both"):
        grad_mode = GradMode.of(config.optimizer.grad_mode).for_size(space.size)
        print(grad_mode_line(config.optimizer.grad_mode, space.size), flush=True)
    histories, finals, bests, archives = {}, {}, {}, {}
    for method, iterations in methods(config, objective, box, pool, ranges):
        theta, history, best, archive = run(
            method,
            theta0,
            space=space,
            iterations=iterations,
            train_batch=train_batch,
            evaluate=heldout_eval,
            eval_every=config.eval_every,
            checkpoint_every=config.output.checkpoint_every,
            out_dir=out,
            resume=resume,
            time_budget=config.time_budget,
            log=(lambda line: None) if quiet else print,
        )
        histories[method.name], finals[method.name], bests[method.name] = history, theta, best
        archives[method.name] = archive

    fine_before = user_metrics(reference)
    families = family_sets(config)  # reported apart, never chosen on (tuning.families)
    if families is not None:
        family_before = user_metrics(costs_of(params0, families.batch, objective, fine_settings))
    results, returned, fine_reports = {}, {}, {}
    for name, final in finals.items():
        final_eval = heldout_eval(final)
        if config.robust == "adversarial":  # its own criterion (tuning.robust_choice)
            print(f"[{name}] --robust adversarial: attacking the candidates", flush=True)
            selection, theta = _robust_choice(config, objective, archives[name], heldout_eval)
            print(format_robust_choice(name, selection), flush=True)
        else:
            selection = select(final_eval["heldout_loss"], before["heldout_loss"], bests[name])
            theta = bests[name].theta if selection["fallback"] else final
            selection["unchanged"] = not selection["fallback"] and np.array_equal(
                np.asarray(theta), np.asarray(theta0)
            )
        if selection["fallback"]:
            final_report = compare(names, before["per_scenario"], final_eval["per_scenario"])
            selection["final_gains"] = space.to_dict(space.to_params(final))
            selection["final_worse_metrics"] = worse_metrics(final_report)
        params = space.to_params(theta)
        after = heldout_eval(theta)
        report = compare(names, before["per_scenario"], after["per_scenario"])
        fine_after = user_metrics(costs_of(params, heldout, objective, fine_settings))
        fine_report = compare(names, fine_before, fine_after)
        check = dt_check(report["average"], fine_report["average"])
        worse = worse_metrics(fine_report)
        results[name] = {
            "final_gains": space.to_dict(params),
            "selection": selection,
            "worse_metrics_dt4": worse,
            "train_loss_before": train_loss_before,
            "train_loss_after": float(train_loss(theta)),
            "heldout_loss_before": before["heldout_loss"],
            "heldout_loss_after": after["heldout_loss"],
            "heldout_loss_change": after["heldout_loss"] / before["heldout_loss"] - 1,
            "report": report,
            "report_dt4": fine_report,
            "dt_check": {"dt": config.dt / 4, **check},
            "rollouts": histories[name][-1]["rollouts"],
            "wall_time_s": histories[name][-1]["elapsed_s"],
            "skipped_updates": histories[name][-1]["skipped"],
        }
        results[name]["families"] = None
        if families is not None:
            family_after = costs_of(params, families.batch, objective, fine_settings)
            reports = family_reports(families, family_before, user_metrics(family_after))
            results[name]["families"] = reports
        returned[name], fine_reports[name] = params, fine_report
        gains = stem(name, finals)
        space.save(params, out / f"{gains}.json")
        if selection["returned"] != "final":  # the tuner's own, for a user who wants them
            space.save(space.to_params(final), out / f"{gains}_final.json")
        print(format_loss(name, results[name]))
        print(format_report(fine_report, f"[{name}] at dt/4 = {config.dt / 4:g} s"))
        print(format_worst(fine_report))
        print(format_scenarios(fine_report))
        print(format_dt_check(name, check))
        if families is not None:
            print(format_families(name, results[name]["families"], config.dt / 4))
        warnings += warning_lines(name, selection, worse)
        if families is not None:
            warnings += family_warnings(name, results[name]["families"])

    margins_before = None  # --margin: after the gains are saved, as the searches take minutes
    if config.margin:
        log = (lambda line: None) if quiet else print
        print("--margin: the robustness margins of the initial gains", flush=True)
        margins_before = margins(config, objective, params0, log)
    for name, params in returned.items():
        results[name]["margin"] = None
        if config.margin:
            print(f"[{name}] --margin: the robustness margins of the returned gains", flush=True)
            results[name]["margin"] = margins(config, objective, params, log)
            print(format_margins(name, margins_before, results[name]["margin"]), flush=True)

    comparison = None
    if len(finals) == 2:
        comparison = compare_tuners(histories)
        print(format_comparison(comparison))

    result = {
        "worse_than_start": any(r["selection"]["fallback"] for r in results.values()),
        "unchanged": any(r["selection"].get("unchanged", False) for r in results.values()),
        "warnings": warnings,
        "after_run_failures": [],
        "controller": repr(controller),
        "controller_model": controller_model(config, heldout),  # what the gains were tuned with
        "initial_gains": space.to_dict(params0),
        "objective": {
            "weights": objective.weights._asdict(),
            "floors": objective.floors._asdict(),
            "cost": objective.settings.cost._asdict(),
        },
        "heldout_scenarios": names,
        "heldout_scenarios_legend": STAR_LEGEND if star_legend(names) else None,
        "fl_initial_gains": (  # None: the baseline belongs to the robust controller
            None if fl_before is None else {m: mean_of_defined(v) for m, v in fl_before.items()}
        ),
        "methods": results,
        "margin_initial_gains": margins_before,  # None without --margin
        "comparison": comparison,
        "wall_time_s": time.perf_counter() - started,
        "grad_mode": None if grad_mode is None else grad_mode.shorthand() or repr(grad_mode),
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "jaxlib": jaxlib.__version__,
            "optax": optax.__version__,
        },
        "x64": bool(jax.config.jax_enable_x64),
        "seed": data.seed,
        "torque_limit": config.torque_limit,
        "rollouts": objective.describe_rollouts(),  # dt, t_final, controller, plant, saturation
        "heldout_seed": heldout_seed,
        "backend": jax.default_backend(),
    }
    write_json(out / "result.json", result)
    write_history(out / "history.csv", histories)
    steps = after_run(
        config, out, controller, objective, heldout, params0, returned, fine_reports, histories
    )
    failures = [f"{what} failed: {exc!r}" for what, exc in steps if exc is not None]
    if failures:
        result["after_run_failures"] = failures
        result["warnings"] += [
            f"WARNING: {failure}; the results are written (result.json, history.csv, "
            f"gains.json), and `python -m tuning.optimize` exits with status {AFTER_RUN_FAILED}"
            for failure in failures
        ]
        write_json(out / "result.json", result)
    for warning in result["warnings"]:
        print(warning)
    return result


def _robust_choice(config: TuneConfig, objective, archive, heldout_eval):
    """(selection, θ) of --robust adversarial: `tuning.robust_choice.choose` with the
    config's knob and check."""
    adversary = config.adversary
    check = Check(
        cost_rate=adversary.cost_rate,
        restarts=adversary.check_restarts,
        steps=adversary.check_steps,
        seed=config.data.seed,
    )
    search = check_search(objective, check)
    return choose(archive, heldout_eval, objective.space, search, check, archive[-1].iteration)
