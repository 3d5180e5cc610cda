"""A logged run of a robot: times, the pose of the axle midpoint M, the wheel speeds and the
applied torques, and the target if it was logged; and the checks a log must pass."""

import math
from typing import NamedTuple

import numpy as np

SLOWEST_STEP = 1.0  # s: a median step between samples this long or longer is taken for ms


class RobotLog(NamedTuple):
    """A logged run of the robot, N ≥ 2 samples (NumPy float64 arrays).

    Attributes:
        t: (N,) s, strictly increasing.
        pose: (N, 3) (x_M m, y_M m, θ rad), the axle midpoint M and the heading,
            θ unwrapped (continuous, as np.unwrap leaves it).
        wheel_speed: (N, 2) rad/s, (φ̇_R, φ̇_L).
        torque: (N, 2) N·m, (τ_R, τ_L), the applied torques.
        target: (N, 2) m, the target point, or None if it was not logged.
    """

    t: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    torque: np.ndarray
    target: np.ndarray | None = None

    def check(self, lines=None) -> "RobotLog":
        """The log itself; ValueError naming the first field whose shape is wrong, that
        is not finite, a t that does not increase or looks like milliseconds (a median
        step of `SLOWEST_STEP` or more), or a θ that jumps by more than π.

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
                f"from {at(i)} to {at(i + 1)}"
            )
        return self

    @property
    def sample_step(self) -> float:
        """s, the median interval between samples."""
        return float(np.median(np.diff(self.t)))

    @classmethod
    def of(cls, t, pose, wheel_speed, torque, target=None, lines=None) -> "RobotLog":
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
        )
        return log.check(lines)
