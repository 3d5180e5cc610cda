"""Co-tuning on a simulated real robot: deploy, log, identify, re-tune, repeat.

    python -m experiments.cotune [--deployments 5] [--iterations 30] [--out DIR] [--quiet]

The "real robot" is a scenario the tuner never sees: the Lagrangian plant, a true robot
1.3× as heavy as the nominal model, slips from a 21-knot profile (one knot a second,
outside the sinusoid family; seeded, --slip-seed), the paper's disturbance and target,
and a controller model at 80 % of the nominal robot. It runs at --dt (default 0.25 ms,
a converged step). Each deployment runs the current gains on it, logs the run at 100 Hz
with `wmrjax.LogNoise()` (1 cm, 0.01 rad, 1 %, 0.01 N·m), identifies it
(`wmrjax.identify`: m_G, I_G, I_W, a 21-knot slip profile on the same grid, the
disturbance's bias and
amplitude, with the Lagrangian plant as the model), and re-tunes from the deployed gains
for what was found (`tuning.run.tune` with --scenario). Deployment 1 runs Gains.paper().
An identification whose verdict fails (`wmrjax.verdict`) is not tuned for: a WARNING
names its causes, the deployment's gains are kept for the next, and cotune exits 4.

Compared on the real robot: Gains.paper(), the default tuner's gains (tuned on the guessed
distribution, `python -m tuning.optimize`; --default-gains to reuse a run's), and an
oracle tuned for the real robot itself with the co-tuning's total iterations. Writes
cotune.json, cotune.png and the last gains in every export format to --out.
"""

import json
import time
from pathlib import Path

from experiments.common import after_run, checked_out, make_parser, start_jax
from tuning.cli import (
    DONE,
    FAILED_IDENTIFICATION,
    add_out_flags,
    add_quiet_flag,
    params_from_flag,
    progress,
    warn,
)
from wmrjax._infra.compile_cache import add_compile_cache_flag
from wmrjax.io.export import FILE_NAMES

KNOT_COUNT, KNOT_STEP = 21, 1.0  # the real robot's slips: a knot every second over 20 s
FIT_KNOTS, FIT_STEP = KNOT_COUNT, KNOT_STEP  # the identification fits the same family
METRICS = ("tracking_error", "transient_error", "rms_torque", "peak_torque", "diverged")
ERROR_START, SETTLE = 3.0, 10.0  # s: tracking under slip, and max ‖e‖ (or from t_final/2)
WRITES = (  # what a run writes in --out, its tuning runs' directories included
    "real_robot.json",
    "cotune.json",
    "cotune.png",
    *FILE_NAMES.values(),
    "deployment_*/identified.json",
    "deployment_*/tune/*",
    "default_tuner/*",
    "oracle/*",
)


def build_parser():
    """The command line of `python -m experiments.cotune`."""
    parser = make_parser("python -m experiments.cotune", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add("--deployments", type=int, default=5, help="deployments, the first with Gains.paper()")
    add("--iterations", type=int, default=30, help="gradient steps of each re-tune")
    add("--batch-size", type=int, default=4, help="of each re-tune")
    add("--pool-size", type=int, default=8, help="of each re-tune")
    add("--t-final", type=float, default=20.0, help="s, every rollout's horizon")
    add("--dt", type=float, default=2.5e-4, help="s, the real robot's RK4 step")
    add("--slip-seed", type=int, default=3, help="seed of the real robot's slip knots")
    add("--default-gains", help="gains.json of a default tuner run; none: run one here")
    add_out_flags(parser, "./wmrjax-runs/cotune-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    return parser


def real_robot(seed: int):
    """The simulated real robot's scenario (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    from wmrjax import paper_scenario, with_knots
    from wmrjax.identification.leaves import guess_scenario

    paper = paper_scenario()
    low = jax.random.uniform(jax.random.PRNGKey(seed), (KNOT_COUNT, 3), minval=-1.0, maxval=1.0)
    values = low * jnp.array([[1.5, 1.5, 0.5]])  # m/s: longitudinal, and lateral
    values = values.at[:3].set(0.0)  # no slip for the first two seconds, as in the paper
    quiet = guess_scenario()._replace(disturbance=paper.disturbance)
    real = with_knots(quiet, KNOT_COUNT, KNOT_STEP, values)
    return real._replace(robot=real.robot.scaled_inertia(1.3))


def deploy(gains, real, args):
    """(metrics, trajectory) of the gains on the real robot."""
    import numpy as np

    from tuning.evaluation import user_metrics
    from wmrjax import CostConfig, simulate, tracking_cost

    options = dict(plant="lagrangian", dt=args.dt, t_final=args.t_final)
    cost = CostConfig(error_start=ERROR_START, settle=min(SETTLE, args.t_final / 2))
    costs = tracking_cost(gains, real, cost, **options)
    metrics = {k: float(np.asarray(v)) for k, v in user_metrics(costs).items() if k in METRICS}
    return metrics, simulate(gains, real, **options)


def retune(scenario_file: Path, gains_file: Path | None, iterations: int, out: Path, args):
    """The gains of a tuner run for the scenario in scenario_file (Lagrangian plant)."""
    from tuning.config import TuneConfig
    from tuning.preflight import controller_of
    from tuning.run import tune
    from wmrjax import Gains

    config = TuneConfig.of(
        scenario=str(scenario_file),
        plant="lagrangian",
        iterations=iterations,
        batch_size=args.batch_size,
        pool_size=args.pool_size,
        heldout_size=4,
        t_final=args.t_final,
        init_gains=None if gains_file is None else str(gains_file),
        plots=False,
        out=str(out),
    )
    params0 = None if gains_file is None else Gains.load(gains_file)
    tune(config, controller_of(config.checked()), params0)
    return Gains.load(out / "gains.json")


def identified(log, out: Path):
    """Identify the log into out/identified.json; returns (that file, the `Identification`)."""
    from tuning.outputs import write_json
    from wmrjax.identification.identify import identify
    from wmrjax.identification.leaves import KNOT_LEAVES, guess_scenario, knotted
    from wmrjax.model.plants import LagrangianPlant

    base = knotted(guess_scenario(), log, FIT_KNOTS, FIT_STEP)
    fit = identify(log, base, KNOT_LEAVES, plant=LagrangianPlant())
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "identified.json", fit.to_dict())
    print(
        f"  identified in {fit.wall_s:.1f} s ({fit.evaluations} evaluations): "
        f"m_G {fit.scenario.robot.m_g:.3f} kg, residual RMS / noise "
        f"{json.dumps([round(x, 2) for x in fit.residual_rms_sigma.tolist()])}",
        flush=True,
    )
    return out / "identified.json", fit


def plot(path: Path, result: dict) -> None:
    """Tracking under slip on the real robot per deployment, with the references."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    rows = result["deployments"]
    ax.plot(
        [r["deployment"] for r in rows],
        [r["metrics"]["tracking_error"] for r in rows],
        "o-",
        label="co-tuning",
    )
    styles = {"Gains.paper()": ("k", "--"), "default tuner": ("C1", ":"), "oracle": ("C2", "-.")}
    for name, entry in result["references"].items():
        color, line = styles[name]
        ax.axhline(entry["metrics"]["tracking_error"], color=color, ls=line, label=name)
    ax.set_xlabel("deployment")
    ax.set_ylabel("∫‖e‖²dt after 3 s on the real robot (m²·s)")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    """Run the loop and the references; returns what cotune.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.deployments < 1 or args.iterations < 1:
        parser.error("--deployments and --iterations must be >= 1")
    if not args.t_final > ERROR_START:
        parser.error(f"--t-final must be > {ERROR_START:g} s: tracking under slip counts from then")
    start_jax(args.compile_cache)
    from tuning.config import TuneConfig
    from tuning.outputs import write_json
    from tuning.preflight import controller_of
    from tuning.run import tune
    from wmrjax import Gains, Robust
    from wmrjax.identification.verdict import verdict
    from wmrjax.io.export import FORMATS, export_all
    from wmrjax.io.scenario_file import save_scenario
    from wmrjax.io.simulated_log import log_from_trajectory

    default = None
    if args.default_gains:
        default = params_from_flag(parser, Robust(), args.default_gains, "--default-gains")
    out = checked_out(parser, args, "cotune", WRITES)
    started = time.perf_counter()
    real = real_robot(args.slip_seed)
    save_scenario(real, out / "real_robot.json")

    # the steps: each deployment (run, identification, re-tune), the default tuner, the oracle
    steps = args.deployments + 1 + (1 if default is None else 0)
    with progress(steps, "steps", quiet=args.quiet, unit="step") as bar:
        gains, gains_file, rows = Gains.paper(), None, []
        for deployment in range(1, args.deployments + 1):
            bar.set_postfix_str(f"deployment {deployment}")
            metrics, trajectory = deploy(gains, real, args)
            rows.append({"deployment": deployment, "gains": gains.to_dict(), "metrics": metrics})
            bar.write(f"deployment {deployment}: {json.dumps(metrics)}")
            if deployment < args.deployments:
                step = out / f"deployment_{deployment}"
                log = log_from_trajectory(trajectory, seed=deployment)
                scenario_file, fit = identified(log, step)
                rows[-1]["identified_robot"] = {"m_g": float(fit.scenario.robot.m_g)}
                causes = verdict(fit).causes
                rows[-1]["identification_causes"] = list(causes)
                if causes:  # no tuning for a robot the fit cannot stand behind
                    warn(
                        f"deployment {deployment}: failed identification ({'; '.join(causes)})"
                        ": its gains are kept for the next deployment, and cotune exits 4"
                    )
                else:
                    gains = retune(scenario_file, gains_file, args.iterations, step / "tune", args)
                    gains_file = step / "tune" / "gains.json"
            bar.update()
        if default is None:
            bar.set_postfix_str("default tuner")
            config = TuneConfig.of(plots=False, out=str(out / "default_tuner"))
            tune(config, controller_of(config.checked()))
            default = Gains.load(out / "default_tuner" / "gains.json")
            bar.update()
        total = args.iterations * max(args.deployments - 1, 1)
        bar.set_postfix_str("oracle")
        oracle = retune(out / "real_robot.json", None, total, out / "oracle", args)
        bar.update()
    references = {
        "Gains.paper()": {"gains": Gains.paper().to_dict()},
        "default tuner": {"gains": default.to_dict()},
        "oracle": {"gains": oracle.to_dict(), "iterations": total},
    }
    for name, entry in references.items():
        entry["metrics"] = deploy(Gains.from_dict(entry["gains"]), real, args)[0]
        print(f"{name}: {json.dumps(entry['metrics'])}", flush=True)

    paper = references["Gains.paper()"]["metrics"]
    best_possible = paper["tracking_error"] - references["oracle"]["metrics"]["tracking_error"]
    for row in rows:
        gained = paper["tracking_error"] - row["metrics"]["tracking_error"]
        row["share_of_oracle_improvement"] = gained / best_possible if best_possible else None
        row["rms_torque_vs_paper"] = row["metrics"]["rms_torque"] / paper["rms_torque"] - 1
    result = {
        "settings": vars(args),
        "deployments": rows,
        "references": references,
        "wall_time_s": time.perf_counter() - started,
    }
    write_json(out / "cotune.json", result)
    for row in rows:
        print(
            f"deployment {row['deployment']}: tracking {row['metrics']['tracking_error']:.5f} "
            f"m²·s, {100 * (row['share_of_oracle_improvement'] or 0):.0f} % of the oracle's "
            f"improvement, RMS torque {100 * row['rms_torque_vs_paper']:+.1f} % vs Gains.paper()"
        )
    print(f"done in {result['wall_time_s']:.0f} s; results in {out}", flush=True)
    after_run("the export", export_all, rows[-1]["gains"], out, FORMATS, header="co-tuned")
    after_run("the plot cotune.png", plot, out / "cotune.png", result)
    return result


if __name__ == "__main__":
    failed = any(row.get("identification_causes") for row in main()["deployments"])
    raise SystemExit(FAILED_IDENTIFICATION if failed else DONE)
