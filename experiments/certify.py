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
from typing import NamedTuple

import jax
import numpy as np

from experiments.common import (
    add_controller_flag,
    checked_out,
    controller_from_flag,
    make_parser,
    start_jax,
)
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag
from wmrjax._infra.numerics import finite_or_none, worst_index

KINDS = ("diverged", "max_error", "peak_torque")  # the ways a scenario violates a `Spec`


class Spec(NamedTuple):
    """What every scenario must meet, besides not diverging.

    Attributes:
        max_error: m, bound on max ‖e‖ from `settle` on (met when ≤).
        peak_torque: N·m, bound on max |τ| applied to a wheel over the run (met when ≤).
        settle: s, where the max ‖e‖ starts counting.
    """

    max_error: float = 0.1
    peak_torque: float = 1000.0
    settle: float = 10.0

    def check(self, t_final: float) -> None:
        """Raise ValueError naming the field unless the bounds are > 0 and 0 ≤ settle < t_final."""
        for name in ("max_error", "peak_torque"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"spec.{name} must be > 0, got {value}")
        if not 0 <= self.settle < t_final:
            raise ValueError(
                f"spec.settle must be in [0, t_final = {t_final}) s, got {self.settle}"
            )


def _check_probability(name: str, value: float) -> None:
    if not 0 < value < 1:
        raise ValueError(f"{name} must be in (0, 1), got {value}")


def sample_size(epsilon: float, beta: float) -> int:
    """The N = ⌈ln(1/β)/ε⌉ zero-violation draws that give P(violation) ≤ ε at confidence 1 - β."""
    _check_probability("epsilon", epsilon)
    _check_probability("beta", beta)
    return math.ceil(math.log(1 / beta) / epsilon)


def violation_bound(k: int, n: int, beta: float) -> float:
    """Clopper–Pearson upper bound on P(violation) at confidence 1 - β after k violations
    in n i.i.d. draws; 1 - β^(1/n) for k = 0."""
    from scipy.stats import beta as beta_distribution

    _check_probability("beta", beta)
    if not 0 <= k <= n or n < 1:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k = {k}, n = {n}")
    if k == n:
        return 1.0
    return float(beta_distribution.ppf(1 - beta, k + 1, n - k))


def widen(ranges, factor: float):
    """`SampleRanges` with each (low, high) scaled by `factor` ≥ 1 about its midpoint, the
    low end clipped at its floor (`wmrjax.model.scenario.RANGE_FLOORS`)."""
    from wmrjax.model.scenario import RANGE_FLOORS

    if not (math.isfinite(factor) and factor >= 1):
        raise ValueError(f"widen factor must be finite and >= 1, got {factor}")

    def scaled(name, pair):
        low, high = pair
        grow = (factor - 1) * (high - low) / 2  # 0 for factor 1: the ranges exactly
        return (max(low - grow, RANGE_FLOORS.get(name, -math.inf)), high + grow)

    return type(ranges)(*(scaled(n, p) for n, p in zip(ranges._fields, ranges, strict=True)))


def violations(costs, spec: Spec) -> dict[str, np.ndarray]:
    """Per kind in `KINDS`, a (N,) bool of the scenarios that violate `spec` that way.

    costs: `wmrjax.Costs` of N rollouts scored with `CostConfig(settle=spec.settle)`.
    A diverged rollout is judged on its healthy part too (a NaN max ‖e‖ is no violation).
    """
    max_error = np.asarray(costs.max_error_settled)
    return {
        "diverged": np.asarray(costs.diverged, bool),
        "max_error": np.nan_to_num(max_error, nan=-np.inf) > spec.max_error,
        "peak_torque": np.asarray(costs.peak_torque) > spec.peak_torque,
    }


def batch_costs(controller, params, scenarios, *, chunk: int, quiet: bool = True, **options):
    """`wmrjax.rollout_batch` in batches of at most `chunk` scenarios (bounding memory):
    (`Costs` of NumPy arrays, compile time s, run time s).

    options: those of `rollout_batch`. The batches are of equal size, the last padded
    (`wmrjax._infra.devices.map_chunks`), so one program is compiled (timed apart from the
    runs). quiet: no progress display (`tuning.cli.progress`, rollouts done per batch).
    """
    from wmrjax import rollout_batch
    from wmrjax._infra.devices import chunk_size, map_chunks

    if chunk < 1:
        raise ValueError(f"chunk must be >= 1 scenario, got {chunk}")
    n = jax.tree.leaves(scenarios)[0].shape[0]
    size = chunk_size(n, chunk)  # map_chunks's: every batch this size
    start = time.perf_counter()
    run = jax.jit(lambda p, batch: rollout_batch(controller, p, batch, **options))
    run = run.lower(params, jax.tree.map(lambda x: x[:size], scenarios)).compile()
    compile_s, start = time.perf_counter() - start, time.perf_counter()
    with progress(n, "rollouts", quiet=quiet, unit="rollout") as bar:
        costs = map_chunks(lambda batch: run(params, batch), scenarios, chunk, done=bar.update)
    return costs, compile_s, time.perf_counter() - start


def _scenario_summary(scenarios, i: int) -> dict:
    """A few parameters of scenario i of a batch (of NumPy arrays): what to look at in a
    violation."""
    robot, estimate = scenarios.robot, scenarios.estimate
    return {
        "long_slip_amp_m_s": np.asarray(scenarios.slip.amp[i, :2]).tolist(),
        "lateral_slip_m_s": float(scenarios.slip.bias[i, 2]),
        "slip_on_off_s": [float(scenarios.slip.t_on[i]), float(scenarios.slip.t_off[i])],
        "disturbance_bias_Nm": np.asarray(scenarios.disturbance.bias[i]).tolist(),
        "model_mass_factor": float(estimate.m_g[i] / robot.m_g[i]),
        "target_speed_m_s": float(np.linalg.norm(scenarios.target.vel[i])),
        "heading0_rad": float(scenarios.pose0[i, 2]),
    }


def _worst(values: np.ndarray) -> dict:
    """The largest value and its scenario (`wmrjax._infra.numerics.worst_index`: NaN skipped,
    +inf the largest); None, None when every value is NaN."""
    index = worst_index(values)
    return {"value": None if index is None else float(values[index]), "index": index}


def certify(
    controller,
    params,
    scenarios,
    spec: Spec,
    *,
    epsilon: float = 0.01,
    beta: float = 1e-6,
    dt: float = 1e-3,
    t_final: float = 20.0,
    chunk: int = 512,
    quiet: bool = True,
) -> dict:
    """Check `spec` on every scenario of a batch and bound P(violation).

    **Arguments:** controller: a `wmrjax.Controller`; params: its parameters (fixed);
    scenarios: a batch drawn i.i.d., independently of how params were chosen;
    epsilon, beta: the certificate sought, P(violation) ≤ ε at confidence 1 - β;
    dt, t_final: RK4 step and horizon, s; chunk: scenarios per batch; quiet: no
    progress display.

    **Returns:** a JSON-ready dict: n, violation counts by kind (`KINDS`, and
    "any"), the violating scenarios (index, kinds, divergence reason, metrics and
    `_scenario_summary`), the worst max ‖e‖ (m) and peak |τ| (N·m) with their
    indices, the bound at confidence 1 - β, whether the certificate holds, and
    the compile and run times in s.
    """
    from wmrjax import CostConfig, Reason

    spec.check(t_final)
    n_required = sample_size(epsilon, beta)
    costs, compile_s, run_s = batch_costs(
        controller,
        params,
        scenarios,
        chunk=chunk,
        quiet=quiet,
        dt=dt,
        t_final=t_final,
        cost=CostConfig(settle=spec.settle),
    )
    kinds = violations(costs, spec)
    violated = np.logical_or.reduce(list(kinds.values()))
    n, k = violated.size, int(violated.sum())
    bound = violation_bound(k, n, beta)
    drawn = jax.tree.map(np.asarray, scenarios)
    violating = [
        {
            "index": int(i),
            "kinds": [kind for kind in KINDS if kinds[kind][i]],
            "reason": Reason(int(costs.reason[i])).name,
            "t_diverged_s": finite_or_none(costs.t_diverged[i]),
            "max_error_m": finite_or_none(costs.max_error_settled[i]),
            "peak_torque_Nm": float(costs.peak_torque[i]),
            **_scenario_summary(drawn, int(i)),
        }
        for i in np.flatnonzero(violated)
    ]
    return {
        "n": n,
        "n_required": n_required,
        "violations": {"any": k, **{kind: int(v.sum()) for kind, v in kinds.items()}},
        "violating": violating,
        "worst": {
            "max_error_m": _worst(costs.max_error_settled),
            "peak_torque_Nm": _worst(costs.peak_torque),
            "first_divergence_s": finite_or_none(np.min(costs.t_diverged)),
        },
        "p_violation_bound": bound,
        "confidence": 1 - beta,
        "holds": k == 0 and n >= n_required,
        "bound_at_most_epsilon": bound <= epsilon,
        "wall_time_s": {"compile": compile_s, "run": run_s, "per_scenario": run_s / n},
    }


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
    from wmrjax.control.kinematic_law import KINEMATIC_LAWS
    from wmrjax.control.robust import ADAPTATIONS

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
        epsilon=args.epsilon,
        beta=args.beta,
        dt=args.dt,
        t_final=args.t_final,
        chunk=args.chunk,
        quiet=args.quiet,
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
