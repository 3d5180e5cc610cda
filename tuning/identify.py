"""Identify the robot and its slips from a logged run: the scenario the tuner then tunes for.

    python -m tuning.identify run.csv --out id/               # a CSV log
    python -m tuning.identify run_bag/ --pose-topic /mocap    # a ROS 2 bag (or a ROS 1 .bag)
    python -m tuning.identify run.csv --knots 21 --out id/    # slips as a 21-knot profile
    python -m tuning.optimize --scenario id/identified.json   # then tune for what was found

Fits leaves of a base scenario (default: the paper's robot and target, with no slip or
disturbance known) to the log by least squares through the plant, driven by the logged
torques (wmrjax.identify: windows of free initial states, RK4, scipy's trust-region
solver, the Jacobian by JAX). Writes identified.json (the true robot as "robot" with
"robot_stderr", the slip model found, every entry with its standard error, residuals,
2 s open-loop prediction errors) and identification.png (logged against replayed pose and
wheel speeds) to --out.
"""

import argparse
import datetime
import json
import sys
from pathlib import Path

import jax
import numpy as np

from tuning.outputs import write_json
from wmrjax.compile_cache import add_compile_cache_flag, enable_compile_cache
from wmrjax.identify import (
    DEFAULT_LEAVES,
    KNOT_LEAVES,
    STATE,
    TORQUE_CURVATURE,
    Identification,
    guess_scenario,
    identify,
    knotted,
    prediction_error,
)
from wmrjax.logs import LogNoise, RobotLog, read_bag, read_csv
from wmrjax.plants import PLANTS
from wmrjax.scenario_file import load_scenario

PREDICTION_HORIZON = 2.0  # s, of the open-loop predictions reported
LOG_HELP = """\
the log (docs/robot.md): a CSV file with a header naming at least
t,x,y,theta,wheel_speed_r,wheel_speed_l,torque_r,torque_l (s, m, m, rad, rad/s, rad/s, N·m,
N·m; the pose of the axle midpoint from motion capture or localisation, not odometry), or a
ROS bag (a ROS 2 bag directory, .db3 or .mcap, or a ROS 1 .bag) with nav_msgs/Odometry or
geometry_msgs/PoseStamped and sensor_msgs/JointState"""


def read_log(path: str, args) -> RobotLog:
    """A CSV file by its suffix, anything else as a bag."""
    if path.lower().endswith(".csv"):
        return read_csv(path)
    return read_bag(
        path,
        pose_topic=args.pose_topic,
        joint_topic=args.joint_topic,
        right_joint=args.right_joint,
        left_joint=args.left_joint,
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tuning.identify",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help=LOG_HELP)
    p.add_argument(
        "--base",
        metavar="FILE",
        help="the scenario before identification, a JSON file (wmrjax.scenario_file); "
        "its fitted leaves are the starting point (default: the paper's robot and target, "
        "no slip or disturbance known)",
    )
    p.add_argument(
        "--params",
        help="comma-separated leaves to fit, e.g. robot.m_g,slip.amp (default: "
        f"{','.join(DEFAULT_LEAVES)}; with --knots slip.knots in place of the slip "
        "sinusoids'); I_D and m_W are not identifiable apart from I_G and I_W "
        "(docs/robot.md)",
    )
    p.add_argument(
        "--knots",
        type=int,
        metavar="COUNT",
        help="fit the slips as COUNT knots over the log (wmrjax.with_knots) instead of sinusoids",
    )
    p.add_argument(
        "--knot-step", type=float, metavar="S", help="s between knots (default: log / (COUNT-1))"
    )
    p.add_argument(
        "--plant",
        default="paper",
        choices=tuple(PLANTS),
        help="the model's dynamics (default: %(default)s)",
    )
    p.add_argument(
        "--window", type=float, default=0.5, help="s, each free-start window (default: %(default)s)"
    )
    p.add_argument(
        "--substeps",
        type=int,
        default=2,
        help="RK4 steps per sample interval (default: %(default)s)",
    )
    p.add_argument(
        "--torque-curvature",
        type=float,
        default=TORQUE_CURVATURE,
        help="N·m: windows whose logged torque has a larger second difference are left out "
        "(torques faster than the samples; default %(default)s)",
    )
    p.add_argument(
        "--max-evaluations",
        type=int,
        default=100,
        help="of the residuals, for the solver (default: %(default)s)",
    )
    noise = LogNoise()
    p.add_argument(
        "--pose-noise",
        type=float,
        default=noise.pose_m,
        help="m, std of x and y (default: %(default)s)",
    )
    p.add_argument(
        "--heading-noise",
        type=float,
        default=noise.heading_rad,
        help="rad, std of θ (default: %(default)s)",
    )
    p.add_argument(
        "--wheel-speed-noise",
        type=float,
        default=noise.wheel_speed_rel,
        help="relative std of each wheel speed (default: %(default)s)",
    )
    p.add_argument("--pose-topic", help="bag: the pose topic (default: the one of its type)")
    p.add_argument("--joint-topic", help="bag: the JointState topic (default: the one)")
    p.add_argument(
        "--right-joint", default="wheel_right_joint", help="bag: joint name (default: %(default)s)"
    )
    p.add_argument(
        "--left-joint", default="wheel_left_joint", help="bag: joint name (default: %(default)s)"
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG")
    add_compile_cache_flag(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default: a fresh one)")
    return p


def plot_replay(path: Path, fit: Identification) -> None:
    """Logged (dots) against replayed (lines) pose and wheel speeds over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = ("m", "m", "rad", "rad/s", "rad/s")
    fig, axes = plt.subplots(len(STATE), 1, figsize=(10, 11), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, STATE, strict=True)):
        ax.plot(fit.replay_t, fit.measured[:, i], ".", ms=2, color="0.5", label="logged")
        gaps = np.flatnonzero(np.diff(fit.replay_t) > 1.5 * np.median(np.diff(fit.replay_t)))
        for part in np.split(np.arange(len(fit.replay_t)), gaps + 1):
            ax.plot(fit.replay_t[part], fit.replay[part, i], "C0", lw=1)
        ax.set_ylabel(f"{name} ({units[i]})")
    axes[0].plot([], [], "C0", label="replayed by the identified model")
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _table(fit: Identification) -> str:
    lines = [f"{'entry':22s} {'estimate':>12s} {'std error':>12s}"]
    for name, value, error, ok in zip(
        fit.names, fit.estimate, fit.stderr, fit.identifiable, strict=True
    ):
        stated = f"{error:12.4g}" if ok else "  not identifiable"
        lines.append(f"{name:22s} {value:12.6g} {stated}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.knots is not None and args.knots < 2:
        parser.error(f"--knots needs at least 2 knots, got {args.knots}")
    if args.knot_step is not None and args.knots is None:
        parser.error("--knot-step needs --knots")
    if args.knots and args.params and "slip.knots" not in args.params.split(","):
        parser.error("--knots replaces the slip sinusoids by knots: --params needs slip.knots")
    jax.config.update("jax_enable_x64", True)
    if args.compile_cache:
        enable_compile_cache()
    out = Path(args.out or f"wmrjax-runs/identify-{datetime.datetime.now():%Y%m%d-%H%M%S}")
    try:
        log = read_log(args.log, args)
        base = load_scenario(args.base) if args.base else guess_scenario()
        if args.knots:
            base = knotted(base, log, args.knots, args.knot_step)
        if args.params:
            leaves = tuple(args.params.split(","))
        else:
            leaves = KNOT_LEAVES if args.knots else DEFAULT_LEAVES
        noise = LogNoise(args.pose_noise, args.heading_noise, args.wheel_speed_noise, 0.0)
        plant = PLANTS[args.plant]
        fit = identify(
            log,
            base,
            leaves,
            plant=plant,
            noise=noise,
            window=args.window,
            substeps=args.substeps,
            torque_curvature=args.torque_curvature,
            max_evaluations=args.max_evaluations,
        )
    except (ValueError, OSError, ImportError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    options = dict(plant=plant, substeps=args.substeps, torque_curvature=args.torque_curvature)
    try:
        prediction = {
            "horizon_s": PREDICTION_HORIZON,
            "base_m": prediction_error(base, log, horizon=PREDICTION_HORIZON, **options),
            "identified_m": prediction_error(
                fit.scenario, log, horizon=PREDICTION_HORIZON, **options
            ),
        }
    except ValueError as exc:  # a log too short, or too fast, for 2 s segments
        print(f"no {PREDICTION_HORIZON} s prediction errors: {exc}", file=sys.stderr)
        prediction = None
    out.mkdir(parents=True, exist_ok=True)
    result = {**fit.to_dict(), "prediction": prediction, "log": str(args.log), "plant": args.plant}
    write_json(out / "identified.json", result)
    if args.plots:
        plot_replay(out / "identification.png", fit)
    print(_table(fit))
    print(
        f"{fit.windows} windows of {args.window} s ({fit.windows_left_out} left out), "
        f"{fit.evaluations} evaluations, {fit.wall_s:.1f} s: {fit.solver}"
    )
    print("residual RMS / noise: " + json.dumps(result["residual_rms_over_noise"]))
    if prediction:
        print(
            f"2 s open-loop prediction, RMS position error: base {prediction['base_m']:.4f} m, "
            f"identified {prediction['identified_m']:.4f} m"
        )
    if not fit.converged:
        print("WARNING: the solver stopped at --max-evaluations: not converged", file=sys.stderr)
    if fit.at_bound.any():
        bounded = [n for n, b in zip(fit.names, fit.at_bound, strict=True) if b]
        print(f"WARNING: on their box, standard errors do not hold: {bounded}", file=sys.stderr)
    print(f"wrote {out / 'identified.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
