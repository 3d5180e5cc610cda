"""A family of logs unlike `experiments.identification`'s, and how `tuning.identify` does on it.

    python -m experiments.unlike_logs --set dev [--count 12] [--identify-args "..."] [--out DIR]

Each log comes from a `LogSpec` drawn from a seed (`family`): either plant, a robot 0.7–1.3×
the nominal masses and inertias, slips on all three channels and a disturbance at random
frequencies, phases, amplitudes and biases, a weaving, figure-eight or circle-like target
from an initial pose off the origin, 50–200 Hz, 1–2 cm / 0.01–0.02 rad / 1–2 % noise, the
torque sampled from the continuous loop or held by a digital controller, a clock that may
start at an offset, and 0–3 % of the rows dropped (`make_log`). Every log is written as a
CSV (docs/robot.md), identified by `python -m tuning.identify LOG --plant PLANT --quiet
--no-plots` (a subprocess, told the log's plant; more flags with --identify-args), and
compared with its truth: M's entries and B's coefficient
(`wmrjax.identification.dynamics.DYNAMICS`), their relative errors and whether ±1.96
standard errors cover them, the residuals over noise, the verdict, the exit status and the
wall time. Writes unlike_logs.json, unlike_logs.md, logs/ and runs/ to --out.

The split, fixed before any result was seen (`SPLITS`): the development set is
`family(12, seed=1)`, the test set `family(12, seed=2)`. Settings (of the identification
or of this family) are chosen on the development set only; nobody chooses anything on the
test set, whose table is reported once, at the end, by the lead (docs/identification.md).

The truth is simulated by the library at dt = 1 ms: `wmrjax.simulate` (the robust
controller, Gains.paper(), RK4) for a sampled torque; for a held one, that run's torque
taken every 1/control_rate s and held between updates drives the library's plant open
loop from the same start (`held_replay`: the robot then leaves the loop's path, but the
log is exactly the plant under the torques logged).
"""

import argparse
import dataclasses
import functools
import json
import math
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np

from experiments.common import checked_out, make_parser, start_jax
from tuning.cli import add_out_flags, add_quiet_flag, progress

SPLITS = {"dev": 1, "test": 2}  # the seed of each set; nobody chooses settings on "test"
SET_SIZE = 12  # logs per set
DT = 1e-3  # s, the simulator's step
T_FINAL = 20.0  # s, each logged run
SLIP_ON = 2.0  # s, the slips start here (the paper's onset)
RIGHT = 0.05  # relative error of each of M's entries and B's coefficient for a right robot
COVER = 1.96  # standard errors: a 95 % interval
FAILED_EXIT = 4  # tuning.identify's status for a failed verdict
WRITES = ("unlike_logs.json", "unlike_logs.md", "logs/*", "runs/*/*")  # what a run writes


@dataclasses.dataclass(frozen=True)
class LogSpec:
    """One log of the family: everything `make_log` needs, plain numbers.

    Attributes:
        name: the log's name (file stem).
        plant: "paper" or "lagrangian", the true plant.
        scale: the true robot's masses and inertias over the nominal's.
        slip_bias, slip_amp: (3,) m/s, (γ̇_R, γ̇_L, η̇); slip_freq: (3,) rad/s;
            slip_phase: (3,) rad. The slips start at `SLIP_ON` s.
        dist_bias, dist_amp: (2,) N·m; dist_freq: (2,) rad/s; dist_phase: (2,) rad.
        target: "weave", "eight" or "circle" (what the next five fields draw).
        target_p0, target_vel, target_amp: (2,) m, m/s, m; target_freq: (2,) rad/s;
            target_phase: (2,) rad; as `wmrjax.Target`.
        pose0: (3,) (x m, y m, θ rad), the initial pose.
        rate: Hz, the logging rate (1/rate a whole number of ms).
        pose_noise: m; heading_noise: rad; wheel_speed_noise: relative (`LogNoise`).
        control_rate: Hz, a digital controller whose torque is held between its updates;
            None: the torque of the continuous loop, sampled.
        clock_offset: s, the log's t at the run's start.
        dropped: the fraction of rows dropped (never the first or the last).
        seed: of the noise and the dropped rows.
        t_final: s, the run's length.
        torque_step: N·m, the torques' resolution (`LogNoise.torque_step`).
    """

    name: str
    plant: str
    scale: float
    slip_bias: tuple
    slip_amp: tuple
    slip_freq: tuple
    slip_phase: tuple
    dist_bias: tuple
    dist_amp: tuple
    dist_freq: tuple
    dist_phase: tuple
    target: str
    target_p0: tuple
    target_vel: tuple
    target_amp: tuple
    target_freq: tuple
    target_phase: tuple
    pose0: tuple
    rate: float
    pose_noise: float
    heading_noise: float
    wheel_speed_noise: float
    control_rate: float | None
    clock_offset: float
    dropped: float
    seed: int
    t_final: float = T_FINAL
    torque_step: float = 0.01


class Truth(NamedTuple):
    """What a log was made from.

    Attributes:
        scenario: the true `wmrjax.Scenario` (robot, slips, disturbance, target, pose0).
        plant: the true plant's name.
        values: the truth of each quantity `experiments.identification.truths` reports
            (`DYNAMICS` among them), against `guess_scenario()` as the base.
    """

    scenario: object
    plant: str
    values: dict


def draw_spec(seed: int, index: int) -> LogSpec:
    """Spec `index` of `family(n, seed)`: its own generator, np.random.default_rng((seed,
    index)), so a family's first k specs are family(k, seed)."""
    rng = np.random.default_rng((seed, index))

    def uniform(low, high, n=None):
        values = rng.uniform(low, high, n)
        return float(values) if n is None else tuple(float(v) for v in values)

    def signed(low, high, n):
        return tuple(
            s * m for s, m in zip(rng.choice((-1.0, 1.0), n), uniform(low, high, n), strict=True)
        )

    plant = str(rng.choice(("paper", "lagrangian")))
    scale = uniform(0.7, 1.3)
    slip_amp = (*uniform(0.5, 2.0, 2), uniform(0.1, 0.5))  # the paper's: 2, 1.5, 0
    slip_bias = (*signed(0.0, 0.5, 2), *signed(0.2, 0.6, 1))  # the paper's: 0, 0, 0.5
    slip_freq, slip_phase = uniform(0.3, 1.5, 3), uniform(0.0, 2 * math.pi, 3)
    dist = dict(  # the paper's: bias 3, 2.5; amp 1, 1; freq 0.5, 0.4
        dist_bias=uniform(1.0, 4.0, 2),
        dist_amp=uniform(0.5, 1.5, 2),
        dist_freq=uniform(0.2, 1.2, 2),
        dist_phase=uniform(0.0, 2 * math.pi, 2),
    )
    kind = str(rng.choice(("weave", "eight", "circle")))
    target, pose0 = _placed(rng, _draw_target(rng, kind))
    rate = 1000.0 / int(rng.integers(5, 21))  # 200 Hz down to 50 Hz, 1/rate whole ms
    noise = dict(
        pose_noise=uniform(0.01, 0.02),
        heading_noise=uniform(0.01, 0.02),
        wheel_speed_noise=uniform(0.01, 0.02),
    )
    control_rate = None if rng.random() < 0.5 else float(rng.choice((100.0, rate)))
    clock_offset = 0.0 if rng.random() < 0.5 else round(uniform(100.0, 5000.0), 3)
    return LogSpec(
        name=f"s{seed}-{index:02d}",
        plant=plant,
        scale=scale,
        slip_bias=slip_bias,
        slip_amp=slip_amp,
        slip_freq=slip_freq,
        slip_phase=slip_phase,
        **dist,
        target=kind,
        **target,
        pose0=pose0,
        rate=rate,
        **noise,
        control_rate=control_rate,
        clock_offset=clock_offset,
        dropped=uniform(0.0, 0.03),
        seed=int(rng.integers(2**31)),
    )


def _draw_target(rng, kind: str) -> dict:
    """The target's fields for `kind`, as `wmrjax.Target`'s, with p_D(0) = (0, 0)."""
    zero = (0.0, 0.0)
    if kind == "weave":  # along x at 0.3–0.6 m/s, a sinusoid on y
        speed, amp, freq = rng.uniform(0.3, 0.6), rng.uniform(0.5, 1.5), rng.uniform(0.3, 0.8)
        fields = dict(p0=zero, vel=(speed, 0.0), amp=(0.0, amp), freq=(0.0, freq), phase=zero)
    elif kind == "eight":  # p0 + (A sin ωt, B sin 2ωt)
        omega = 2 * math.pi / rng.uniform(15.0, 30.0)
        size = (rng.uniform(1.5, 2.5), rng.uniform(0.7, 1.3))
        fields = dict(p0=zero, vel=zero, amp=size, freq=(omega, 2 * omega), phase=zero)
    else:  # an ellipse, either way round, from its point (+R, 0) off its centre
        radius, squash = rng.uniform(1.0, 2.0), rng.uniform(0.7, 1.3)
        omega = float(rng.choice((-1.0, 1.0)) * rng.uniform(0.2, 0.5))
        fields = dict(
            p0=(-radius, 0.0),
            vel=zero,
            amp=(radius, radius * squash),
            freq=(omega, omega),
            phase=(math.pi / 2, 0.0),
        )
    return {k: np.array(v, np.float64) for k, v in fields.items()}


def _placed(rng, target: dict) -> tuple[dict, tuple]:
    """(the target's fields, moved, and the initial pose): the robot anywhere in ±3 m,
    heading within 0.5 rad of the target's initial velocity, the target 2–3 m ahead of it
    (within 0.4 rad)."""
    velocity = target["vel"] + target["amp"] * target["freq"] * np.cos(target["phase"])
    heading = math.atan2(velocity[1], velocity[0]) + rng.uniform(-0.5, 0.5)
    position = rng.uniform(-3.0, 3.0, 2)
    distance, bearing = rng.uniform(2.0, 3.0), heading + rng.uniform(-0.4, 0.4)
    start = position + distance * np.array([math.cos(bearing), math.sin(bearing)])
    moved = {**target, "p0": target["p0"] + start}
    fields = {f"target_{k}": tuple(float(x) for x in v) for k, v in moved.items()}
    theta = math.remainder(heading, 2 * math.pi)
    return fields, (float(position[0]), float(position[1]), theta)


def family(n: int, seed: int) -> list[LogSpec]:
    """The first n specs drawn from seed (`draw_spec` of index 0, 1, ...) whose closed loop
    does not diverge (`loop_diverges`): a rule of the generator, fixed before any result."""
    if n < 1:
        raise ValueError(f"a family needs n >= 1 specs, got {n}")
    specs, index = [], 0
    while len(specs) < n:
        spec = draw_spec(seed, index)
        if not loop_diverges(spec):
            specs.append(spec)
        index += 1
    return specs


def loop_diverges(spec: LogSpec) -> bool:
    """Whether the spec's closed loop (`wmrjax.simulate`) diverges before t_final."""
    return bool(np.asarray(_loop(spec).diverged))


def _loop(spec: LogSpec):
    """The continuous closed loop of the spec: the robust controller with Gains.paper()
    on its true scenario and plant, RK4 at `DT`, every step recorded."""
    from wmrjax import Gains, simulate

    return simulate(
        Gains.paper(), true_scenario(spec), plant=spec.plant, dt=DT, t_final=spec.t_final
    )


def true_scenario(spec: LogSpec):
    """The `wmrjax.Scenario` the spec's log is made from; the controller's model is the
    paper's (80 % of the nominal robot)."""
    from wmrjax import Sinusoid, SlipProfile, Target, paper_scenario
    from wmrjax.model.scenario import float_array

    paper = paper_scenario()
    return paper._replace(
        slip=SlipProfile(
            bias=float_array(spec.slip_bias),
            amp=float_array(spec.slip_amp),
            freq=float_array(spec.slip_freq),
            phase=float_array(spec.slip_phase),
            t_on=float_array(SLIP_ON),
            t_off=float_array(math.inf),
            ramp=float_array(0.0),
        ),
        disturbance=Sinusoid(
            *map(float_array, (spec.dist_bias, spec.dist_amp, spec.dist_freq, spec.dist_phase))
        ),
        target=Target(
            *map(
                float_array,
                (
                    spec.target_p0,
                    spec.target_vel,
                    spec.target_amp,
                    spec.target_freq,
                    spec.target_phase,
                ),
            )
        ),
        pose0=float_array(spec.pose0),
        robot=paper.robot.scaled_inertia(spec.scale),
    )


class Run(NamedTuple):
    """A simulated run at every step of dt, what `log_from_trajectory` reads.

    Attributes:
        t: (N,) s; pose: (N, 3); wheel_speed: (N, 2) rad/s; torque: (N, 2) N·m, applied
        over [t, t + dt); target: (N, 2) m; diverged: () bool; t_diverged: () s.
    """

    t: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    torque: np.ndarray
    target: np.ndarray
    diverged: bool
    t_diverged: float


def held_replay(loop, scenario, plant: str, control_rate: float) -> Run:
    """The torque of `loop` (a `wmrjax.Trajectory` of the continuous loop at `DT`) taken
    every 1/control_rate s and held until the next update, driving the plant from the
    scenario's pose0 at rest (RK4 at `DT`), open loop: the plant's run under the torque a
    digital controller at control_rate logs. (Fed back instead, the robust controller
    with Gains.paper() is unstable at 50–200 Hz updates: its inner gain Ŷ/κ of about
    150 N·m·s/rad needs a step of about 1 ms.) 1/control_rate must be a whole number of
    `DT` steps."""
    import jax
    import jax.numpy as jnp

    from wmrjax.registry import PLANTS

    per_update = round(1 / (control_rate * DT))
    if abs(per_update * control_rate * DT - 1) > 1e-9:
        raise ValueError(f"1/control_rate ({1 / control_rate} s) must be a whole number of ms")
    t = np.asarray(loop.t)
    held = np.asarray(loop.torque)[(np.arange(t.shape[0]) // per_update) * per_update]
    pose, wheel = jax.device_get(_replay(PLANTS[plant])(scenario, jnp.asarray(held)))
    healthy = bool(np.isfinite(pose).all() and np.isfinite(wheel).all())
    target = np.asarray(loop.target)
    return Run(t, pose, wheel, held, target, not healthy, math.inf if healthy else float(t[-1]))


@functools.cache
def _replay(plant):
    """The jitted open-loop RK4 of `held_replay`: (scenario, torque (N, 2)) -> (pose (N, 3),
    wheel speeds (N, 2)) at the start of each step, torque[i] applied over step i."""
    import jax
    import jax.numpy as jnp

    from wmrjax.model.signals import signals_at

    def replay(scenario, torque):
        def rates(t, pose, wheel, tau):
            return plant(signals_at(scenario, t), pose, wheel, tau, scenario.robot)

        def step(y, inputs):
            i, tau = inputs
            t, (p, w) = i * DT, y
            k1 = rates(t, p, w, tau)
            k2 = rates(t + DT / 2, p + DT / 2 * k1[0], w + DT / 2 * k1[1], tau)
            k3 = rates(t + DT / 2, p + DT / 2 * k2[0], w + DT / 2 * k2[1], tau)
            k4 = rates(t + DT, p + DT * k3[0], w + DT * k3[1], tau)
            p_next = p + DT / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w_next = w + DT / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            return (p_next, w_next), (p, w)

        steps = jnp.arange(torque.shape[0])
        _, (pose, wheel) = jax.lax.scan(step, (scenario.pose0, jnp.zeros(2)), (steps, torque))
        return pose, wheel

    return jax.jit(replay)


def make_log(spec: LogSpec):
    """(the `RobotLog` of the spec's run, its `Truth`). ValueError if the run diverged."""
    from experiments.identification import truths
    from wmrjax import LogNoise, RobotLog, log_from_trajectory
    from wmrjax.identification.leaves import guess_scenario

    scenario = true_scenario(spec)
    run = _loop(spec)
    if spec.control_rate is not None and not bool(run.diverged):
        run = held_replay(run, scenario, spec.plant, spec.control_rate)
    if bool(np.asarray(run.diverged)):
        raise ValueError(f"{spec.name}: the run diverged at t = {float(run.t_diverged)} s")
    noise = LogNoise(spec.pose_noise, spec.heading_noise, spec.wheel_speed_noise, spec.torque_step)
    log = log_from_trajectory(run, rate=spec.rate, noise=noise, seed=spec.seed)
    n = log.t.shape[0]
    drop = round(spec.dropped * n)
    rng = np.random.default_rng((spec.seed, 1))
    kept = np.setdiff1d(np.arange(n), 1 + rng.choice(n - 2, drop, replace=False))
    log = RobotLog.of(
        log.t[kept] + spec.clock_offset,
        log.pose[kept],
        log.wheel_speed[kept],
        log.torque[kept],
        log.target[kept],
    )
    values = truths(scenario, guess_scenario())
    return log, Truth(scenario, spec.plant, values)


def build_parser() -> argparse.ArgumentParser:
    """The command line of `python -m experiments.unlike_logs`."""
    parser = make_parser("python -m experiments.unlike_logs", __doc__.split("\n\n")[2])
    add = parser.add_argument
    add("--set", default="dev", choices=tuple(SPLITS), help="dev (seed 1) or test (seed 2)")
    add("--count", type=int, default=SET_SIZE, help="the set's first COUNT logs")
    add("--jobs", type=int, default=1, help="identifications at once")
    add(
        "--identify-args",
        default="",
        help='more flags for tuning.identify, e.g. "--knots 21" (default: none)',
    )
    add("--timeout", type=float, default=1800.0, help="s, the most one identification may take")
    add(
        "--code",
        type=Path,
        metavar="DIR",
        help="a checkout whose tuning.identify runs (e.g. `git archive HEAD` unpacked: the "
        "figures before a change); default: the installed one",
    )
    add_out_flags(parser, "./wmrjax-runs/unlike_logs-<time>")
    add_quiet_flag(parser)
    return parser


def identify_log(
    csv: Path, out: Path, extra: list[str], timeout: float, code: Path | None = None
) -> dict:
    """Run `python -m tuning.identify` on csv into out: exit status (None: timed out), wall
    time, and its identified.json (None if it wrote none). code: the checkout whose
    tuning.identify runs (on PYTHONPATH, as the working directory); None: this one."""
    command = [sys.executable, "-m", "tuning.identify", str(csv), "--out", str(out)]
    command += ["--quiet", "--no-plots", "--overwrite", *extra]
    started = time.perf_counter()
    try:
        done = subprocess.run(
            command,
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=code,
            env=None if code is None else {**os.environ, "PYTHONPATH": str(code)},
        )
        status, output = done.returncode, done.stdout + done.stderr
    except subprocess.TimeoutExpired as exc:
        status, output = None, f"timed out after {timeout} s\n{exc.stdout or ''}{exc.stderr or ''}"
    wall = time.perf_counter() - started
    (out / "output.txt").write_text(output if isinstance(output, str) else str(output))
    found = out / "identified.json"
    return {
        "exit": status,
        "wall_s": wall,
        "identified": json.loads(found.read_text()) if found.exists() else None,
    }


def judge(truth: dict, run: dict) -> dict:
    """The table's row of one log: truth, estimate, relative error and coverage of each of
    `DYNAMICS`, residuals over noise, verdict, exit status, wall time and the outcome
    ("right", "failed" (exit 4), "wrong robot, exit 0", or "other": any other status)."""
    from wmrjax.identification.dynamics import DYNAMICS

    found = run["identified"] or {}
    estimate, stderr = found.get("dynamics", {}), found.get("dynamics_stderr", {})
    row = {"exit": run["exit"], "wall_s": run["wall_s"], "quantities": {}}
    for name in DYNAMICS:
        value, est, err = truth[name], estimate.get(name), stderr.get(name)
        relative = None if est is None else abs(est - value) / abs(value)
        row["quantities"][name] = {
            "truth": value,
            "estimate": est,
            "relative_error": relative,
            "stderr": err,
            "covered": None if est is None or err is None else abs(est - value) <= COVER * err,
        }
    errors = [q["relative_error"] for q in row["quantities"].values()]
    right = all(e is not None and e <= RIGHT for e in errors)
    row["right"] = right
    row["residual_over_noise"] = found.get("residual_rms_over_noise")
    judged = found.get("verdict") or {}
    row["verdict"] = None if not judged else ("failed" if judged.get("failed") else "passed")
    row["causes"] = judged.get("causes", [])
    if run["exit"] == 0:
        row["outcome"] = "right" if right else "wrong robot, exit 0"
    elif run["exit"] == FAILED_EXIT:
        row["outcome"] = "failed (right robot)" if right else "failed"
    else:
        row["outcome"] = "other"
    return row


def summary(rows: list[dict]) -> dict:
    """Counts over the rows: right (all three within `RIGHT`, whatever the exit), right with
    exit 0, failed with exit 4, wrong robot with exit 0 (the forbidden one), other."""
    return {
        "logs": len(rows),
        "right": sum(r["right"] for r in rows),
        "right_exit_0": sum(r["outcome"] == "right" for r in rows),
        "failed_exit_4": sum(r["exit"] == FAILED_EXIT for r in rows),
        "wrong_robot_exit_0": sum(r["outcome"] == "wrong robot, exit 0" for r in rows),
        "other": sum(r["outcome"] == "other" for r in rows),
        "wall_s": {
            "mean": float(np.mean([r["wall_s"] for r in rows])),
            "max": float(np.max([r["wall_s"] for r in rows])),
        },
    }


def describe(spec: LogSpec) -> str:
    """A short line of what the log is."""
    torque = "sampled" if spec.control_rate is None else f"held {spec.control_rate:g} Hz"
    return (
        f"{spec.plant}, ×{spec.scale:.2f}, {spec.target}, {spec.rate:.4g} Hz, "
        f"{100 * spec.pose_noise:.1f} cm, {torque}, offset {spec.clock_offset:g} s, "
        f"{100 * spec.dropped:.1f} % dropped"
    )


def _percent(value: float | None) -> str:
    """A relative error in per cent, "–" for none."""
    return "–" if value is None else f"{100 * value:.1f} %"


def markdown(rows: list[dict], specs: list[LogSpec], totals: dict, command: str) -> str:
    """The table and the summary as markdown."""
    lines = [
        f"`{command}`",
        "",
        "| log | what | m11 err | m12 err | coriolis err | covered (1.96 σ) | "
        "residual / noise | verdict | exit | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for spec, row in zip(specs, rows, strict=True):
        q = row["quantities"]
        covered = "".join(
            "–" if v["covered"] is None else ("y" if v["covered"] else "n") for v in q.values()
        )
        noise = row["residual_over_noise"]
        spread = "–" if not noise else f"{min(noise.values()):.2f} – {max(noise.values()):.3g}"
        lines.append(
            f"| {spec.name} | {describe(spec)} | "
            + " | ".join(_percent(v["relative_error"]) for v in q.values())
            + f" | {covered} | {spread} | {row['verdict'] or '–'} | "
            f"{row['exit']} | {row['wall_s']:.0f} |"
        )
    lines += [
        "",
        f"right (all three within {100 * RIGHT:g} %): {totals['right']} of {totals['logs']} "
        f"({totals['right_exit_0']} with exit 0); failed with exit 4: "
        f"{totals['failed_exit_4']}; wrong robot with exit 0: {totals['wrong_robot_exit_0']}; "
        f"other: {totals['other']}. Wall time per log: mean {totals['wall_s']['mean']:.0f} s, "
        f"max {totals['wall_s']['max']:.0f} s.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    """Make the set's logs, identify each, judge them; returns what unlike_logs.json holds."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 1 <= args.count:
        parser.error("--count must be >= 1")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    extra = shlex.split(args.identify_args)
    out = checked_out(parser, args, "unlike_logs", WRITES)
    start_jax(compile_cache=True)
    from tuning.outputs import write_json
    from wmrjax.io.csv_log import write_csv

    if args.set == "test":
        print("the test set: its table is reported once, as it comes; choose nothing on it")
    specs = family(args.count, SPLITS[args.set])
    (out / "logs").mkdir(exist_ok=True)
    truths = []
    for spec in specs:
        log, truth = make_log(spec)
        write_csv(log, out / "logs" / f"{spec.name}.csv")
        write_json(
            out / "logs" / f"{spec.name}.truth.json",
            {"spec": dataclasses.asdict(spec), "truth": truth.values},
        )
        truths.append(truth.values)

    def one(spec):
        run_dir = out / "runs" / spec.name
        run_dir.mkdir(parents=True, exist_ok=True)
        csv = (out / "logs" / f"{spec.name}.csv").resolve()
        flags = ["--plant", spec.plant, *extra]  # the log's plant; --identify-args may override
        return identify_log(csv, run_dir.resolve(), flags, args.timeout, args.code)

    command = "python -m experiments.unlike_logs " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    rows = []

    def write() -> dict:  # after every log: a run cut short keeps what it did
        done = specs[: len(rows)]
        result = {
            "set": args.set,
            "seed": SPLITS[args.set],
            "identify_args": extra,
            "command": command,
            "summary": summary(rows),
            "logs": [
                {"spec": dataclasses.asdict(s), **row} for s, row in zip(done, rows, strict=True)
            ],
        }
        write_json(out / "unlike_logs.json", result)
        (out / "unlike_logs.md").write_text(markdown(rows, done, result["summary"], command))
        return result

    with progress(len(specs), "identifications", quiet=args.quiet, unit="log") as bar:
        with ThreadPoolExecutor(args.jobs) as pool:
            for spec, truth, run in zip(specs, truths, pool.map(one, specs), strict=True):
                rows.append(judge(truth, run))
                row = rows[-1]
                errors = ", ".join(
                    f"{k} {_percent(v['relative_error'])}" for k, v in row["quantities"].items()
                )
                print(
                    f"{spec.name}: {row['outcome']}, exit {row['exit']}, {errors}, "
                    f"{row['wall_s']:.0f} s",
                    flush=True,
                )
                write()
                bar.update(1)
    result = write()
    print(markdown(rows, specs, result["summary"], command).splitlines()[-1])
    print(f"results in {out}")
    return result


if __name__ == "__main__":
    main()
