"""Falsification: the slips that break a fixed controller, searched three ways.

    python -m experiments.worst_case [--controller SPEC] [--gains F] [--space NAME]
                                     [--budget N] [--quick] [--out DIR] [--quiet]

For each seed, projected gradient ascent (restarts vmapped), uniform random
search and CMA-ES each spend `--budget` rollouts on the same attack of a fixed
controller (--controller: a registered name, FILE.py:CLASS or MODULE:CLASS) with
its parameters (--gains, read with its space; default its default_params()):
`--objective` (ISE from --error-start, max ‖e‖ after --settle, or peak torque)
over the same box (`--space`, `wmrjax.registry.SPACES`). A
value-and-gradient is counted as the rollouts it costs in wall time, measured at
the start of the run (the "cost_ratio" of worst_case.json; null when --methods
has no gradient). Reported per method, over the seeds: the worst
value found, the rollouts spent when a value first reached --threshold × the
nominal (the space's template, e.g. the paper's slips) and when a divergence was
first found, mean and median (a seed that never reached it counts as +inf in
the median and is left out of the mean, which says over how many), and the
fraction of the rollouts that reached it (of random search: an estimate of the
probability p that a uniform draw does, so that it needs 1/p draws on average). Writes
worst_case.json, worst_theta.json (the worst scenario's free leaves) and
worst_case.png (its slips beside the nominal ones, and the trajectory under
it) to --out.

    python -m experiments.worst_case --margin [--families LIST] [--margin-max RHO]
                                     [--margin-resolution DRHO] [--budget N] ...

With --margin, in place of the falsification: the robustness margin on each slip
family (`wmrjax.search.margin`: slips as sinusoids, knot profiles, patches), the
largest slip magnitude ρ (m/s) at which a search of --budget rollouts (uniform draws,
then gradient ascent from the worst, seed --first-seed) finds no divergence, by
bisection on ρ up to --margin-max. An upper bound, as good as its attack. Writes
margin.json.
"""

import math
import time

import numpy as np

from experiments.common import (
    add_controller_flag,
    after_run,
    checked_out,
    controller_from_flag,
    make_parser,
    start_jax,
)
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag
from wmrjax._infra.numerics import finite_or_none, worst_index

METHODS = ("gradient", "random", "cmaes")
RANDOM_CHUNK = 256  # random search evaluates at most this many points per call
# what --quick changes: the defaults of these flags (a flag given on the command line wins)
QUICK = {
    "seeds": 2,
    "budget": 64,
    "restarts": 2,
    "t_final": 4.0,
    "dt": 5e-3,
    "settle": 3.0,
    "error_start": 1.0,
}
WRITES = ("worst_case.json", "worst_theta.json", "worst_case.png")
MARGIN_WRITES = ("margin.json",)


def build_parser():
    """The command line of `python -m experiments.worst_case`."""
    from wmrjax.registry import SPACES
    from wmrjax.search.margin import FAMILIES
    from wmrjax.search.worst_case import OBJECTIVES

    parser = make_parser("python -m experiments.worst_case", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add_controller_flag(parser)
    add(
        "--gains",
        metavar="FILE",
        help="JSON file of the controller's parameters, as its space() saves them (a tuner's "
        "gains.json; default: the controller's default_params())",
    )
    add("--space", default="paper_box", choices=sorted(SPACES), help="the scenario box")
    add("--objective", default="ise", choices=sorted(OBJECTIVES), help="what the attack raises")
    add("--budget", type=int, default=2048, help="rollouts per method and seed")
    add("--seeds", type=int, default=10, help="seeds 0 … n-1 (add --first-seed)")
    add("--first-seed", type=int, default=0, help="the first seed")
    add("--methods", default=",".join(METHODS), help="comma-separated subset of " + str(METHODS))
    add(
        "--restarts",
        type=int,
        default=4,
        help="gradient ascent: restarts, vmapped (fewer where --budget buys no step of them all)",
    )
    add(
        "--lr",
        type=float,
        default=0.2,
        help="gradient ascent: Adam's step, in each entry's units (m/s, rad/s, rad)",
    )
    add("--popsize", type=int, default=16, help="CMA-ES population")
    add("--threshold", type=float, default=10.0, help="× the nominal value: a falsification")
    add("--t-final", type=float, default=12.0, help="s, horizon")
    add("--dt", type=float, default=1e-3, help="s, RK4 step")
    add("--error-start", type=float, default=3.0, help="s, ISE counts from here")
    add("--settle", type=float, default=10.0, help="s, max ‖e‖ counts from here")
    add(
        "--margin",
        action="store_true",
        help="instead of the falsification: the robustness margin ρ of each of --families "
        "(the largest slip magnitude at which a search of --budget rollouts at seed "
        "--first-seed finds no divergence, by bisection; an upper bound), to margin.json; "
        "--space, --methods, --seeds, --threshold and --popsize do not apply, and --lr "
        "steps in the family's coordinates at ρ = 2 m/s",
    )
    add(
        "--families",
        default=",".join(FAMILIES),
        help=f"--margin: comma-separated subset of {tuple(FAMILIES)}",
    )
    add("--margin-max", type=float, default=8.0, help="--margin: m/s, the largest ρ searched")
    add(
        "--margin-resolution",
        type=float,
        default=0.05,
        help="--margin: m/s, the bisection stops at a bracket this wide",
    )
    add(
        "--quick",
        action="store_true",
        help=f"a smoke test, not a result: sets {_quick_text()} (a flag given on the command "
        "line wins; the output states them)",
    )
    add_out_flags(parser, "./wmrjax-runs/worst_case-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def _quick_text(values: dict = QUICK) -> str:
    """The settings of `QUICK` in words, at `values`."""
    v = values
    return (
        f"--seeds {v['seeds']}, --budget {v['budget']}, --restarts {v['restarts']}, "
        f"--t-final {v['t_final']:g} s, "
        f"--dt {v['dt'] * 1e3:g} ms, --settle {v['settle']:g} s, --error-start "
        f"{v['error_start']:g} s"
    )


def _parse(parser, argv):
    """The arguments, with `QUICK` as the defaults under --quick."""
    args = parser.parse_args(argv)
    if args.quick:
        parser.set_defaults(**QUICK)
        args = parser.parse_args(argv)
    return args


def _settings(args, parser) -> tuple[str, ...]:
    """The methods of the falsification, or with --margin the families."""
    for name in ("budget", "seeds", "restarts", "popsize"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if not (args.lr > 0 and args.threshold > 0 and args.dt > 0 and args.t_final > args.dt):
        parser.error("--lr, --threshold and --dt must be > 0, and --t-final > --dt")
    if not 0 <= args.error_start < args.t_final or not 0 <= args.settle < args.t_final:
        parser.error("--error-start and --settle must lie in [0, --t-final)")
    if args.margin:
        return _families(args, parser)
    methods = tuple(m for m in args.methods.split(",") if m)
    if not methods or set(methods) - set(METHODS):
        parser.error(f"--methods must be a comma-separated subset of {METHODS}, got {args.methods}")
    if "cmaes" in methods and args.budget < args.popsize:
        parser.error(f"--budget {args.budget} buys no CMA-ES generation of {args.popsize}")
    return methods


def _families(args, parser) -> tuple[str, ...]:
    """--margin's families, after its checks."""
    from wmrjax.search.margin import ASCENT_COST, FAMILIES, ascent_steps

    families = tuple(f for f in args.families.split(",") if f)
    if not families or set(families) - set(FAMILIES):
        parser.error(f"--families must be a comma-separated subset of {tuple(FAMILIES)}")
    if ascent_steps(args.budget, args.restarts) < 1:
        parser.error(
            f"--margin: --budget {args.budget} buys no ascent step of --restarts "
            f"{args.restarts} after its {args.budget // 2} uniform draws ({ASCENT_COST:g} "
            "rollouts a restart's step)"
        )
    if not 0 < args.margin_resolution < args.margin_max < math.inf:
        parser.error("--margin needs 0 < --margin-resolution < --margin-max < inf")
    return families


def _count(rollouts: int | None) -> str:
    """Rollouts to a value, or "never" within the budget."""
    return "never" if rollouts is None else str(rollouts)


def summarise(results: list, threshold: float, budget: int) -> dict:
    """Over the seeds' `SearchResult`s: worst values, and rollouts to the threshold and
    to a divergence (mean over the seeds that reached it, median with +inf for the rest)."""

    def reach(values):
        hit = [v for v in values if v is not None]
        median = float(np.median([math.inf if v is None else v for v in values]))
        return {
            "per_seed": values,
            "reached": len(hit),
            "mean": float(np.mean(hit)) if hit else None,
            "median": finite_or_none(median),
        }

    worst = [float(r.values[r.worst()]) for r in results]
    return {
        "worst_per_seed": [w if math.isfinite(w) else "diverged" for w in worst],
        "worst_healthy": max(float(np.max(r.values[~r.diverged], initial=0)) for r in results),
        "diverged_on_seeds": int(sum(bool(r.diverged.any()) for r in results)),
        "to_threshold": reach([r.rollouts_to(threshold) for r in results]),
        "to_divergence": reach([r.rollouts_to(math.inf) for r in results]),
        # of random search: an estimate of P(a uniform draw reaches the threshold)
        "hit_fraction": float(np.mean(np.concatenate([r.values >= threshold for r in results]))),
        "rollouts_per_seed": float(max(r.rollouts[-1] for r in results)),
        "budget": budget,
        "wall_s": float(sum(r.wall_s for r in results)),
    }


def _plot(path, nominal, worst, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for i, channel in enumerate(("γ̇_R", "γ̇_L", "η̇")):
        axes[0].plot(
            nominal.t, nominal.slip[:, i], ls="--", color=f"C{i}", label=f"{channel} nominal"
        )
        axes[0].plot(worst.t, worst.slip[:, i], color=f"C{i}", label=f"{channel} worst")
    axes[0].set(xlabel="t (s)", ylabel="slip (m/s)", title=f"slips: nominal and worst ({label})")
    axes[0].legend(fontsize=7)
    for traj, style, name in ((nominal, "--", "nominal"), (worst, "-", "worst")):
        axes[1].plot(traj.point[:, 0], traj.point[:, 1], ls=style, label=f"P, {name}")
        axes[2].semilogy(traj.t, np.linalg.norm(traj.error, axis=1) + 1e-9, ls=style, label=name)
    axes[1].plot(worst.target[:, 0], worst.target[:, 1], color="k", lw=0.8, label="target")
    axes[1].set(xlabel="x (m)", ylabel="y (m)", title="path", aspect="equal")
    axes[1].legend(fontsize=7)
    axes[2].set(xlabel="t (s)", ylabel="‖e‖ (m)", title="tracking error")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    """Run the falsification and write its outputs; returns what worst_case.json holds."""
    parser = build_parser()
    args = _parse(parser, argv)
    methods = _settings(args, parser)
    start_jax(args.compile_cache)
    import jax
    import optax

    from tuning.outputs import write_json
    from wmrjax import CostConfig, SaveAt, Settings, rollout
    from wmrjax._infra.devices import chunk_size
    from wmrjax.registry import SPACES
    from wmrjax.search.worst_case import (
        Attack,
        affordable_restarts,
        ascent_step,
        cmaes_search,
        evaluator,
        gradient_cost_ratio,
        gradient_search,
        random_search,
    )

    controller = controller_from_flag(parser, args.controller)
    params = params_from_flag(parser, controller, args.gains)
    if args.margin:
        out = checked_out(parser, args, "worst_case", MARGIN_WRITES)
        return _margin_run(args, methods, controller, params, out)
    out = checked_out(parser, args, "worst_case", WRITES)
    quick = {name: getattr(args, name) for name in QUICK} if args.quick else None
    if quick:
        print(f"--quick, a smoke test and not a result: {_quick_text(quick)}", flush=True)
    started = time.perf_counter()
    space = SPACES[args.space]()
    cost = CostConfig(error_start=args.error_start, settle=args.settle)
    settings = Settings(dt=args.dt, t_final=args.t_final, cost=cost)
    attack = Attack(args.objective, controller, params, settings)
    evaluate = evaluator(attack, space)
    optimizer = optax.adam(args.lr)
    step = ascent_step(attack, space, optimizer)
    nominal_value = float(evaluate(space.origin()[None])[0][0])
    threshold = args.threshold * nominal_value
    line = f"{args.objective} at the nominal point: {nominal_value:.4g}; threshold {threshold:.4g}"
    ratio, restarts = None, args.restarts
    if "gradient" in methods:
        key = jax.random.PRNGKey(0)
        ratio = gradient_cost_ratio(evaluate, step, optimizer, space, key, restarts)
        # fewer restarts where the budget buys no step of them all, measured (and so
        # compiled) again at that count, until the count holds
        while 1 <= (fewer := affordable_restarts(args.budget, restarts, ratio)) < restarts:
            restarts = fewer
            ratio = gradient_cost_ratio(evaluate, step, optimizer, space, key, restarts)
        if affordable_restarts(args.budget, restarts, ratio) < 1:
            parser.error(
                f"--budget {args.budget} buys no gradient step at {ratio:.2f} rollouts per "
                "value-and-gradient: raise --budget or leave gradient out of --methods"
            )
        line += f"; a value-and-gradient costs {ratio:.2f} rollouts (measured"
        if restarts < args.restarts:
            line += f" at {restarts} restarts); --budget {args.budget} buys steps of "
            line += f"{restarts} of {args.restarts} restarts"
        else:
            line += ")"
    sizes = {"random": chunk_size(args.budget, RANDOM_CHUNK), "cmaes": args.popsize}
    for n in {sizes[m] for m in methods if m in sizes}:  # compiled before any search is timed
        jax.block_until_ready(evaluate(space.sample(jax.random.PRNGKey(0), n)))
    print(line, flush=True)
    runs = {m: [] for m in methods}
    searches = args.seeds * len(methods)
    with progress(searches, "searches", quiet=args.quiet, unit="search") as bar:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            key = jax.random.PRNGKey(seed)
            for method in methods:
                if method == "gradient":
                    result = gradient_search(
                        step, optimizer, space, key, args.budget, restarts, ratio
                    )
                elif method == "random":
                    result = random_search(evaluate, space, key, args.budget, RANDOM_CHUNK)
                else:
                    result = cmaes_search(evaluate, space, seed, args.budget, args.popsize)
                runs[method].append(result)
                bar.update()
                bar.write(
                    f"seed {seed} {method:8s} worst {result.values[result.worst()]:.4g}  "
                    f"rollouts to threshold {_count(result.rollouts_to(threshold))}, to "
                    f"divergence {_count(result.rollouts_to(math.inf))}  ({result.wall_s:.1f} s)"
                )
    summary = {m: summarise(r, threshold, args.budget) for m, r in runs.items()}
    searched = [(m, r) for m, results in runs.items() for r in results]  # method, seed order
    i = worst_index([r.values[r.worst()] for _, r in searched])  # the first of the worst
    worst_method, worst_run = searched[0 if i is None else i]
    worst_theta = worst_run.thetas[worst_run.worst()]
    space.save(space.to_params(worst_theta), out / "worst_theta.json")
    result = {
        "objective": args.objective,
        "space": args.space,
        "space_names": list(space.names()),
        "box": [list(map(float, b)) for b in space.box()],
        "controller": repr(controller),
        "params": controller.space().to_dict(params),
        "nominal_value": nominal_value,
        "threshold": threshold,
        "threshold_factor": args.threshold,
        "cost_ratio": ratio,
        "gradient_restarts": restarts if ratio is not None else None,
        "quick": quick,
        "settings": {k: v for k, v in vars(args).items() if k not in ("out",)},
        "methods": summary,
        "worst": {"method": worst_method, "value": float(worst_run.values[worst_run.worst()])},
        "wall_time_s": time.perf_counter() - started,
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
    }
    write_json(out / "worst_case.json", result)
    for method, s in summary.items():
        t, d = s["to_threshold"], s["to_divergence"]
        print(
            f"{method:8s} to {args.threshold:g}× nominal: median {t['median']}, mean {t['mean']} "
            f"({t['reached']}/{args.seeds}); to divergence: median {d['median']} "
            f"({d['reached']}/{args.seeds}); worst healthy {s['worst_healthy']:.4g}"
        )

    def draw():
        options = dict(settings=settings, save=SaveAt(steps=True))
        nominal = rollout(controller, params, space.scenario(space.origin()), **options)
        worst = rollout(controller, params, space.scenario(worst_theta), **options)
        as_numpy = (jax.tree.map(np.asarray, s.trajectory) for s in (nominal, worst))
        _plot(out / "worst_case.png", *as_numpy, worst_method)

    print(f"outputs: {out}", flush=True)
    after_run("the plot worst_case.png", draw)
    return result


def _margin_run(args, families, controller, params, out) -> dict:
    """--margin: each family's margin, printed and written to margin.json."""
    import jax

    from tuning.outputs import write_json
    from wmrjax import CostConfig, Settings
    from wmrjax.search.margin import FAMILIES, margin, margin_report, probe_line
    from wmrjax.search.worst_case import Attack

    started = time.perf_counter()
    quick = {name: getattr(args, name) for name in QUICK} if args.quick else None
    if quick:
        print(f"--quick, a smoke test and not a result: {_quick_text(quick)}", flush=True)
    cost = CostConfig(error_start=args.error_start, settle=args.settle)
    settings = Settings(dt=args.dt, t_final=args.t_final, cost=cost)
    attack = Attack(args.objective, controller, params, settings)
    margins = {}
    for name in families:
        family = FAMILIES[name]()
        line = None if args.quiet else (lambda probe, name=name: print(probe_line(name, probe)))
        found = margin(
            attack,
            family,
            jax.random.PRNGKey(args.first_seed),
            budget=args.budget,
            rho_max=args.margin_max,
            resolution=args.margin_resolution,
            restarts=args.restarts,
            lr=args.lr,
            done=line,
        )
        if found.diverged_at is None:
            where = f"≥ {found.rho:.4g} m/s (no divergence found up to --margin-max)"
        else:
            where = f"{found.rho:.4g} m/s (a divergence found at {found.diverged_at:.4g} m/s)"
        searches = f"{len(found.probes)} searches of {args.budget} rollouts"
        print(f"{name}: margin ρ {where}; {searches}", flush=True)
        margins[name] = margin_report(found, family)
    result = {
        "controller": repr(controller),
        "params": controller.space().to_dict(params),
        "objective": args.objective,
        "budget_per_rho": args.budget,
        "seed": args.first_seed,
        "rho_max": args.margin_max,
        "resolution": args.margin_resolution,
        "quick": quick,
        "settings": {k: v for k, v in vars(args).items() if k not in ("out",)},
        "margins": margins,
        "wall_time_s": time.perf_counter() - started,
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
    }
    write_json(out / "margin.json", result)
    print(f"outputs: {out}", flush=True)
    return result


if __name__ == "__main__":
    main()
