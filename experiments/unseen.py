"""Initial against tuned parameters on fresh scenarios that no choice looked at.

    python -m experiments.unseen --gains F [--controller SPEC] [--before F0] [--n 256]
                                 [--seed 11] [--dt 2.5e-4] [--out DIR] [--quiet]

Draws --n scenarios from `SampleRanges()` (the tuner's distribution) with a seed
that neither the training pool (0) nor the held-out set (1000) uses, runs the
controller (--controller: a registered name, FILE.py:CLASS or MODULE:CLASS;
default the robust one) with its initial parameters (--before, default its
default_params()) and with the tuned ones (--gains), both read with its space,
at --dt (default dt/4 of the tuner's 1 ms, a converged step), and reports, as the
tuner's held-out report does (`tuning.evaluation.compare`), every user-facing
metric's mean and worst scenario before and after, and the divergences. Writes
unseen.json to --out.
"""

import time

from experiments.common import (
    add_controller_flag,
    checked_out,
    controller_from_flag,
    make_parser,
    start_jax,
)
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag


def build_parser():
    """The command line of `python -m experiments.unseen`."""
    parser = make_parser("python -m experiments.unseen", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add_controller_flag(parser)
    add("--gains", required=True, metavar="FILE", help="JSON file of the tuned parameters")
    add(
        "--before",
        metavar="FILE",
        help="JSON file of the initial parameters (default: the controller's default_params())",
    )
    add("--n", type=int, default=256, help="fresh scenarios")
    add("--seed", type=int, default=11, help="their seed (the tuner's are 0 and 1000)")
    add("--t-final", type=float, default=20.0, help="s, horizon")
    add("--dt", type=float, default=2.5e-4, help="s, RK4 step")
    add("--error-start", type=float, default=3.0, help="s, tracking under slip counts from here")
    add_out_flags(parser, "./wmrjax-runs/unseen-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def main(argv=None) -> dict:
    """Run both parameter sets on the fresh draws; returns what unseen.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.n < 1 or not (0 < args.dt < args.t_final) or not 0 <= args.error_start < args.t_final:
        parser.error("--n must be >= 1, 0 < --dt < --t-final and 0 <= --error-start < --t-final")
    start_jax(args.compile_cache)
    import jax
    import numpy as np

    from tuning.evaluation import METRICS, compare, user_metrics
    from tuning.outputs import write_json
    from wmrjax import CostConfig, rollout_batch, sample_scenarios

    controller = controller_from_flag(parser, args.controller)
    after_params = params_from_flag(parser, controller, args.gains)
    before_params = params_from_flag(parser, controller, args.before, "--before")
    out = checked_out(parser, args, "unseen", ["unseen.json"])
    scenarios = sample_scenarios(jax.random.PRNGKey(args.seed), args.n)
    cost = CostConfig(error_start=args.error_start, settle=min(10.0, args.t_final / 2))
    started = time.perf_counter()

    with progress(2 * args.n, "rollouts", quiet=args.quiet, unit="rollout") as bar:

        def metrics(params):
            costs = rollout_batch(
                controller, params, scenarios, dt=args.dt, t_final=args.t_final, cost=cost
            ).costs
            costs = jax.tree.map(np.asarray, costs)
            bar.update(args.n)
            return user_metrics(costs)

        before, after = metrics(before_params), metrics(after_params)
    names = [f"fresh_{i}" for i in range(args.n)]
    report = compare(names, before, after)
    del report["per_scenario"]  # the means and the worst cases say it; the draws are the seed's
    result = {
        "settings": vars(args),
        "controller": repr(controller),
        **report,
        "wall_time_s": time.perf_counter() - started,
    }
    write_json(out / "unseen.json", result)
    for m in METRICS:
        mean, worst = report["average"][m], report["worst"][m]
        print(
            f"{m:18s} mean {mean['before']:10.4g} -> {mean['after']:10.4g} "
            f"({100 * mean['change']:+.1f} %)   worst {worst['before']:10.4g} -> "
            f"{worst['after']:10.4g} ({100 * worst['change']:+.1f} %)"
        )
    print(f"diverged {report['diverged']['before']} -> {report['diverged']['after']} of {args.n}")
    print(f"outputs: {out}")
    return result


if __name__ == "__main__":
    main()
