"""Tracking under motor torque limits, and the slip drift that the motors cannot prevent.

    python -m experiments.torque_limits [--limits 50 20] [--tuned LIMIT=FILE ...]
                                        [--tuned-adaptation LAW] [--tuned-kinematic-law LAW]
                                        [--dt S] [--quick] [--out DIR] [--quiet]

For each limit (N·m per wheel, on the true robot and the controller's model) the
robust controller runs the tuner's held-out batch (`tuning.evaluation.heldout_set`)
over 20 s: `Gains.paper()` with every kinematic law (`wmrjax.registry.KINEMATIC_LAWS`)
and every adaptive law (`wmrjax.registry.ADAPTATIONS`), and the gains of
`--tuned LIMIT=FILE` (a gains.json of `python -m tuning.optimize --torque-limit
LIMIT`) with --tuned-kinematic-law and --tuned-adaptation (default "point" and
"bounded", the tuner's defaults under a limit). A scenario is lost when its
rollout diverges (each row counts the reasons, `wmrjax.sim.divergence.Reason`) or
when its target is astray: max ‖e‖ after settling larger than the look-ahead
distance C. The error and torque columns are per rollout over its healthy
window, then averaged over the scenarios.

The drift bound estimates what the motors alone cannot prevent, for a controller
that tracks exactly when the slip starts (the target C ahead of the axle) and
cannot anticipate it. The slips then move the robot forward at
σ = (γ̇_R + γ̇_L)/2 and turn it at ω = (γ̇_R - γ̇_L)/(2b); the wheels cancel them
no faster than the limit plus the largest disturbance allows, all of the torque
in common mode for σ or in differential mode for ω, after the share that the
plant's slip coupling Q γ̈ of (12) absorbs with no torque (`slip_drift`). Only
σ > 0 brings the target towards the axle. A scenario whose forward drift exceeds
C - zeta1_min, or whose heading drift turns the target onto the axle line, is
out of reach for such a controller. The Coriolis and lateral couplings are
neglected: an estimate, not a proof, and an optimistic one in two ways. It
ignores the lateral slip η̇, which, once faster than the target, leaves no
heading that holds P on it (the robot must keep turning). And it lets Q γ̈
absorb part of a hard slip step (ramp 0), whose acceleration has no impulse
here (`wmrjax.SlipProfile`). Writes torque_limits.json and prints both
tables.
"""

import math

import numpy as np

from experiments.common import checked_out, make_parser, start_jax
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from tuning.outputs import write_json
from wmrjax._infra.compile_cache import add_compile_cache_flag


def lagging_deficit(need: np.ndarray, t: np.ndarray, rate: float) -> float:
    """∫(need - c)dt over the first stretch where the correction c lags need; c starts
    at 0 and rises at most at `rate`, never past need: the drift that a controller
    reacting only to what has happened cannot avoid."""
    correction, deficit, behind = 0.0, 0.0, False
    for k in range(1, len(t)):
        step = t[k] - t[k - 1]
        correction = min(correction + rate * step, need[k])
        gap = need[k] - correction
        if gap > 1e-12:
            behind, deficit = True, deficit + gap * step
        elif behind:
            break
    return float(deficit)


def slip_drift(scenario, limit: float, window: float = 2.0, n: int = 2001) -> tuple[float, float]:
    """(forward drift m, heading drift rad) that `limit` N·m per wheel cannot prevent
    over `window` s after one (unbatched) scenario's slip onset; see the module docstring."""
    import jax
    import jax.numpy as jnp

    from wmrjax.model.robot import mass_entries, slip_coupling_entries
    from wmrjax.model.signals import signals_at

    t_on = float(scenario.slip.t_on)
    t = np.linspace(t_on, t_on + window, n)
    signals = jax.vmap(lambda time: signals_at(scenario, time))(jnp.asarray(t))
    slip, disturbance = np.asarray(signals.slip_vel), np.asarray(signals.disturbance)
    robot = scenario.robot
    m11, m12 = (float(x) for x in mass_entries(robot))
    q1, q2 = (float(x) for x in slip_coupling_entries(robot))
    r, b = float(robot.r), float(robot.b)
    torque = limit + float(np.abs(disturbance).max())  # the most the wheels can get
    absorbed_forward, absorbed_turn = r * (q1 + q2) / (m11 + m12), r * (q1 - q2) / (m11 - m12)
    forward_need = (1 - absorbed_forward) * np.maximum(slip[:, 0] + slip[:, 1], 0.0) / 2
    turn_need = (1 - absorbed_turn) * np.abs(slip[:, 0] - slip[:, 1]) / (2 * b)
    forward = lagging_deficit(forward_need, t, r * torque / (m11 + m12))
    heading = lagging_deficit(turn_need, t, r * torque / (b * (m11 - m12)))
    return forward, heading


def out_of_reach(forward: float, heading: float, look_ahead: float, zeta1_min: float) -> bool:
    """Whether a drift puts the target within zeta1_min of the axle line."""
    turned = look_ahead * math.cos(min(heading, math.pi))
    return bool(forward > look_ahead - zeta1_min or turned < zeta1_min)


def measure(gains, batch, names, limit: float, options: dict, settings: dict) -> dict:
    """What users measure under `limit` (means of `tuning.evaluation.user_metrics`),
    the names of the scenarios lost (diverged, or astray: max ‖e‖ after settling
    above the model's look-ahead C) and the count of each divergence reason.

    options: the rollout's kinematic_law and adaptation."""
    import wmrjax as w
    from tuning.evaluation import mean_of_defined, user_metrics

    limited = w.torque_limited(batch, limit=limit)
    costs = w.tracking_cost_batch(gains, limited, **options, **settings)
    metrics = {k: np.asarray(v) for k, v in user_metrics(costs).items()}
    diverged = metrics.pop("diverged")
    astray = ~diverged & (metrics["max_error_settled"] > np.asarray(limited.estimate.c))
    reasons = np.asarray(costs.reason)
    return {
        "lost": [n for n, lost in zip(names, diverged | astray, strict=True) if lost],
        "diverged": [n for n, lost in zip(names, diverged, strict=True) if lost],
        "reasons": {r.name: int(np.sum(reasons == r)) for r in w.Reason if r != w.Reason.NONE},
        **{name: mean_of_defined(values) for name, values in metrics.items()},
    }


def format_tables(rows: list[dict], bounds: dict, names: list[str]) -> str:
    lines = [
        f"{'limit':>6s} {'gains':6s} {'law':6s} {'adaptation':12s} {'lost':>5s} {'whole':>7s} "
        f"{'from':>7s} {'max e':>7s} {'RMS τ':>6s} {'peak τ':>6s}  lost scenarios",
        "(means over the scenarios: ∫‖e‖²dt over the run and from the error start, "
        "max ‖e‖ after settling, RMS and peak torque; lost: diverged, or astray: max ‖e‖ "
        "after settling > C)",
    ]
    for r in rows:
        astray = [n for n in r["lost"] if n not in r["diverged"]]
        lost = "; ".join(
            f"{kind}: {', '.join(members)}"
            for kind, members in (("diverged", r["diverged"]), ("astray", astray))
            if members
        )
        lines.append(
            f"{r['limit']:6.0f} {r['gains']:6s} {r['kinematic_law']:6s} {r['adaptation']:12s} "
            f"{len(r['lost']):2d}/{len(names):<2d} {r['whole_error']:7.3f} "
            f"{r['tracking_error']:7.4f} {r['max_error_settled']:7.4f} "
            f"{r['rms_torque']:6.2f} {r['peak_torque']:6.1f}  {lost}"
        )
    for limit, per_scenario in bounds.items():
        lines.append(
            f"slip drift the motors cannot prevent at {limit:g} N·m (forward m, heading rad):"
        )
        for name, b in per_scenario.items():
            mark = "  OUT OF REACH" if b["out_of_reach"] else ""
            lines.append(f"  {name:18s} {b['forward_m']:5.2f} {b['heading_rad']:5.2f}{mark}")
    return "\n".join(lines)


def _tuned(parser, specs: list[str], limits: list[float]) -> dict:
    """{limit: Gains} from LIMIT=FILE specs; a malformed one is a usage error."""
    from wmrjax import Robust

    tuned = {}
    for spec in specs:
        limit, _, path = spec.partition("=")
        try:
            value = float(limit)
        except ValueError:
            value = None
        if not path or value is None:
            parser.error(f"--tuned {spec!r}: expected LIMIT=FILE, for example 20=run/gains.json")
        if value not in limits:
            parser.error(f"--tuned {spec!r}: {value:g} N·m is not among --limits {limits}")
        tuned[value] = params_from_flag(parser, Robust(), path, "--tuned")
    return tuned


def build_parser():
    from wmrjax.registry import ADAPTATIONS, KINEMATIC_LAWS

    parser = make_parser("python -m experiments.torque_limits", __doc__)
    parser.add_argument(
        "--limits", type=float, nargs="+", default=[50.0, 20.0], help="N·m (default: 50 20)"
    )
    parser.add_argument(
        "--tuned", nargs="*", default=[], metavar="LIMIT=FILE", help="tuned gains per limit"
    )
    parser.add_argument(
        "--tuned-adaptation",
        choices=ADAPTATIONS,
        default="bounded",
        help="the adaptive law the tuned gains run with (default: %(default)s)",
    )
    parser.add_argument(
        "--tuned-kinematic-law",
        choices=KINEMATIC_LAWS,
        default="point",
        help="the kinematic law the tuned gains run with (default: %(default)s)",
    )
    parser.add_argument(
        "--heldout-size", type=int, default=16, help="drawn held-out scenarios (default: 16)"
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=2.5e-4,
        help="RK4 step, s (default: %(default)s, the tuner's dt/4 check)",
    )
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument(
        "--quick", action="store_true", help="2 drawn scenarios over 3 s at 1 ms: a smoke test"
    )
    add_out_flags(parser, "./wmrjax-runs/limits-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def main(argv=None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not all(math.isfinite(x) and x > 0 for x in args.limits):
        parser.error(f"--limits must be finite and > 0 N·m, got {args.limits}")
    if args.quick:
        args.heldout_size, args.t_final, args.dt = 2, 3.0, 1e-3
    if not (args.dt > 0 and args.t_final > 0 and args.heldout_size >= 0):
        parser.error("--dt and --t-final must be > 0, --heldout-size >= 0")
    start_jax(args.compile_cache)
    tuned = _tuned(parser, args.tuned, args.limits)  # after start_jax: read in float64
    out = checked_out(parser, args, "limits", ["torque_limits.json"])
    import jax

    import wmrjax as w
    from tuning.evaluation import heldout_set
    from wmrjax.registry import ADAPTATIONS, KINEMATIC_LAWS

    names, batch = heldout_set(1000, args.heldout_size, w.SampleRanges())
    settings = {
        "cost": w.CostConfig(error_start=min(3.0, args.t_final / 2), settle=args.t_final / 2),
        "dt": args.dt,
        "t_final": args.t_final,
    }
    rows, bounds = [], {}
    zeta1_min = w.DivergenceLimits().zeta1_min
    paper = [("paper", w.Gains.paper(), k, a) for k in KINEMATIC_LAWS for a in ADAPTATIONS]
    total = len(paper) * len(args.limits) + len(tuned)
    with progress(total, "batches", quiet=args.quiet, unit="batch") as bar:
        for limit in args.limits:
            cases = list(paper)
            if limit in tuned:
                laws = (args.tuned_kinematic_law, args.tuned_adaptation)
                cases.append(("tuned", tuned[limit], *laws))
            for label, gains, kinematic_law, adaptation in cases:
                options = {"kinematic_law": kinematic_law, "adaptation": adaptation}
                row = {"limit": limit, "gains": label, **options}
                rows.append({**row, **measure(gains, batch, names, limit, options, settings)})
                bar.update()
            bounds[limit] = {}
            for i, name in enumerate(names):
                scenario = jax.tree.map(lambda x, i=i: x[i], batch)
                forward, heading = slip_drift(scenario, limit)
                reach = out_of_reach(forward, heading, float(scenario.robot.c), zeta1_min)
                bounds[limit][name] = {
                    "forward_m": forward,
                    "heading_rad": heading,
                    "out_of_reach": reach,
                }
    print(format_tables(rows, bounds, names))
    result = {
        "settings": {"dt": args.dt, "t_final": args.t_final, "heldout": names},
        "rows": rows,
        "drift_bound": {str(k): v for k, v in bounds.items()},
    }
    write_json(out / "torque_limits.json", result)
    print(f"results in {out}")
    return result


if __name__ == "__main__":
    main()
