"""How well a logged run identifies the robot and its slips, over noise seeds.

    python -m experiments.identification [--seeds 10] [--plant paper] [--out DIR] [--quiet]

The true robot is 1.3× as heavy as the nominal model (every mass and inertia), under the
paper's slips and disturbance, tracking the figure-eight target (`wmrjax.figure_eight`:
turning excites B(v)) with Gains.paper() for 20 s at 1 ms. Each seed logs that run at
100 Hz with `wmrjax.LogNoise()` (1 cm, 0.01 rad, 1 % wheel speeds, torques to
0.01 N·m) and identifies it from the model before identification (the nominal robot, no
slip or disturbance known; `wmrjax.identification.leaves.guess_scenario`). Reports per
quantity the truth, the mean estimate and standard error, the largest relative error, and the seeds
whose ±1.96 standard errors cover the truth; and the RMS position error of 2 s open-loop
predictions by the model before and after, and by the nominal robot given the true slips
and disturbance; and each seed's verdict (`wmrjax.verdict`). Writes
identification.json to --out.
"""

import argparse
import time

from experiments.common import checked_out, make_parser, start_jax
from tuning.cli import add_out_flags, add_quiet_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag

COVER = 1.96  # standard errors: a 95 % interval
WRITES = ("identification.json",)  # what a run writes to --out


def build_parser() -> argparse.ArgumentParser:
    """The command line of `python -m experiments.identification`."""
    parser = make_parser("python -m experiments.identification", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add("--seeds", type=int, default=10, help="noise seeds, 0 .. seeds-1")
    add("--plant", default="paper", choices=("paper", "lagrangian"), help="true and model plant")
    add("--t-final", type=float, default=20.0, help="s, the logged run")
    add_out_flags(parser, "./wmrjax-runs/identification-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def truths(truth, base) -> dict[str, float]:
    """What each reported quantity is on the true robot. I_D and m_W are held at the
    base's, so the fitted I_G stands for I_G + 2 ΔI_D and I_W for I_W + r² Δm_W."""
    import numpy as np

    from wmrjax.identification.dynamics import DYNAMICS, dynamics_of

    robot, held = truth.robot, base.robot
    values = dict(zip(DYNAMICS, np.asarray(dynamics_of(robot)).tolist(), strict=True))
    values["robot.m_g"] = float(robot.m_g)
    values["robot.i_g"] = float(robot.i_g + 2 * (robot.i_d - held.i_d))
    values["robot.i_w"] = float(robot.i_w + robot.r**2 * (robot.m_w - held.m_w))
    for leaf in ("slip.amp", "slip.bias", "disturbance.bias", "disturbance.amp"):
        part, field = leaf.split(".")
        for i, v in enumerate(np.asarray(getattr(getattr(truth, part), field)).tolist()):
            values[f"{leaf}{i + 1}"] = v
    return values


def main(argv=None) -> dict:
    """Identify every seed's log; returns what identification.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be >= 1")
    out = checked_out(parser, args, "identification", WRITES)
    start_jax(args.compile_cache)
    import numpy as np

    from tuning.outputs import write_json
    from wmrjax import Gains, figure_eight, paper_scenario, simulate
    from wmrjax.identification.dynamics import DYNAMICS
    from wmrjax.identification.identify import identify
    from wmrjax.identification.leaves import guess_scenario
    from wmrjax.identification.prediction import prediction_error
    from wmrjax.identification.verdict import verdict
    from wmrjax.io.simulated_log import log_from_trajectory
    from wmrjax.registry import PLANTS

    plant = PLANTS[args.plant]
    paper = figure_eight(paper_scenario())
    truth = paper._replace(robot=paper.robot.scaled_inertia(1.3))
    base = figure_eight(guess_scenario())
    nominal_knows_slips = truth._replace(robot=base.robot)
    expected = truths(truth, base)
    trajectory = simulate(Gains.paper(), truth, plant=args.plant, dt=1e-3, t_final=args.t_final)
    estimates = {name: [] for name in expected}
    errors = {name: [] for name in expected}
    predictions, walls, verdicts = [], [], []
    with progress(args.seeds, "identifications", quiet=args.quiet, unit="seed") as bar:
        for seed in range(args.seeds):
            log = log_from_trajectory(trajectory, seed=seed)
            started = time.perf_counter()
            fit = identify(log, base, plant=plant)
            walls.append(time.perf_counter() - started)
            found = dict(zip(fit.names, zip(fit.estimate, fit.stderr, strict=True), strict=True))
            found.update(
                zip(DYNAMICS, zip(fit.dynamics, fit.dynamics_stderr, strict=True), strict=True)
            )
            for name in expected:
                estimates[name].append(float(found[name][0]))
                errors[name].append(float(found[name][1]))
            predictions.append(
                {
                    name: prediction_error(scenario, log, plant=plant)
                    for name, scenario in (
                        ("before", base),
                        ("nominal_robot_true_slips", nominal_knows_slips),
                        ("identified", fit.scenario),
                    )
                }
            )
            judged = verdict(fit)
            verdicts.append(judged._asdict())
            said = "FAILED: " + "; ".join(judged.causes) if judged.failed else "passed"
            print(
                f"seed {seed}: {walls[-1]:.1f} s, {fit.evaluations} evaluations, residual RMS / "
                f"noise up to {max(fit.residual_rms_sigma):.3f}, verdict {said}",
                flush=True,
            )
            bar.update(1)

    table = {}
    for name, value in expected.items():
        est, err = np.array(estimates[name]), np.array(errors[name])
        relative = np.abs(est - value) / abs(value) if value else np.full(len(est), np.nan)
        identifiable = bool(np.all(np.isfinite(err)))
        table[name] = {
            "truth": value,
            "estimate_mean": float(est.mean()),
            "stderr_mean": float(err.mean()) if identifiable else None,
            "max_relative_error": float(np.max(relative)) if value else None,
            "max_abs_error": float(np.max(np.abs(est - value))),
            "seeds_covered": int(np.sum(np.abs(est - value) <= COVER * err))
            if identifiable
            else None,
            "identifiable": identifiable,
        }
    mean_prediction = {k: float(np.mean([p[k] for p in predictions])) for k in predictions[0]}
    result = {
        "seeds": args.seeds,
        "plant": args.plant,
        "table": table,
        "prediction_2s_rms_m": mean_prediction,
        "prediction_ratio": {
            k: mean_prediction[k] / mean_prediction["identified"] for k in mean_prediction
        },
        "wall_s": {"mean": float(np.mean(walls)), "max": float(np.max(walls))},
        "verdicts": verdicts,
    }
    write_json(out / "identification.json", result)
    print(
        f"{'quantity':20s} {'truth':>10s} {'estimate':>10s} {'std err':>9s} "
        f"{'max rel err':>11s} {'covered':>8s}"
    )
    for name, row in table.items():
        rel = (
            "n/a"
            if row["max_relative_error"] is None
            else f"{100 * row['max_relative_error']:.2f} %"
        )
        if row["identifiable"]:
            stderr, covered = (
                f"{row['stderr_mean']:9.3g}",
                f"{row['seeds_covered']:>4d}/{args.seeds}",
            )
        else:
            stderr, covered = "      inf", "     n/a"
        print(
            f"{name:20s} {row['truth']:10.5g} {row['estimate_mean']:10.5g} {stderr} "
            f"{rel:>11s} {covered}"
        )
    print(
        "2 s prediction, RMS position error (m): "
        + ", ".join(f"{k} {v:.4f}" for k, v in mean_prediction.items())
    )
    failed = sum(v["failed"] for v in verdicts)
    print(f"verdicts: {args.seeds - failed} of {args.seeds} passed, {failed} failed")
    print(
        f"identification wall time: mean {result['wall_s']['mean']:.1f} s, "
        f"max {result['wall_s']['max']:.1f} s; results in {out}"
    )
    return result


if __name__ == "__main__":
    main()
