"""A logged run of a robot: times, the pose of the axle midpoint M, the wheel speeds and the
applied torques, and the target (and its velocity) if they were logged; and the checks a log
must pass."""

import math
from typing import NamedTuple

import numpy as np

SLOWEST_STEP = 1.0  # s: a median step between samples this long or longer is taken for ms
# the kinematic checks of the units, on the samples where the robot moves (a chord of the
# path of at least `CHORD` m, or 10 position noise levels, gives its direction)
CHORD = 0.01  # m, the shortest chord of the path whose direction counts
SMALLEST_WHEEL = 1e-3  # m: fewer metres of path per radian of the wheels: t is not in s
TURN_RATIO = 10.0  # the heading turning this many times the path or more: θ is not in rad
QUIET_TURN = 0.1  # rad, RMS per piece: a path turning less than this counts as this much
PIECE = 1.0  # s, the pieces of motion whose net turns are compared


class RobotLog(NamedTuple):
    """A logged run of the robot, N ≥ 2 samples (NumPy float64 arrays).

    Attributes:
        t: (N,) s, strictly increasing.
        pose: (N, 3) (x_M m, y_M m, θ rad), the axle midpoint M and the heading,
            θ unwrapped (continuous, as np.unwrap leaves it).
        wheel_speed: (N, 2) rad/s, (φ̇_R, φ̇_L).
        torque: (N, 2) N·m, (τ_R, τ_L), the applied torques.
        target: (N, 2) m, the target point, or None if it was not logged.
        target_velocity: (N, 2) m/s, the target point's velocity, or None if it was not
            logged (a logged velocity needs the logged target).
    """

    t: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    torque: np.ndarray
    target: np.ndarray | None = None
    target_velocity: np.ndarray | None = None

    def check(self, lines=None) -> "RobotLog":
        """The log itself; ValueError naming the first field whose shape is wrong, that
        is not finite, a t that does not increase or looks like milliseconds (a median
        step of `SLOWEST_STEP` or more), a θ that jumps by more than π, or units that
        the log's own kinematics refuse (`_check_units`: t in ms, θ in degrees).

        lines: (N,) the file line of each sample (a CSV's, header = line 1), named in
        the errors in place of the sample's 0-based index; None: the index.
        """
        t = np.asarray(self.t)
        if t.ndim != 1 or t.shape[0] < 2:
            raise ValueError(f"log.t must have shape (N,) with N >= 2, got {t.shape}")
        n = t.shape[0]

        def at(i: int) -> str:
            return f"sample {i}" if lines is None else f"line {lines[i]}"

        shapes = {"t": (n,), "pose": (n, 3), "wheel_speed": (n, 2), "torque": (n, 2)}
        if self.target is not None:
            shapes["target"] = (n, 2)
        if self.target_velocity is not None:
            if self.target is None:
                raise ValueError("log.target_velocity needs log.target: a velocity of what?")
            shapes["target_velocity"] = (n, 2)
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name))
            if value.shape != shape:
                raise ValueError(f"log.{name} must have shape {shape}, got {value.shape}")
            bad = ~np.isfinite(value).reshape(n, -1).all(axis=1)
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"log.{name} must be finite; {at(i)} is {value[i].tolist()}")
        steps = np.diff(t)
        if not (steps > 0).all():
            i = int(np.argmax(steps <= 0))
            raise ValueError(
                f"log.t must be strictly increasing; t = {t[i + 1]} s at {at(i + 1)} "
                f"follows t = {t[i]} s at {at(i)}"
            )
        if np.median(steps) >= SLOWEST_STEP:
            raise ValueError(
                f"log.t looks like milliseconds (its median step is {np.median(steps):g}): "
                f"t must be in seconds, its samples less than {SLOWEST_STEP:g} s apart"
            )
        turns = np.abs(np.diff(np.asarray(self.pose)[:, 2]))
        if (turns > math.pi).any():
            i = int(np.argmax(turns > math.pi))
            raise ValueError(
                f"log.pose θ must be unwrapped (np.unwrap); it jumps by {turns[i]} rad "
                f"from {at(i)} to {at(i + 1)} (a θ in degrees jumps so too: convert it with "
                "np.radians)"
            )
        _check_units(t, np.asarray(self.pose), np.asarray(self.wheel_speed))
        return self

    @property
    def sample_step(self) -> float:
        """s, the median interval between samples."""
        return float(np.median(np.diff(self.t)))

    @classmethod
    def of(
        cls, t, pose, wheel_speed, torque, target=None, lines=None, *, target_velocity=None
    ) -> "RobotLog":
        """The checked `RobotLog` of these fields as float64 arrays, θ unwrapped (np.unwrap);
        lines: as in `check`, named in its errors."""
        pose = np.array(pose, np.float64)
        pose[:, 2] = np.unwrap(pose[:, 2])
        log = cls(
            np.asarray(t, np.float64),
            pose,
            np.asarray(wheel_speed, np.float64),
            np.asarray(torque, np.float64),
            None if target is None else np.asarray(target, np.float64),
            None if target_velocity is None else np.asarray(target_velocity, np.float64),
        )
        return log.check(lines)


def _check_units(t: np.ndarray, pose: np.ndarray, wheel_speed: np.ndarray) -> None:
    """ValueError where the path, its heading and the wheel speeds disagree as a t in
    milliseconds or a θ in degrees makes them (geometry-free): the path's metres per
    radian of the wheels (a wheel's radius, less with slip) below `SMALLEST_WHEEL`; the
    heading's net turn over pieces of `PIECE` s, RMS, `TURN_RATIO` times the path's or
    more (a θ in degrees turns 57 times faster). Only chords of the path long enough
    to give a direction count: a turn in place, or a log that barely moves, is not
    judged."""
    n = len(t)
    if n < 80:
        return  # too short to judge
    position = pose[:, :2]
    third = np.diff(position, n=3, axis=0)
    noise = float(1.4826 * np.median(np.abs(third - np.median(third, axis=0)))) / math.sqrt(20)
    chord = max(10 * noise, CHORD)
    lag = 1
    while lag <= n // 4:
        if np.median(np.linalg.norm(position[lag:] - position[:-lag], axis=1)) >= 2 * chord:
            break
        lag = max(lag + 1, int(1.5 * lag))
    else:
        return  # the robot barely moves: nothing to judge by
    chords = position[lag:] - position[:-lag]
    moving = np.linalg.norm(chords, axis=1) >= chord
    if moving.sum() < 20:
        return
    mean_speed = wheel_speed.mean(axis=1)
    turned = np.concatenate([[0.0], np.cumsum(np.diff(t) * (mean_speed[1:] + mean_speed[:-1]) / 2)])
    wheel_turn = np.abs(turned[lag:] - turned[:-lag])[moving].sum()
    metres = np.linalg.norm(chords, axis=1)[moving].sum()
    if wheel_turn > 0 and metres / wheel_turn < SMALLEST_WHEEL:
        raise ValueError(
            f"log.t looks like milliseconds, or the wheel speeds are not in rad/s: the path "
            f"moves {metres / wheel_turn * 1e3:.3g} mm per radian of the wheels (a wheel "
            f"radius of that, less with slip); t must be in s (divide by 1000), the wheel "
            f"speeds in rad/s"
        )
    piece = max(lag, int(round(PIECE / np.median(np.diff(t)))))
    direction = np.arctan2(chords[:, 1], chords[:, 0])
    heading = (pose[lag:, 2] + pose[:-lag, 2]) / 2  # over each chord's time
    path_turns, heading_turns = [], []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):  # runs of moving chords
        # a path direction is defined up to a half turn (the robot may drive backwards)
        unwrapped = np.unwrap(2 * direction[start:stop]) / 2
        for a in range(start, stop - piece, piece):
            path_turns.append(unwrapped[a + piece - start] - unwrapped[a - start])
            heading_turns.append(heading[a + piece] - heading[a])
    if len(path_turns) < 3:
        return
    path = max(float(np.sqrt(np.mean(np.square(path_turns)))), QUIET_TURN)
    turn = float(np.sqrt(np.mean(np.square(heading_turns))))
    if turn >= TURN_RATIO * path:
        raise ValueError(
            f"log θ looks like degrees: its heading turns {turn / path:.3g} times as fast as "
            f"its path ({turn:.3g} against {path:.3g} rad RMS per {PIECE:g} s while moving); "
            f"θ must be in rad (convert with np.radians)"
        )
