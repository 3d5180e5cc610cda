"""Initial against tuned gains on fresh scenarios that no choice looked at.

    python -m experiments.unseen --gains F [--before F0] [--n 256] [--seed 11] [--dt 2.5e-4]

Draws --n scenarios from `SampleRanges()` (the tuner's distribution) with a seed
that neither the training pool (0) nor the held-out set (1000) uses, runs the
robust controller with the initial gains (--before, default `Gains.paper()`)
and with the tuned ones (--gains) at --dt (default dt/4 of the tuner's 1 ms, a
converged step), and reports, as the tuner's held-out report does
(`tuning.evaluation.compare`), every user-facing metric's mean and worst
scenario before and after, and the divergences. Writes unseen.json to --out.
"""

import argparse
import time

from experiments.common import load_gains, output_dir, start_jax
from wmrjax.compile_cache import add_compile_cache_flag


def build_parser() -> argparse.ArgumentParser:
    """The command line of `python -m experiments.unseen`."""
    parser = argparse.ArgumentParser(
        prog="python -m experiments.unseen",
        description=__doc__.split("\n\n")[2],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add = parser.add_argument
    add("--gains", required=True, help="JSON file of the tuned gains")
    add("--before", help="JSON file of the initial gains (default: Gains.paper())")
    add("--n", type=int, default=256, help="fresh scenarios")
    add("--seed", type=int, default=11, help="their seed (the tuner's are 0 and 1000)")
    add("--t-final", type=float, default=20.0, help="s, horizon")
    add("--dt", type=float, default=2.5e-4, help="s, RK4 step")
    add("--error-start", type=float, default=3.0, help="s, tracking under slip counts from here")
    add("--out", help="output directory (default ./wmrjax-runs/unseen-<time>)")
    add_compile_cache_flag(parser)
    return parser


def main(argv=None) -> dict:
    """Run both gains on the fresh draws; returns what unseen.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.n < 1 or not (0 < args.dt < args.t_final) or not 0 <= args.error_start < args.t_final:
        parser.error("--n must be >= 1, 0 < --dt < --t-final and 0 <= --error-start < --t-final")
    start_jax(args.compile_cache)
    import jax
    import numpy as np

    from tuning.evaluation import METRICS, compare, user_metrics
    from tuning.outputs import write_json
    from wmrjax import CostConfig, Gains, Robust, rollout_batch, sample_scenarios

    after_gains = load_gains(parser, args.gains)
    before_gains = load_gains(parser, args.before, "--before") or Gains.paper()
    scenarios = sample_scenarios(jax.random.PRNGKey(args.seed), args.n)
    cost = CostConfig(error_start=args.error_start, settle=min(10.0, args.t_final / 2))
    started = time.perf_counter()

    def metrics(gains):
        costs = rollout_batch(
            Robust(), gains, scenarios, dt=args.dt, t_final=args.t_final, cost=cost
        )
        return user_metrics(jax.tree.map(np.asarray, costs))

    names = [f"fresh_{i}" for i in range(args.n)]
    report = compare(names, metrics(before_gains), metrics(after_gains))
    del report["per_scenario"]  # the means and the worst cases say it; the draws are the seed's
    result = {"settings": vars(args), **report, "wall_time_s": time.perf_counter() - started}
    out = output_dir(args.out, "unseen")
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
