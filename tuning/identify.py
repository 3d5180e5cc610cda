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
2 s open-loop prediction errors, the verdict) and identification.png (logged against
replayed pose and wheel speeds) to --out.

The identified scenario's task is the log's: its target (target_x, target_y, and its
velocity target_vx, target_vy where logged) fitted as the scenario's target form, a
WARNING where that form cannot hold it, and the robot's
first logged pose; a log without a target keeps the base's task, and says so. Its
controller model (scenario.estimate) is the identified robot, or the base's with
--keep-base-estimate; identified.json's "task" says which.

The verdict: a fit fails where its residuals are above 1.5 noise levels on a channel,
where its 2 s prediction error is not at most half the base's (unless the base already
explains the log), where an identifiable entry ends on its box, where two local solves
fit equally well with dynamics more than 5 % apart (the log does not determine the
robot), where the held-out windows' residuals are far above the fitted ones' (overfit),
where M's entries or B's coefficient have standard errors above 2.5 %, or where the solver
stops at --max-evaluations. The slip and disturbance frequencies are the base's unless
--search, which fits them and their phases from a global search over 0.1–2 rad/s. A
failed fit prints a WARNING for each cause and what to try, writes identified.json marked
failed (tuning.optimize --scenario refuses it unless --accept-failed-identification), and
exits 4.
"""

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from tuning.cli import (
    AFTER_RUN_FAILED,
    DONE,
    EXIT_HELP,
    FAILED_IDENTIFICATION,
    USAGE,
    add_out_flags,
    add_quiet_flag,
    output_dir,
    progress,
    warn,
)
from tuning.outputs import write_json
from wmrjax._infra.compile_cache import add_compile_cache_flag, enable_compile_cache
from wmrjax.identification.identify import check_identify, identify
from wmrjax.identification.leaves import (
    DEFAULT_LEAVES,
    KNOT_LEAVES,
    SEARCH_LEAVES,
    guess_scenario,
    knotted,
)
from wmrjax.identification.noise_level import chosen_noise
from wmrjax.identification.result import Identification
from wmrjax.identification.task import logged_task
from wmrjax.identification.verdict import verdict
from wmrjax.identification.windows import DEFAULT_HOLD, HOLDS, STATE, TORQUE_CURVATURE
from wmrjax.io.csv_log import read_csv
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.ros_bag import read_bag
from wmrjax.io.scenario_file import load_scenario
from wmrjax.registry import PLANTS

WRITES = ("identified.json", "identification.png")  # what a run writes to --out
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
        epilog=EXIT_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG", help=LOG_HELP)
    p.add_argument(
        "--base",
        metavar="FILE",
        help="the scenario before identification, a JSON file (wmrjax.io.scenario_file); "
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
        help="of the residuals, for the solver, per local solve (default: %(default)s)",
    )
    p.add_argument(
        "--search",
        action="store_true",
        help="fit the slip and disturbance frequencies and phases too, from a global search "
        "over 0.1-2 rad/s (wmrjax.identification.search), for a log whose slips are not at "
        "the base's frequencies; slower (minutes), and new: docs/identification.md",
    )
    p.add_argument(
        "--starts",
        type=int,
        help="local solves, from the search's best starts (the second with the robot "
        "doubled where the search finds one): two that fit equally well with other "
        "dynamics fail the verdict (default: 2 with --search, else 1)",
    )
    p.add_argument(
        "--hold-out",
        type=int,
        default=5,
        metavar="K",
        help="every K-th window is held out of the local solves and judged on after "
        "(0: none; default: %(default)s)",
    )
    p.add_argument(
        "--pose-noise",
        type=float,
        help="m, std of x and y (default: read off the log, wmrjax.identification.noise_level)",
    )
    p.add_argument("--heading-noise", type=float, help="rad, std of θ (default: read off the log)")
    p.add_argument(
        "--wheel-speed-noise",
        type=float,
        help="relative std of each wheel speed (default: read off the log)",
    )
    p.add_argument(
        "--torque-hold",
        choices=HOLDS,
        default=DEFAULT_HOLD,
        help="the torque between logged samples: zoh, held until the next (a digital "
        "controller logged at its rate), or linear between samples (default: %(default)s)",
    )
    p.add_argument("--pose-topic", help="bag: the pose topic (default: the one of its type)")
    p.add_argument("--joint-topic", help="bag: the JointState topic (default: the one)")
    p.add_argument(
        "--right-joint", default="wheel_right_joint", help="bag: joint name (default: %(default)s)"
    )
    p.add_argument(
        "--left-joint", default="wheel_left_joint", help="bag: joint name (default: %(default)s)"
    )
    p.add_argument(
        "--keep-base-estimate",
        action="store_true",
        help="keep the base's controller model (scenario.estimate) in the identified scenario "
        "(default: the identified robot, the model a controller given the fit would hold)",
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG")
    add_compile_cache_flag(p)
    add_out_flags(p, "a fresh ./wmrjax-runs/identify-<time>")
    add_quiet_flag(p)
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
    """The command line; returns its exit status (`tuning.cli.EXIT_HELP`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.knots is not None and args.knots < 2:
        parser.error(f"--knots needs at least 2 knots, got {args.knots}")
    if args.knot_step is not None and args.knots is None:
        parser.error("--knot-step needs --knots")
    if args.knots and args.params and "slip.knots" not in args.params.split(","):
        parser.error("--knots replaces the slip sinusoids by knots: --params needs slip.knots")
    if (args.starts is not None and args.starts < 1) or args.hold_out < 0:
        parser.error(f"need --starts >= 1 and --hold-out >= 0, got {args.starts}, {args.hold_out}")
    jax.config.update("jax_enable_x64", True)
    if args.compile_cache:
        enable_compile_cache()
    try:  # every setting before the fit: a usage error writes nothing
        log = read_log(args.log, args)
        base = load_scenario(args.base) if args.base else guess_scenario()
        if args.knots:
            base = knotted(base, log, args.knots, args.knot_step)
        if args.params:
            leaves = tuple(args.params.split(","))
        elif args.knots:
            leaves = KNOT_LEAVES
        else:
            leaves = SEARCH_LEAVES if args.search else DEFAULT_LEAVES
        noise, noise_record = chosen_noise(
            log,
            pose_m=args.pose_noise,
            heading_rad=args.heading_noise,
            wheel_speed_rel=args.wheel_speed_noise,
        )
        settings = dict(
            noise=noise,
            hold=args.torque_hold,
            window=args.window,
            substeps=args.substeps,
            torque_curvature=args.torque_curvature,
            max_evaluations=args.max_evaluations,
        )
        check_identify(log, base, leaves, **settings)
        out = output_dir(args.out, "identify", WRITES, overwrite=args.overwrite)
    except (ValueError, OSError, ImportError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)  # as parser.error, returned
        return USAGE
    # no time left to show: a limit only
    limit = f"solver evaluations (at most {args.max_evaluations} per local solve)"
    evaluations = progress(None, limit, quiet=args.quiet, unit="eval")
    with evaluations:

        def show(cost: float) -> None:
            evaluations.set_postfix_str(f"cost {cost:.6g}", refresh=False)
            evaluations.update(1)

        fit = identify(
            log,
            base,
            leaves,
            plant=PLANTS[args.plant],
            on_evaluation=show,
            search=args.search,
            starts=args.starts,
            hold_out=args.hold_out,
            **settings,
        )
    scenario, task = logged_task(fit.scenario, log, keep_estimate=args.keep_base_estimate)
    fit = dataclasses.replace(fit, scenario=scenario)  # the task: the log's, the model: the fit's
    judged = verdict(fit)
    result = {**fit.to_dict(), "task": task.to_dict(), "log": str(args.log), "plant": args.plant}
    result["noise"] = noise_record
    write_json(out / "identified.json", result)
    _report(fit, judged, args.window)
    print(_noise_report(noise_record))
    for line in task.notes:
        print(f"task: {line}")
    for line in task.warnings:
        warn(line)
    print(f"wrote {out / 'identified.json'}")
    status = DONE
    if args.plots:
        try:
            plot_replay(out / "identification.png", fit)
        except Exception as exc:  # the result is written: a plot never loses it
            warn(
                f"identification.png failed ({type(exc).__name__}: {exc}); identified.json "
                "is written"
            )
            status = AFTER_RUN_FAILED
    if judged.failed:
        for cause in judged.causes:
            warn(f"failed identification: {cause}")
        warn(f"what to try, by cause: {judged.advice}")
        warn(
            "identified.json is marked failed: tuning.optimize --scenario refuses it unless "
            "--accept-failed-identification"
        )
        return FAILED_IDENTIFICATION
    return status


def _noise_report(record: dict) -> str:
    """The noise levels used, where each came from, and the log's own, on one line."""
    used = ", ".join(f"{n} {v:.4g} ({record['source'][n]})" for n, v in record["used"].items())
    logs = record["from_log"]
    own = "not readable" if logs is None else ", ".join(f"{n} {v:.4g}" for n, v in logs.items())
    return f"noise levels used: {used}; read off the log: {own}"


def _report(fit: Identification, judged, window: float) -> None:
    """The table, the counts, the residuals, the predictions and the verdict, on stdout."""
    print(_table(fit))
    print(
        f"{fit.windows} windows of {window} s ({fit.windows_left_out} left out, "
        f"{fit.gaps_bridged} gaps bridged), {fit.samples} samples ({fit.samples_left_out} "
        f"left out), torque {fit.torque_hold}, {fit.evaluations} evaluations, "
        f"{fit.wall_s:.1f} s: {fit.solver}"
    )
    over_noise = dict(zip(STATE, np.round(fit.residual_rms_sigma, 4).tolist(), strict=True))
    print("residual RMS / noise: " + json.dumps(over_noise))
    print(f"slip model: {fit.slip_model}")
    for start in fit.starts:
        dynamics = ", ".join(f"{v:.4g}" for v in start.dynamics)
        print(f"local solve from {start.label}: cost {start.cost:.6g}, dynamics {dynamics}")
    if fit.held_out_rms_sigma is not None:
        held = dict(zip(STATE, np.round(fit.held_out_rms_sigma, 4).tolist(), strict=True))
        print("held-out windows' residual RMS / noise: " + json.dumps(held))
    if fit.prediction:
        print(
            f"{fit.prediction.horizon_s:g} s open-loop prediction, RMS position error: base "
            f"{fit.prediction.base_m:.4f} m, identified {fit.prediction.identified_m:.4f} m"
        )
    for note in judged.notes:
        print(f"note: {note}")
    print(f"verdict: {'FAILED' if judged.failed else 'passed'}")


if __name__ == "__main__":
    raise SystemExit(main())
