"""The logged task: the target a log holds (and its velocity, where logged) fitted as the
scenario's `Target`, the initial pose from the log, and the controller's model set to the
identified robot.

The tuner tunes for an identified scenario's task (its target and initial pose) with its
controller model (`estimate`); `logged_task` makes them those of the log and of the fit.
Times count from the log's first sample, as the identification's do (its t = 0).
"""

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import minimize_scalar

from wmrjax.io.robot_log import RobotLog
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario, Target, float_array

TARGET_TOLERANCE = 0.01  # m: a target fit with a larger RMS is not of the scenario's form
TARGET_VELOCITY_TOLERANCE = 0.02  # m/s: nor one whose velocity's RMS is larger
VELOCITY_HORIZON = 1.0  # s: a logged velocity's residual of 1 m/s weighs as one of this many m
TARGET_FREQ_MAX = 10.0  # rad/s, the fastest target sinusoid searched (as the frequency boxes)
SINUSOID_GAIN = 0.01  # a sinusoid must lower the line's residual RMS by this share (and by 1e-9)
GRID_OVERSAMPLING = 8  # grid points per 2π/T of frequency, T the log's duration
LOWEST_CYCLES = 1 / 16  # the slowest sinusoid searched makes this many cycles over the log
REST_SPEED = 0.02  # m/s: a wheel rim faster than this at the first sample is moving


class AxisFit(NamedTuple):
    """p(t) = p0 + vel·t + amp·sin(freq·t + phase) fitted to one axis of a logged target.

    Attributes:
        p0: m; vel: m/s; amp: m, ≥ 0; freq: rad/s, ≥ 0 (0: a line); phase: rad.
        rms: m, of the fit's position residuals.
        velocity_rms: m/s, of its velocity residuals; None where no velocity was fitted.
    """

    p0: float
    vel: float
    amp: float
    freq: float
    phase: float
    rms: float
    velocity_rms: float | None = None


class TargetFit(NamedTuple):
    """The scenario's `Target` nearest a logged one (`fit_target`).

    Attributes:
        target: `Target`, per axis the least-squares fit of its form.
        rms: m, of the position residuals (both axes) over the log.
        extent: m, the larger side of the logged target's bounding box.
        duration: s, the log's.
        velocity_rms: m/s, of the velocity residuals (both axes); None where the log
            holds no target velocity.
    """

    target: Target
    rms: float
    extent: float
    duration: float
    velocity_rms: float | None = None


class TaskReport(NamedTuple):
    """Where an identified scenario's task and controller model come from (`logged_task`).

    Attributes:
        target: "log" (fitted to the logged target) or "base" (the log holds none).
        target_rms: m, the fit's RMS over the log; None for the base's.
        pose0: (x m, y m, θ rad), the scenario's initial pose.
        moving_at_start: the log's robot was moving at its first sample (its wheels'
            rim speeds above `REST_SPEED`), where the simulator starts at rest.
        estimate: "identified" (the identified robot) or "base" (the base's model).
        warnings: sentences for a WARNING each; notes: what the report says besides.
        target_velocity_rms: m/s, the fit's RMS against the logged target velocity;
            None where none was logged.
    """

    target: str
    target_rms: float | None
    pose0: tuple[float, float, float]
    moving_at_start: bool
    estimate: str
    warnings: tuple[str, ...]
    notes: tuple[str, ...]
    target_velocity_rms: float | None = None

    def to_dict(self) -> dict:
        """identified.json's "task" section."""
        return {
            "target": self.target,
            "target_fit_rms_m": self.target_rms,
            "target_tolerance_m": TARGET_TOLERANCE,
            "target_velocity_fit_rms_m_s": self.target_velocity_rms,
            "target_velocity_tolerance_m_s": TARGET_VELOCITY_TOLERANCE,
            "pose0": list(self.pose0),
            "pose0_source": self.target,  # pose0 goes with the target: the log's or the base's
            "moving_at_start": self.moving_at_start,
            "estimate": self.estimate,
            "warnings": list(self.warnings),
            "notes": list(self.notes),
        }


def fit_axis(t: np.ndarray, p: np.ndarray, v: np.ndarray | None = None) -> AxisFit:
    """The least-squares p0 + vel·t + amp·sin(freq·t + phase) of samples p (m) at t (s, from
    0), and of its derivative to the velocities v (m/s) where given (each residual ×
    `VELOCITY_HORIZON`), global in freq: amp·sin(ωt + φ) = a·sin ωt + b·cos ωt is linear
    at a fixed ω, so the residual is scanned over a grid of ω (`GRID_OVERSAMPLING` points
    per 2π/T, from `LOWEST_CYCLES` cycles over the log to `TARGET_FREQ_MAX` or the samples'
    Nyquist frequency, on samples thinned to 4 per period of the fastest), the three
    deepest grid minima refined by Brent's method on every sample, and the best kept; a
    line (freq 0) where no sinusoid lowers its RMS by `SINUSOID_GAIN` (noise fitted is not
    a sinusoid)."""
    duration = float(t[-1] - t[0])
    step = float(np.median(np.diff(t)))
    top = min(TARGET_FREQ_MAX, math.pi / step)
    low = 2 * math.pi * LOWEST_CYCLES / duration
    grid = np.arange(low, top, 2 * math.pi / (GRID_OVERSAMPLING * duration))
    stride = max(1, int(math.pi / (4 * top * step)))
    thinned = None if v is None else v[::stride]
    coarse = np.array([_residual(t[::stride], p[::stride], w, thinned)[0] for w in grid])
    line_rms, line = _residual(t, p, 0.0, v)
    best = (line_rms * (1 - SINUSOID_GAIN) - 1e-9, 0.0, line)  # a sinusoid must beat this
    minima = [i for i in range(len(grid)) if _is_minimum(coarse, i)]
    for i in sorted(minima, key=lambda i: coarse[i])[:3]:
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        found = minimize_scalar(
            lambda w: _residual(t, p, w, v)[0],
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12 * max(hi, 1.0)},
        )
        rms, coef = _residual(t, p, float(found.x), v)
        if rms < best[0]:
            best = (rms, float(found.x), coef)
    _, freq, (p0, vel, a, b) = best
    position = p0 + vel * t + a * np.sin(freq * t) + b * np.cos(freq * t)
    rms = float(np.sqrt(np.mean((position - p) ** 2)))
    velocity_rms = None
    if v is not None:
        velocity = vel + freq * (a * np.cos(freq * t) - b * np.sin(freq * t))
        velocity_rms = float(np.sqrt(np.mean((velocity - v) ** 2)))
    if freq == 0.0:
        return AxisFit(p0, vel, 0.0, 0.0, 0.0, rms, velocity_rms)
    return AxisFit(p0, vel, math.hypot(a, b), freq, math.atan2(b, a), rms, velocity_rms)


def _is_minimum(values: np.ndarray, i: int) -> bool:
    left = values[i - 1] if i > 0 else math.inf
    right = values[i + 1] if i + 1 < len(values) else math.inf
    return values[i] <= left and values[i] <= right


def _residual(
    t: np.ndarray, p: np.ndarray, freq: float, v: np.ndarray | None = None
) -> tuple[float, np.ndarray]:
    """(RMS m, coefficients (p0, vel, a, b)) of the linear least squares at freq (0: a
    line), on the positions p and, where given, the velocities v × `VELOCITY_HORIZON`."""
    columns = [np.ones_like(t), t]
    if freq > 0:
        columns += [np.sin(freq * t), np.cos(freq * t)]
    design, observed = np.stack(columns, axis=1), p
    if v is not None:
        rates = [np.zeros_like(t), np.ones_like(t)]
        if freq > 0:
            rates += [freq * np.cos(freq * t), -freq * np.sin(freq * t)]
        design = np.concatenate([design, VELOCITY_HORIZON * np.stack(rates, axis=1)])
        observed = np.concatenate([p, VELOCITY_HORIZON * v])
    coef, *_ = np.linalg.lstsq(design, observed, rcond=None)
    rms = float(np.sqrt(np.mean((design @ coef - observed) ** 2)))
    return rms, np.concatenate([coef, np.zeros(4 - len(coef))])


def fit_target(log: RobotLog) -> TargetFit:
    """The scenario's `Target` fitted to `log.target`, and to `log.target_velocity` where
    logged (`fit_axis` per axis), t from the log's first sample; ValueError for a log
    without a target."""
    if log.target is None:
        raise ValueError("the log holds no target (target_x, target_y): nothing to fit")
    t = np.asarray(log.t, np.float64) - float(log.t[0])
    points = np.asarray(log.target, np.float64)
    rates = log.target_velocity
    axes = [
        fit_axis(t, points[:, i], None if rates is None else np.asarray(rates)[:, i])
        for i in range(2)
    ]
    target = Target(*(float_array([getattr(a, f) for a in axes]) for f in Target._fields))
    rms = math.sqrt(sum(a.rms**2 for a in axes) / 2)
    velocity_rms = None
    if rates is not None:
        velocity_rms = math.sqrt(sum(a.velocity_rms**2 for a in axes) / 2)
    extent = float(np.ptp(points, axis=0).max())
    return TargetFit(target, rms, extent, float(t[-1]), velocity_rms)


def logged_task(
    scenario: Scenario, log: RobotLog, keep_estimate: bool = False
) -> tuple[Scenario, TaskReport]:
    """(the scenario with the log's task and the identified model, its `TaskReport`).

    scenario: an identified one (`Identification.scenario`). With a logged target: the
    target is `fit_target`'s (on its velocity too, where logged), a WARNING where its RMS
    is above `TARGET_TOLERANCE` (or its velocity's above `TARGET_VELOCITY_TOLERANCE`), and
    pose0 is the log's first sample (the simulator starts the robot at rest there: a
    robot moving at that sample is named in a WARNING). Without: the base's target and
    pose0 are kept, and the report says so. The controller's model (`estimate`) is the
    identified robot, geometry and torque limit included; keep_estimate: the base's.
    """
    warnings, notes, velocity_rms = [], [], None
    if log.target is None:
        source, rms, moving = "base", None, False
        notes.append("the task is the base's: the log holds no target")
    else:
        found = fit_target(log)
        source, rms = "log", found.rms
        scenario = scenario._replace(target=found.target, pose0=float_array(log.pose[0]))
        notes.append(
            f"the target is the log's, fitted as p0 + vel·t + amp·sin(freq·t + phase) per "
            f"axis over its {found.duration:.3g} s: RMS {found.rms:.3g} m; past the log's "
            "end it is that form's"
        )
        velocity_rms = found.velocity_rms
        if velocity_rms is not None:
            notes.append(
                f"the target's logged velocity is fitted too (its residual × "
                f"{VELOCITY_HORIZON:g} s weighs as metres): RMS {velocity_rms:.3g} m/s"
            )
        if velocity_rms is not None and velocity_rms > TARGET_VELOCITY_TOLERANCE:
            warnings.append(
                f"the logged target velocity is not the derivative of a target of the "
                f"scenario's form (or it is noisier than {TARGET_VELOCITY_TOLERANCE:g} m/s): "
                f"the fit's velocity RMS is {velocity_rms:.3g} m/s"
            )
        if found.rms > TARGET_TOLERANCE:
            warnings.append(
                f"the logged target is not of the scenario's form p0 + vel·t + "
                f"amp·sin(freq·t + phase) per axis (or it is noisier than {TARGET_TOLERANCE:g} "
                f"m): its fit's RMS is {found.rms:.3g} m over a target {found.extent:.3g} m "
                "across; the scenario's target is the nearest of its form"
            )
        rim = np.abs(np.asarray(log.wheel_speed[0])) * float(scenario.robot.r)
        moving = bool(rim.max() > REST_SPEED)
        if moving:
            warnings.append(
                f"the log's robot was moving at its first sample (wheel rim speeds "
                f"{rim[0]:.3g}, {rim[1]:.3g} m/s): the simulator starts it at rest at pose0"
            )
        notes.append("pose0 is the log's first sample")
    if keep_estimate:
        estimate = "base"
        notes.append("the controller's model is the base's (--keep-base-estimate)")
    else:
        estimate = "identified"
        scenario = scenario._replace(estimate=RobotParams(*scenario.robot))
        notes.append("the controller's model is the identified robot")
    pose0 = tuple(float(x) for x in np.asarray(scenario.pose0))
    report = TaskReport(
        source, rms, pose0, moving, estimate, tuple(warnings), tuple(notes), velocity_rms
    )
    return scenario, report


def estimate_source(data: dict, path) -> str:
    """Where the controller model of a scenario file (path, its JSON object data) comes
    from, in words: identified.json's "task" section, else the file's own."""
    task = data.get("task") if isinstance(data, dict) else None
    if not isinstance(task, dict):
        return f"the scenario file's ({path})"
    if task.get("estimate") == "identified":
        return f"the robot identified from {data.get('log', 'its log')} ({path})"
    return f"the base's, kept by tuning.identify --keep-base-estimate ({path})"
