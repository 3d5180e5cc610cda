"""One tuning run end to end: set up, tune, evaluate, check at dt/4, write outputs."""

import math
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np
import optax

from tuning.adversary import slip_adversary, starting_points
from tuning.cli import AFTER_RUN_FAILED, FALLBACK, output_dir
from tuning.cmaes import cmaes_method
from tuning.config import OBJECT, TuneConfig
from tuning.evaluation import (
    METRICS,
    compare,
    costs_of,
    evaluate_theta,
    heldout_set,
    mean_of_defined,
    paper_run,
    user_metrics,
)
from tuning.gradient import gradient_method
from tuning.harness import Best, run
from tuning.objective import (
    Batch,
    Floors,
    Objective,
    RolloutSettings,
    batch_costs,
    batch_loss,
    reference_settings,
)
from tuning.outputs import (
    plot_losses,
    plot_metric_changes,
    plot_paper_tracking,
    write_history,
    write_json,
)
from tuning.preflight import (
    accepted_failure,
    box_warnings,
    check_precision,
    preflight,
    recorded,
)
from wmrjax import (
    Controller,
    CostConfig,
    FeedbackLinearization,
    Gains,
    Robust,
    SampleRanges,
    Scenario,
    sample_scenarios,
    scenario_at,
    stack_scenarios,
    torque_limited,
)
from wmrjax._infra.devices import replicate
from wmrjax.control.saturation import SATURATIONS, Saturation
from wmrjax.identification.identify import draws_around, load_identified
from wmrjax.io.export import export_all
from wmrjax.model.plants import PLANTS, Plant

DT_CHECK_TOLERANCE = 0.02  # relative change of an average metric at dt/4 that flags an artefact
REACH_TOLERANCE = 0.02  # the comparison also times "within 2 % of the other's best"
WORSE_THAN_START = FALLBACK  # exit status of a run whose tuner ended worse than it started
STAR_LEGEND = "* a named scenario outside the ranges of wmrjax.SampleRanges()"
RUN_FILES = (  # what a run writes into its directory (tuning.cli.output_dir's --overwrite)
    "config.json",
    "result.json",
    "history.csv",
    "gains*.json",
    "gains.yaml",
    "gains_ros2.yaml",
    "checkpoint_*.pkl",
    "checkpoint_*.tmp",
    "loss_curves.png",
    "paper_tracking_*.png",
    "metric_changes_*.png",
)


def objective_of(
    config: TuneConfig, controller: Controller, plant: Plant | None = None, saturation=None
) -> Objective:
    """The `Objective` of a config for `controller`; plant, saturation: objects that
    replace the config's named ones."""
    cost = CostConfig(
        error_start=config.error_start, barrier_width=config.barrier_width, settle=config.settle
    )
    weights = config.weights()
    settings = RolloutSettings(
        dt=config.dt,
        t_final=config.t_final,
        controller=controller,
        plant=plant or _registered("plant", config.plant, PLANTS),
        saturation=saturation or _registered("saturation", config.saturation, SATURATIONS),
    )
    return Objective(cost, settings, weights, Floors(), controller.space())


def _registered(name: str, value: str, registry: dict):
    """registry[value], or a ValueError for a name that config.json recorded as an object."""
    if value.startswith(OBJECT):
        raise ValueError(
            f"config.{name} was {value[len(OBJECT) :]}, an object: pass it again as {name}="
        )
    return registry[value]


def limited(config, scenarios: Scenario) -> Scenario:
    """The scenarios with the run's --torque-limit on the true robot and the model, if any."""
    if config.torque_limit is None:
        return scenarios
    return torque_limited(scenarios, limit=config.torque_limit)


def average_start(iterations: int, fraction: float) -> int | None:
    """The first update whose iterate enters the returned mean: the last `fraction`
    of `iterations` are averaged (at least one); None for fraction 0 (the last iterate)."""
    if fraction == 0:
        return None
    return iterations - max(1, round(fraction * iterations)) + 1


def _methods(config, objective, box, pool: Scenario, ranges: SampleRanges):
    adversary = points0 = None
    if config.robust == "adversarial":
        adversary = slip_adversary(
            pool,
            ranges,
            steps=config.adversary_steps,
            step_size=config.adversary_step_size,
            share=config.adversary_share,
        )
        points0 = starting_points(adversary, pool)
    gradient = gradient_method(
        objective,
        learning_rate=config.learning_rate,
        clip_norm=config.clip_norm,
        box=box,
        decay_steps=config.iterations,
        lr_final=config.lr_final,
        grad_mode=config.grad_mode,
        average_from=average_start(config.iterations, config.average_fraction),
        adversary=adversary,
        points0=points0,
    )
    cmaes = cmaes_method(
        objective,
        sigma0=config.cmaes_sigma,
        popsize=config.cmaes_popsize,
        box=box,
        seed=config.seed,
    )
    iterations = {"gradient": config.iterations, "cmaes": config.cmaes_generations}
    chosen = ["gradient", "cmaes"] if config.method == "both" else [config.method]
    return [(m, iterations[m.name]) for m in (gradient, cmaes) if m.name in chosen]


def _reach(history: list[dict], target: float, tolerance: float) -> dict | None:
    """Rollouts, seconds and iteration at the first held-out evaluation at or below
    target·(1 + tolerance); None if there is none."""
    for row in history:
        if "heldout_loss" in row and row["heldout_loss"] <= target * (1 + tolerance):
            return {
                "rollouts": row["rollouts"],
                "elapsed_s": row["elapsed_s"],
                "iteration": row["iteration"],
            }
    return None


def _reach_both(history: list[dict], target: float) -> dict:
    """`_reach` within REACH_TOLERANCE of target, and at or below it ("reached")."""
    return {
        "within_tolerance": _reach(history, target, REACH_TOLERANCE),
        "reached": _reach(history, target, 0.0),
    }


def compare_tuners(histories: dict[str, list[dict]]) -> dict:
    """Each tuner's best held-out loss, and the wall time (rollouts, iteration) at which
    each tuner first reaches the other's best and its own: within REACH_TOLERANCE, and
    at or below it. histories: the "gradient" and "cmaes" rows of `tuning.harness.run`."""
    best = {name: _best_heldout(h) for name, h in histories.items()}
    return {
        "best_heldout": best,
        "reach_tolerance": REACH_TOLERANCE,
        "gradient_to_reach_cmaes_best": _reach_both(histories["gradient"], best["cmaes"]),
        "cmaes_to_reach_gradient_best": _reach_both(histories["cmaes"], best["gradient"]),
        "own_best_at": {name: _reach_both(h, best[name]) for name, h in histories.items()},
    }


def _format_comparison(comparison: dict) -> str:
    """The comparison of the two tuners as lines of wall times to each best held-out loss."""
    best = comparison["best_heldout"]
    tol = f"{100 * comparison['reach_tolerance']:g} %"

    def times(reach: dict) -> str:
        def at(r):
            return "never" if r is None else f"{r['elapsed_s']:.1f} s (iteration {r['iteration']})"

        return f"within {tol}: {at(reach['within_tolerance'])}; reached: {at(reach['reached'])}"

    lines = [
        f"comparison: best held-out loss gradient {best['gradient']:.4f}, "
        f"cmaes {best['cmaes']:.4f}; wall time to reach"
    ]
    for who, key, whose in (
        ("gradient", "gradient_to_reach_cmaes_best", "cmaes's best"),
        ("cmaes", "own_best_at", "its own best"),
        ("cmaes", "cmaes_to_reach_gradient_best", "gradient's best"),
        ("gradient", "own_best_at", "its own best"),
    ):
        reach = comparison[key][who] if key == "own_best_at" else comparison[key]
        lines.append(f"  {who} to {whose}: {times(reach)}")
    return "\n".join(lines)


def _best_heldout(history: list[dict]) -> float:
    return min(row["heldout_loss"] for row in history if "heldout_loss" in row)


def scenario_sets(
    config, ranges: SampleRanges, heldout_seed: int
) -> tuple[list[str], Scenario, Scenario]:
    """(held-out names, held-out batch, training pool) of a config, torque-limited as it
    says: drawn from `ranges` (the config's), the held-out set after the named scenarios; or, with
    --scenario, drawn around that scenario
    (`wmrjax.identification.identify.draws_around`), the held-out set after it."""
    pool_key, heldout_key = jax.random.PRNGKey(config.seed), jax.random.PRNGKey(heldout_seed)
    if config.scenario is None:
        names, heldout = heldout_set(heldout_seed, config.heldout_size, ranges)
        pool = sample_scenarios(pool_key, config.pool_size, ranges)
    else:
        scenario, spread = load_identified(
            config.scenario, accept_failed=config.accept_failed_identification
        )
        pool = draws_around(scenario, spread, pool_key, config.pool_size, config.scenario_spread)
        names, heldout = ["identified"], stack_scenarios([scenario])
        if config.heldout_size:
            drawn = draws_around(
                scenario, spread, heldout_key, config.heldout_size, config.scenario_spread
            )
            heldout = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), heldout, drawn)
            names += [f"drawn_{i}" for i in range(config.heldout_size)]
    return names, limited(config, heldout), limited(config, pool)


def _training_batches(config, pool: Scenario, params0, objective: Objective):
    """train_batch(iteration) -> `Batch`, a draw without replacement from the fixed
    `pool` of `pool_size` scenarios whose reference costs (at dt/4) are computed once."""
    key = jax.random.PRNGKey(config.seed)
    # params0 closed over (a compile-time constant): passed as an argument, as `costs_of`
    # does, it changes the last bits of the references, and the tuned gains with them
    cost, settings = objective.cost, reference_settings(objective.settings)
    reference = jax.jit(lambda sc: batch_costs(params0, sc, cost, settings))(pool)

    def train_batch(iteration):
        draw = 0 if config.fixed_batch else iteration + 1
        index = jax.random.permutation(jax.random.fold_in(key, draw), config.pool_size)
        index = index[: config.batch_size]
        return Batch(*jax.tree.map(lambda x: x[index], (pool, reference)), index)

    return train_batch


def _format_report(report: dict, label: str) -> str:
    lines = [f"{label}: mean over the held-out scenarios (before -> after, change of the mean)"]
    for m, v in report["average"].items():
        lines.append(
            f"  {m:18s} {v['before']:10.4g} -> {v['after']:10.4g}  {100 * v['change']:+6.1f} %"
        )
    d = report["diverged"]
    lines.append(f"  {'diverged':18s} {d['before']:10d} -> {d['after']:10d}")
    return "\n".join(lines)


def _format_worst(report: dict) -> str:
    """The worst scenario per metric of a `compare` report, one line each, then the
    diverged scenarios by name (a metric covers only a rollout's healthy window)."""
    worst = report["worst"]
    lines = [
        "worst scenario per metric (before -> after, change of the worst; "
        "[where the initial gains were worst: after])"
    ]
    for m in METRICS:
        w = worst[m]
        lines.append(
            f"  {m:18s} worst before {w['before']:.4g} ({w['before_scenario']}) -> after "
            f"{w['after']:.4g} ({w['after_scenario']})  {100 * w['change']:+.1f} %  "
            f"[{w['before_scenario']}: {w['after_on_before_scenario']:.4g}]"
        )
    d = worst["diverged"]
    lines.append(
        f"  {'diverged':18s} before: {', '.join(d['before']) or 'none'} -> "
        f"after: {', '.join(d['after']) or 'none'}"
    )
    return "\n".join(lines + _star_legend(report["per_scenario"]))


def _format_baseline(fl: dict, names: list[str]) -> str:
    """The baseline, FL with the initial gains, on the held-out set, in one line."""
    lost = int(np.sum(fl["diverged"]))
    torque, error = (mean_of_defined(fl[m]) for m in ("rms_torque", "whole_error"))
    return (
        f"baseline: feedback linearization (FL) with the initial gains diverges on {lost} of "
        f"{len(names)} held-out scenarios; over their healthy windows, RMS torque "
        f"{torque:.4g} N·m, ∫‖e‖²dt {error:.4g} m²·s"
    )


def _format_scenarios(report: dict) -> str:
    lines = [
        "per scenario, at dt/4 (before -> after):",
        f"  {'scenario':18s} " + " ".join(f"{m:^22s}" for m in METRICS),
    ]
    for name, row in report["per_scenario"].items():
        cells = " ".join(f"{row[m]['before']:10.4g}->{row[m]['after']:<10.4g}" for m in METRICS)
        lines.append(f"  {name:18s} {cells}{'  DIVERGED' if row['diverged']['after'] else ''}")
    return "\n".join(lines + _star_legend(report["per_scenario"]))


def _star_legend(names) -> list[str]:
    """The line that explains a * after a scenario name, where one has it."""
    return [f"  {STAR_LEGEND}"] if any(name.endswith("*") for name in names) else []


def _relative_change(fine: float, coarse: float) -> float:
    """|fine/coarse - 1|; NaN if either is NaN, 0 when both are 0, inf when only coarse is."""
    if math.isnan(fine) or math.isnan(coarse):
        return math.nan
    if coarse == 0:
        return 0.0 if fine == 0 else math.inf
    return abs(fine / coarse - 1)


def _dt_check(coarse: dict, fine: dict) -> dict:
    """Relative change of each average metric of the tuned gains from dt to dt/4
    (NaN for a metric undefined on every scenario, e.g. when all diverged)."""
    change = {m: _relative_change(fine[m]["after"], coarse[m]["after"]) for m in METRICS}
    defined = {m: c for m, c in change.items() if not math.isnan(c)}
    worst = max(defined, key=defined.get) if defined else None
    return {
        "relative_change": change,
        "worst": worst,
        "artefact": bool(worst is not None and change[worst] > DT_CHECK_TOLERANCE),
    }


def _baseline(config, objective: Objective, gains: Gains, heldout) -> dict:
    """FL's held-out metrics with the robust controller's initial gains."""
    fl = FeedbackLinearization(kinematic_law=config.kinematic_law)
    settings = objective.settings._replace(controller=fl)
    return user_metrics(costs_of(gains, heldout, objective, settings))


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
    write config.json and everything else to `config.out`; return what result.json holds.

    **Arguments:**
    - config: a `TuneConfig`, with its presets applied here (`TuneConfig.checked`);
      a controller setting (adaptation, kinematic_law) left None takes the preset.
    - plant, saturation: your own objects in place of the config's named ones.
    - resume: continue from the checkpoints in config.out; overwrite: write into a
      config.out that holds files, removing the files a run writes (`RUN_FILES`) first.
    - quiet: no line per step.

    Before anything is written or run, a ValueError names the first setting that
    cannot run (`tuning.preflight`; a precision other than config.float32's: set
    jax_enable_x64 before calling), or a config.out that holds files. config.json
    records the objects that ran (`tuning.preflight.recorded`). The results
    (result.json, history.csv, gains.json) are written before the steps after them
    (--export, plots); a failure of those is a WARNING and result["after_run_failures"].
    """
    started = time.perf_counter()
    check_precision(config)
    params0 = controller.default_params() if params0 is None else params0
    preflight(config, controller, params0)
    config = config.checked()
    if config.out is None:
        raise ValueError("config.out: the output directory, is needed")
    objective = objective_of(config, controller, plant, saturation)
    config = recorded(config, controller, objective.settings.plant, objective.settings.saturation)
    out = output_dir(config.out, "tune", RUN_FILES, overwrite=overwrite, resume=resume)
    write_json(out / "config.json", config.to_dict())
    space = objective.space
    box = space.box() if config.bounds else None
    warnings = [f"WARNING: {line}" for line in (box_warnings(space, params0) if box else [])]
    warnings += [f"WARNING: {line}" for line in accepted_failure(config)]
    for warning in warnings:
        print(warning, flush=True)
    theta0 = space.to_vector(params0)
    theta0 = replicate(theta0 if box is None else jnp.clip(theta0, *box))  # compile once
    params0 = space.to_params(theta0)
    heldout_seed = config.seed + 1000 if config.heldout_seed is None else config.heldout_seed
    ranges = SampleRanges(**{k: tuple(v) for k, v in config.ranges.items()})
    names, heldout, pool = scenario_sets(config, ranges, heldout_seed)
    print(
        f"evaluating the initial parameters on {len(names)} held-out scenarios (at dt and "
        f"dt/4) and {config.pool_size} training scenarios (at dt/4)",
        flush=True,
    )
    fine_settings = reference_settings(objective.settings)  # also the dt/4 check's step
    reference = costs_of(params0, heldout, objective, fine_settings)
    train_batch = _training_batches(config, pool, params0, objective)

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
    fl_before = None  # the paper's baseline: only beside the paper's robust law
    if isinstance(controller, Robust):
        fl_before = _baseline(config, objective, params0, heldout)
        print(_format_baseline(fl_before, names), flush=True)

    histories, finals, bests = {}, {}, {}
    for method, iterations in _methods(config, objective, box, pool, ranges):
        theta, history, best = run(
            method,
            theta0,
            space=space,
            iterations=iterations,
            train_batch=train_batch,
            evaluate=heldout_eval,
            eval_every=config.eval_every,
            checkpoint_every=config.checkpoint_every,
            out_dir=out,
            resume=resume,
            log=_silent if quiet else print,
        )
        histories[method.name], finals[method.name], bests[method.name] = history, theta, best

    fine_before = user_metrics(reference)
    results, returned, fine_reports = {}, {}, {}
    for name, final in finals.items():
        final_eval = heldout_eval(final)
        selection = select(final_eval["heldout_loss"], before["heldout_loss"], bests[name])
        theta = bests[name].theta if selection["fallback"] else final
        if selection["fallback"]:
            final_report = compare(names, before["per_scenario"], final_eval["per_scenario"])
            selection["final_gains"] = space.to_dict(space.to_params(final))
            selection["final_worse_metrics"] = worse_metrics(final_report)
        params = space.to_params(theta)
        after = heldout_eval(theta)
        report = compare(names, before["per_scenario"], after["per_scenario"])
        fine_after = user_metrics(costs_of(params, heldout, objective, fine_settings))
        fine_report = compare(names, fine_before, fine_after)
        check = _dt_check(report["average"], fine_report["average"])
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
        returned[name], fine_reports[name] = params, fine_report
        stem = _stem(name, finals)
        space.save(params, out / f"{stem}.json")
        if selection["fallback"]:  # the tuner's own final gains, for a user who wants them
            space.save(space.to_params(final), out / f"{stem}_final.json")
        print(
            f"[{name}] held-out loss {before['heldout_loss']:.4f} -> {after['heldout_loss']:.4f} "
            f"({100 * results[name]['heldout_loss_change']:+.1f} %)"
        )
        print(_format_report(fine_report, f"[{name}] at dt/4 = {config.dt / 4:g} s"))
        print(_format_worst(fine_report))
        print(_format_scenarios(fine_report))
        worst = check["worst"]
        verdict = "WARNING: an integration artefact" if check["artefact"] else "ok"
        moved = f"{100 * check['relative_change'][worst]:.2f} % ({worst})" if worst else "n/a"
        print(f"[{name}] dt/4 check: the averages move by at most {moved}: {verdict}")
        warnings += _warnings(name, selection, worse)

    comparison = None
    if len(finals) == 2:
        comparison = compare_tuners(histories)
        print(_format_comparison(comparison))

    result = {
        "worse_than_start": any(r["selection"]["fallback"] for r in results.values()),
        "warnings": warnings,
        "after_run_failures": [],
        "controller": repr(controller),
        "initial_gains": space.to_dict(params0),
        "objective": {
            "weights": objective.weights._asdict(),
            "floors": objective.floors._asdict(),
            "cost": objective.cost._asdict(),
        },
        "heldout_scenarios": names,
        "heldout_scenarios_legend": STAR_LEGEND if _star_legend(names) else None,
        "fl_initial_gains": (  # None: the baseline belongs to the robust controller
            None if fl_before is None else {m: mean_of_defined(v) for m, v in fl_before.items()}
        ),
        "methods": results,
        "comparison": comparison,
        "wall_time_s": time.perf_counter() - started,
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "jaxlib": jaxlib.__version__,
            "optax": optax.__version__,
        },
        "x64": bool(jax.config.jax_enable_x64),
        "seed": config.seed,
        "torque_limit": config.torque_limit,
        "rollouts": objective.settings.describe(),  # dt, t_final, controller, plant, saturation
        "heldout_seed": heldout_seed,
        "backend": jax.default_backend(),
    }
    write_json(out / "result.json", result)
    write_history(out / "history.csv", histories)
    steps = _after_run(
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


def _silent(line: str) -> None:
    del line


def _stem(name: str, finals: dict) -> str:
    """The file stem of a method's gains: gains for the primary method, else gains_<name>."""
    return "gains" if name == _primary(finals) else f"gains_{name}"


def _after_run(
    config, out: Path, controller, objective, heldout, params0, returned, reports, histories
):
    """The steps after the results are written, each tried even if another failed: the
    export of the primary method's gains and the plots; [(what, exception or None)]."""
    steps = []

    def attempt(what: str, step) -> None:
        try:
            step()
            steps.append((what, None))
        except Exception as exc:  # the results are written: report the step, lose nothing
            steps.append((what, exc))

    space, primary = objective.space, _primary(returned)
    if config.export:
        header = f"tuned by wmrjax ({primary}) on {time.strftime('%Y-%m-%d')}; {config.out}"
        units = None if isinstance(controller, Robust) else {}  # Gains' units: robust only
        attempt(
            f"--export {config.export}",
            lambda: export_all(
                space.to_dict(returned[primary]),
                out,
                config.export,
                node=config.ros_node,
                header=header,
                comments=units,
            ),
        )
    if config.plots:
        attempt(
            "the plots",
            lambda: _plots(config, out, objective, heldout, params0, returned, reports, histories),
        )
    return steps


def _plots(config, out: Path, objective, heldout, params0, returned, reports, histories) -> None:
    """The loss curves; the paper scenario tracked before and after, and the metric
    changes, per method."""
    plot_losses(out / "loss_curves.png", histories)
    paper = scenario_at(heldout, 0)  # the paper's, or --scenario's
    title = "paper scenario (Section 4)" if config.scenario is None else config.scenario
    before = paper_run(params0, paper, objective.settings)
    for name, params in returned.items():
        after = paper_run(params, paper, objective.settings)
        plot_paper_tracking(out / f"paper_tracking_{name}.png", before, after, title)
        plot_metric_changes(out / f"metric_changes_{name}.png", reports[name], METRICS)


def select(final_loss: float, initial_loss: float, best: Best) -> dict:
    """Which gains a method returns, as result.json's "selection" records it.

    Its final iterate, unless that is worse than the initial gains on the held-out
    loss (or not finite): then the `Best` evaluated iterate, the one with the lowest
    held-out loss (iteration 0 is the initial gains), a fallback. Where the fallback
    chose, the held-out set served as a validation set.
    """
    fallback = not final_loss <= initial_loss
    if not fallback:
        returned, iteration, loss = "final", None, final_loss
    else:
        returned = "initial gains" if best.iteration == 0 else "best evaluated iterate"
        iteration, loss = best.iteration, best.heldout_loss
    return {
        "returned": returned,
        "iteration": iteration,
        "fallback": fallback,
        "initial_heldout_loss": initial_loss,
        "final_heldout_loss": final_loss,
        "returned_heldout_loss": loss,
    }


def worse_metrics(report: dict) -> dict[str, float]:
    """The metrics whose held-out mean rose (relative change), and "diverged" (the
    number more) if more scenarios diverged, from a `compare` report."""
    worse = {m: v["change"] for m, v in report["average"].items() if v["change"] > 0}
    more = report["diverged"]["after"] - report["diverged"]["before"]
    return {**worse, "diverged": more} if more > 0 else worse


def _named(worse: dict[str, float]) -> str:
    return ", ".join(
        f"{m} (+{v} scenarios)" if m == "diverged" else f"{m} ({100 * v:+.1f} %)"
        for m, v in worse.items()
    )


def _warnings(name: str, selection: dict, worse: dict[str, float]) -> list[str]:
    """The lines that tell a user the returned gains are a fallback, or worse somewhere."""
    lines = []
    if selection["fallback"]:
        final_worse = selection["final_worse_metrics"]
        lines.append(
            f"[{name}] WARNING: the tuner ended worse than it started: held-out loss "
            f"{selection['final_heldout_loss']:.4f} against {selection['initial_heldout_loss']:.4f}"
            + (f", worse at dt on {_named(final_worse)}" if final_worse else "")
            + f"; returned instead: the {selection['returned']} (iteration "
            f"{selection['iteration']}, held-out loss {selection['returned_heldout_loss']:.4f}); "
            f"`python -m tuning.optimize` exits with status {WORSE_THAN_START}"
        )
    if worse:
        lines.append(f"[{name}] WARNING: the returned gains are worse at dt/4 on: {_named(worse)}")
    return lines


def _primary(finals: dict) -> str:
    """The method whose gains go to gains.json: the gradient tuner when it ran."""
    return "gradient" if "gradient" in finals else next(iter(finals))
