"""Statistical certificate of a fixed controller over i.i.d. scenarios.

    python -m experiments.certify [--controller SPEC] [--gains FILE] [--epsilon 0.01]
                                  [--beta 1e-6] [--n N] [--widen F] [--torque-limit N_M]
                                  [--max-error M] [--peak-torque N_M] [--settle S]
                                  [--seed 7] [--quick] [--out DIR] [--overwrite] [--quiet]

Draws N scenarios i.i.d. from `wmrjax.sample_scenarios` with `SampleRanges()`
(the tuner's training distribution), each range optionally widened about its
midpoint by --widen (its low end clipped at `wmrjax.model.scenario.RANGE_FLOORS`),
so that the distribution is at least as wide as the training one. Every
scenario runs the controller (--controller: a registered name, FILE.py:CLASS or
MODULE:CLASS) with its parameters (--gains, read with its space; default its
default_params()) over --t-final s (vmapped, split over all devices, --chunk
scenarios at a time, the progress shown per chunk) and must meet the spec:

* no divergence (`wmrjax.Reason`);
* max ‖e‖ from --settle s on ≤ --max-error m;
* peak |τ| applied to a wheel ≤ --peak-torque N·m (after the motors'
  saturation when --torque-limit is given).

With k violations in N draws, P(violation) ≤ the Clopper–Pearson upper bound
at confidence 1 - β; for k = 0 it is 1 - β^(1/N) ≤ ln(1/β)/N, so N ≥
ln(1/β)/ε zero-violation draws give P(violation) ≤ ε (ε = 1 %, β = 1e-6:
N = 1382). The certificate holds when k = 0 and N ≥ ln(1/β)/ε. The bound
holds only because the draws are independent of how the gains were chosen:
the seed (default 7) differs from the tuner's (0 for training batches, 1000
for held-out); pick it before looking at results, since rerunning with other
seeds until one passes voids the bound. Writes certificate.json to --out and
prints a summary.
"""

import argparse
import math
import time

import jax

from experiments.common import (
    add_controller_flag,
    checked_out,
    controller_from_flag,
    make_parser,
    start_jax,
)
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag
from wmrjax.search.certificate import Spec, certify, sample_size, widen


def _number(kind: str, test, convert=float):
    """An argparse type: `convert`(text) that passes `test`, else a usage error saying `kind`."""

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not test(value):
            raise argparse.ArgumentTypeError(f"must be {kind}, got {text!r}")
        return value

    return parse


_positive = _number("a finite number > 0", lambda x: 0 < x < math.inf)
_probability = _number("in (0, 1)", lambda x: 0 < x < 1)


def build_parser() -> argparse.ArgumentParser:
    from wmrjax.registry import ADAPTATIONS, KINEMATIC_LAWS

    spec = Spec()
    parser = make_parser("python -m experiments.certify", __doc__)
    add = parser.add_argument
    add_controller_flag(parser)
    add(
        "--gains",
        default=None,
        metavar="FILE",
        help="JSON file of the controller's parameters, as its space() saves them (a tuner's "
        "gains.json; default: the controller's default_params())",
    )
    add("--adaptation", choices=ADAPTATIONS, default=None, help="(default: the controller's)")
    add("--kinematic-law", choices=KINEMATIC_LAWS, default=None, help="(default: the controller's)")
    add("--epsilon", type=_probability, default=0.01, help="P(violation) sought (default: 0.01)")
    add("--beta", type=_probability, default=1e-6, help="1 - confidence (default: %(default)s)")
    add(
        "--n",
        type=_number("an integer >= 1", lambda x: x >= 1, int),
        default=None,
        help="scenarios drawn (default: ⌈ln(1/β)/ε⌉, 1382 for the defaults)",
    )
    add(
        "--seed",
        type=int,
        default=7,
        help="of the draws (default: %(default)s; the tuner uses 0 and 1000: keep them apart)",
    )
    add(
        "--widen",
        type=_number("a finite number >= 1", lambda x: 1 <= x < math.inf),
        default=1.0,
        metavar="F",
        help="scale each SampleRanges() range about its midpoint (default: 1, the training one)",
    )
    add(
        "--torque-limit",
        type=_positive,
        default=None,
        metavar="N_M",
        help="motor limit per wheel, on the robot and the model (default: none)",
    )
    add(
        "--max-error",
        type=_positive,
        default=spec.max_error,
        metavar="M",
        help="m, bound on max ‖e‖ after --settle (default: %(default)s)",
    )
    add(
        "--peak-torque",
        type=_positive,
        default=spec.peak_torque,
        metavar="N_M",
        help="N·m, bound on the peak |τ| applied to a wheel (default: %(default)s)",
    )
    add(
        "--settle",
        type=_number("a finite number >= 0", lambda x: 0 <= x < math.inf),
        default=spec.settle,
        metavar="S",
        help="s, where max ‖e‖ starts counting (default: %(default)s)",
    )
    add("--t-final", type=_positive, default=20.0, help="horizon, s (default: %(default)s)")
    add("--dt", type=_positive, default=1e-3, help="RK4 step, s (default: %(default)s)")
    add(
        "--chunk",
        type=_number("an integer >= 1", lambda x: x >= 1, int),
        default=512,
        help="scenarios per batch, to bound memory (default: %(default)s)",
    )
    add(
        "--quick",
        action="store_true",
        help="8 scenarios over 2 s at 5 ms, settle 1 s: a smoke test that certifies nothing",
    )
    add_out_flags(parser, "./wmrjax-runs/certify-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def _summary(report: dict) -> str:
    spec, counts, worst = report["spec"], report["violations"], report["worst"]
    distribution, time_s = report["distribution"], report["wall_time_s"]
    worst_error = worst["max_error_m"]["value"]
    verdict = "holds" if report["holds"] else "does NOT hold"
    return "\n".join(
        [
            f"{report['controller']['name']}: {report['n']} scenarios of SampleRanges() widened "
            f"×{distribution['widen']:g} (seed {distribution['seed']}), "
            f"{report['t_final_s']:g} s at dt {report['dt_s']:g} s"
            + (" [--quick: certifies nothing]" if report["quick"] else ""),
            f"spec: no divergence, max ‖e‖ after {spec['settle_s']:g} s ≤ {spec['max_error_m']:g}"
            f" m, peak |τ| ≤ {spec['peak_torque_Nm']:g} N·m",
            f"violations: {counts['any']} (diverged {counts['diverged']}, max error "
            f"{counts['max_error']}, peak torque {counts['peak_torque']}); worst max ‖e‖ "
            f"{'-' if worst_error is None else f'{worst_error:.4g}'} m, peak |τ| "
            f"{worst['peak_torque_Nm']['value']:.4g} N·m",
            f"P(violation) ≤ {report['p_violation_bound']:.4g} at confidence 1 - "
            f"{report['beta']:g}; certificate P ≤ {report['epsilon']:g} (N ≥ "
            f"{report['n_required']}, no violation): {verdict}",
            f"wall {time_s['total']:.1f} s (compile {time_s['compile']:.1f} s, run "
            f"{time_s['run']:.1f} s) on {report['device_count']} {report['backend']} device(s)",
        ]
    )


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.quick:
        args.n, args.t_final, args.dt, args.settle = 8, 2.0, 5e-3, 1.0
    spec = Spec(max_error=args.max_error, peak_torque=args.peak_torque, settle=args.settle)
    try:
        spec.check(args.t_final)
    except ValueError as exc:
        parser.error(f"--settle must be below --t-final: {exc}")
    start = time.perf_counter()
    start_jax(args.compile_cache)
    import wmrjax as w
    from tuning.outputs import write_json

    controller = controller_from_flag(
        parser, args.controller, adaptation=args.adaptation, kinematic_law=args.kinematic_law
    )
    params = params_from_flag(parser, controller, args.gains)
    out = checked_out(parser, args, "certify", ["certificate.json"])
    n = args.n or sample_size(args.epsilon, args.beta)
    ranges = widen(w.SampleRanges(), args.widen)
    scenarios = w.sample_scenarios(jax.random.PRNGKey(args.seed), n, ranges)
    if args.torque_limit is not None:
        scenarios = w.torque_limited(scenarios, limit=args.torque_limit)
    result = certify(
        controller,
        params,
        scenarios,
        spec,
        w.Settings(dt=args.dt, t_final=args.t_final),
        epsilon=args.epsilon,
        beta=args.beta,
        chunk=args.chunk,
        progress=lambda count: progress(count, "rollouts", quiet=args.quiet, unit="rollout"),
    )
    result["wall_time_s"]["total"] = time.perf_counter() - start
    report = {
        "distribution": {
            "sampler": "wmrjax.sample_scenarios(jax.random.PRNGKey(seed), n, ranges)",
            "seed": args.seed,
            "widen": args.widen,
            "ranges": {name: list(pair) for name, pair in ranges._asdict().items()},
            "torque_limit_Nm": args.torque_limit,
        },
        "spec": {
            "no_divergence": True,
            "max_error_m": spec.max_error,
            "settle_s": spec.settle,
            "peak_torque_Nm": spec.peak_torque,
        },
        "epsilon": args.epsilon,
        "beta": args.beta,
        "dt_s": args.dt,
        "t_final_s": args.t_final,
        "quick": args.quick,
        "controller": {"name": args.controller, "object": repr(controller)},
        "gains": controller.space().to_dict(params),
        **result,
        "backend": jax.default_backend(),
        "device_count": jax.device_count(),
    }
    write_json(out / "certificate.json", report)
    print(_summary(report))
    print("wrote", out / "certificate.json")
    return report


if __name__ == "__main__":
    main()
