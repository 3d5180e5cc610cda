"""The race between tuners: gradients, CMA-ES and Bayesian optimisation (Optuna's TPE and GP
samplers) on the paper's 8 gains and on a controller with 32 parameters.

    python -m experiments.tuners --out DIR            # 5 seeds, both problems (about an hour)
    python -m experiments.tuners --quick --out DIR    # tiny, one seed (CI)

Each problem is tuned by `tuning.run.tune` with the default objective, pool, batches and
held-out set of each seed (0, 1, ...), once per method. The gradient tuner runs its
iterations first (in reverse mode, --grad-mode rev: the faster mode for both problems,
docs/performance.md); every other method then runs for --budget-factor × the gradient's
tuning time (--time-budget); with --quick, 3 iterations. The problems: "paper", the
robust controller's 8 gains; "scheduled", the same law with Λ, K, H, Ψ scheduled on time
at five knots (docs/examples/scheduled_gains.py, 32 parameters). Read off the histories
(`experiments.race`): the held-out loss against tuning time and rollouts (tuners.png,
each method's median over seeds and their range), the time and rollouts each method
needs to reach each method's median best, and the gradient's speed-up on each method's
own best. The gains each run returns (its "never worse without a word" rule applied)
then meet one test set that no run looked at (--test-size fresh draws of the tuner's
distribution, seed --test-seed, at dt/4). Writes tuners.json, tuners.png and each run's
directory (<problem>/<method>/seed<k>, its printed report beside it in seed<k>.log) to
--out.
"""

import contextlib
import time
from pathlib import Path

from experiments import race
from experiments.common import after_run, checked_out, make_parser, start_jax
from tuning.cli import add_out_flags
from wmrjax._infra.compile_cache import add_compile_cache_flag

SCHEDULED = Path(__file__).resolve().parents[1] / "docs" / "examples" / "scheduled_gains.py"
PROBLEMS = {"paper": "robust", "scheduled": f"{SCHEDULED}:ScheduledRobust"}
METHODS = ("gradient", "cmaes", "tpe", "gp")  # gradient first: its time sets the others' budget
QUICK = dict(  # tiny runs: the pipeline end to end, not a measurement
    t_final=2.0,
    error_start=1.0,
    batch_size=2,
    pool_size=4,
    heldout_size=2,
    iterations=4,
    family_size=0,
)
UNBOUNDED = 100_000  # iterations of a method that the time budget stops
QUICK_ITERATIONS = 3  # with --quick: those of every method but the gradient's


def build_parser():
    """The command line of `python -m experiments.tuners`."""
    parser = make_parser("python -m experiments.tuners", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add("--quick", action="store_true", help="tiny runs and one seed, for CI")
    add("--seeds", type=int, default=5, help="seeds 0, 1, ... (with --quick: 1)")
    add("--problems", default="paper,scheduled", help=f"comma-separated, of {list(PROBLEMS)}")
    add(
        "--methods",
        default=",".join(METHODS),
        help="comma-separated, of gradient (always run, first), cmaes, tpe, gp; gp needs "
        "PyTorch (pip install -e '.[optuna-gp]') and is left out, with a WARNING, without it",
    )
    add("--budget-factor", type=float, default=3.0, help="the others' time, × the gradient's")
    add("--test-size", type=int, default=128, help="fresh test scenarios (with --quick: 4)")
    add("--test-seed", type=int, default=77, help="their seed (the runs' are 0-4, 1000-1004)")
    add_out_flags(parser, "./wmrjax-runs/tuners-<time>")
    add_compile_cache_flag(parser)
    return parser


def method_settings(method: str, iterations: int = UNBOUNDED) -> dict:
    """The flat settings (`tuning.config`) of one method of the race, budget aside;
    iterations: of CMA-ES and Optuna."""
    if method == "gradient":
        return {"method": "gradient", "grad_mode": "rev"}
    if method == "cmaes":
        return {"method": "cmaes", "cmaes_generations": iterations}
    return {"method": "optuna", "optuna_sampler": method, "optuna_steps": iterations}


def main(argv=None) -> dict:
    """Run the race; returns what tuners.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    problems, methods = args.problems.split(","), args.methods.split(",")
    if not set(problems) <= set(PROBLEMS) or not problems:
        parser.error(f"--problems takes a comma-separated list of {list(PROBLEMS)}")
    if not set(methods) <= set(METHODS):
        parser.error(f"--methods takes a comma-separated list of {list(METHODS)}")
    if args.seeds < 1 or args.test_size < 1 or not args.budget_factor > 0:
        parser.error("--seeds and --test-size must be >= 1, --budget-factor > 0")
    from tuning.bayesian import missing

    skipped = {m: missing(m) for m in methods if m in ("tpe", "gp") and missing(m)}
    for method, why in skipped.items():
        print(f"WARNING: {method} left out of the race: {why}")
    methods = ["gradient", *(m for m in methods if m != "gradient" and m not in skipped)]
    out = checked_out(parser, args, "tuners", ["tuners.json", "tuners.png"])
    start_jax(args.compile_cache)
    import jax

    from tuning.outputs import write_json
    from wmrjax import sample_scenarios

    seeds = range(1 if args.quick else args.seeds)
    test_size = 4 if args.quick else args.test_size
    test = sample_scenarios(jax.random.PRNGKey(args.test_seed), test_size)
    started = time.perf_counter()
    runs, summaries = {}, []
    for problem in problems:
        runs[problem] = {m: [] for m in methods}
        for seed in seeds:
            budget = None
            for method in methods:
                where = out / problem / method / f"seed{seed}"
                config, result = _tune(args, problem, method, seed, budget, where)
                run = race.read_run(where / "history.csv")
                budget = budget or args.budget_factor * run["total_s"]
                runs[problem][method].append(run)
                report = _test_report(config, where / "gains.json", test)
                summaries.append(_summary(problem, method, seed, run, result, report))
                print(_line(summaries[-1]), flush=True)
    report = {
        "settings": vars(args),
        "methods": methods,
        "skipped": skipped,
        "problems": {
            problem: analysis(by_method, summaries, problem) for problem, by_method in runs.items()
        },
        "runs": summaries,
        "wall_time_s": time.perf_counter() - started,
    }
    write_json(out / "tuners.json", report)
    for problem in problems:
        print(format_table(problem, report["problems"][problem], methods))
    print(f"outputs: {out}")
    after_run("tuners.png", race.plot, out / "tuners.png", runs)
    return report


def analysis(runs: dict[str, list[dict]], summaries: list[dict], problem: str) -> dict:
    """What the race says of one problem (runs: method -> a run per seed): the levels
    table, the gradient's speed-up on each method's best, and on how many seeds each
    method reaches the loss the gradient tuner returned."""
    returned = [
        s["returned_heldout"]
        for s in summaries
        if s["problem"] == problem and s["method"] == "gradient"
    ]
    return {
        "levels": race.levels_table(runs),
        "gradient_speedup": race.gradient_speedups(runs),
        "seeds_reaching_gradient_returned": race.seeds_reaching(runs, returned),
    }


def _tune(args, problem: str, method: str, seed: int, budget: float | None, where: Path):
    """(config, result) of one run of `tuning.run.tune`: the problem's controller, the
    method, the seed."""
    from tuning.config import TuneConfig
    from tuning.preflight import controller_of
    from tuning.run import tune

    settings = {
        **(QUICK if args.quick else {}),
        **method_settings(method, QUICK_ITERATIONS if args.quick else UNBOUNDED),
        "controller": PROBLEMS[problem],
        "seed": seed,
        "time_budget": budget,
        "plots": False,
        "out": str(where),
    }
    config = TuneConfig.of(**settings)
    where.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{where}.log", "w") as log, contextlib.redirect_stdout(log):
        result = tune(config, controller_of(config), overwrite=args.overwrite, quiet=True)
    return config, result


def _summary(problem, method, seed, run, result, test: dict) -> dict:
    """What tuners.json keeps of a run: its losses, time, rollouts, its selection and
    warnings, and the test set's report on the gains it returned."""
    (name,) = result["methods"]
    own = result["methods"][name]
    return {
        "problem": problem,
        "method": method,
        "seed": seed,
        "best_heldout": float(run["loss"].min()),
        "final_heldout": float(run["loss"][-1]),
        "returned_heldout": own["heldout_loss_after"] / own["heldout_loss_before"],
        "tuning_s": run["total_s"],
        "rollouts": run["total_rollouts"],
        "returned": own["selection"]["returned"],
        "warnings": result["warnings"],
        "test": test,
    }


def _test_report(config, gains: Path, test) -> dict:
    """The returned gains (the file `gains`) against the initial ones on the test
    scenarios, at the run's dt/4: `tuning.evaluation.compare`'s means, worst cases and
    divergences."""
    from tuning.assembly import objective_of
    from tuning.evaluation import compare, costs_of, user_metrics
    from tuning.objective import reference_settings
    from tuning.preflight import controller_of

    controller = controller_of(config)
    objective = objective_of(config.checked(), controller)
    fine = reference_settings(objective.settings)
    before = user_metrics(costs_of(controller.default_params(), test, objective, fine))
    after = user_metrics(costs_of(objective.space.load(gains), test, objective, fine))
    report = compare([f"test_{i}" for i in range(len(before["rms_torque"]))], before, after)
    del report["per_scenario"]
    return report


def _line(summary: dict) -> str:
    test = summary["test"]["average"]
    changes = " ".join(
        f"{m} {100 * test[m]['change']:+.1f}%" for m in ("tracking_error", "peak_torque")
    )
    return (
        f"[{summary['problem']} {summary['method']} seed {summary['seed']}] best held-out "
        f"{summary['best_heldout']:.4f} of the initial, returned {summary['returned_heldout']:.4f} "
        f"({summary['returned']}), {summary['tuning_s']:.1f} s, {summary['rollouts']} rollouts; "
        f"test: {changes}, {len(summary['warnings'])} warnings"
    )


def format_table(problem: str, result: dict, methods: list[str]) -> str:
    """The levels table of one problem: each method's median best, and the median time
    (s) each method needs to reach it; then the gradient's speed-up on each one's best."""
    width = max(len(m) for m in methods) + 2
    head = "".join(f"{m:>{width + 6}}" for m in methods)
    lines = [
        f"{problem}: median time (s) to reach each method's median best",
        f"{'level of':>14}{'loss':>8}{head}",
    ]
    for level_of, row in result["levels"].items():
        cells = "".join(f"{_seconds(row['seconds'][m]):>{width + 6}}" for m in methods)
        lines.append(f"{level_of:>14}{row['level']:>8.4f}{cells}")
    for name, speedup in result["gradient_speedup"].items():
        seeds = " ".join(f"{r:.1f}" for r in speedup["per_seed"])
        reached = result["seeds_reaching_gradient_returned"][name]
        lines.append(
            f"  {name}'s best: {name} needs {speedup['median']:.1f}x the gradient's time to reach "
            f"it (median; per seed {seeds}; inf: the gradient has it from the start, 0: never); "
            f"{name} reaches the loss the gradient returns on {reached} of "
            f"{len(speedup['per_seed'])} seeds"
        )
    return "\n".join(lines)


def _seconds(value: float) -> str:
    return "not reached" if value == float("inf") else f"{value:.1f}"


if __name__ == "__main__":
    main()
