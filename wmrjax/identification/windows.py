"""A log cut into the windows that an identification fits, and their noise levels."""

import dataclasses
import math

import numpy as np

from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise

STATE = ("x", "y", "theta", "wheel_speed_r", "wheel_speed_l")  # residual channels
SPEED_FLOOR = 0.1  # wheel-speed noise floor, as a fraction of the log's RMS wheel speed
TORQUE_CURVATURE = 1.0  # N·m, the largest second difference of the logged torque a window keeps


@dataclasses.dataclass(frozen=True)
class Windows:
    """A log cut into K windows of W samples, as the fit uses it.

    t: (K, W) s from the log's first sample (the scenario's t = 0); measured: (K, W, 5)
    pose and wheel speeds; sigma: (K, W, 5) their noise standard deviations; torque:
    (K, W, 2) N·m; left_out: windows of the log not kept (the samples past the last
    whole window are left out too).
    """

    t: np.ndarray
    measured: np.ndarray
    sigma: np.ndarray
    torque: np.ndarray
    left_out: int

    @classmethod
    def of(
        cls, log: RobotLog, window: float, noise: LogNoise, torque_curvature: float = math.inf
    ) -> "Windows":
        """The windows of `log` whose torques' second difference stays within
        `torque_curvature` N·m (the linear interpolation between samples is then close
        to the torque that was applied)."""
        step = log.sample_step
        width = int(round(window / step))
        if width < 2 or len(log.t) < width:
            raise ValueError(
                f"a window of {window} s holds {width} samples of {step:g} s, and the log "
                f"{len(log.t)}: need at least 2 samples per window and one window"
            )
        count = len(log.t) // width
        measured = np.concatenate([log.pose, log.wheel_speed], axis=1)
        speed_floor = SPEED_FLOOR * float(np.sqrt(np.mean(log.wheel_speed**2)))
        if speed_floor == 0:
            raise ValueError("the log's wheel speeds are all 0: the robot never moved")
        speed_sigma = noise.wheel_speed_rel * np.maximum(np.abs(log.wheel_speed), speed_floor)
        pose_sigma = np.broadcast_to(
            [noise.pose_m, noise.pose_m, noise.heading_rad], (len(log.t), 3)
        )
        sigma = np.concatenate([pose_sigma, speed_sigma], axis=1)
        if not np.all(sigma > 0):
            raise ValueError(f"every noise level must be > 0 to weigh the residuals, got {noise}")
        used = count * width

        curvature = np.zeros(len(log.t))
        curvature[1:-1] = np.abs(np.diff(log.torque, n=2, axis=0)).max(axis=1)
        keep = curvature[:used].reshape(count, width).max(axis=1) <= torque_curvature
        if not keep.any():
            raise ValueError(
                f"every window's torque has a second difference above torque_curvature "
                f"{torque_curvature} N·m: the log does not resolve its torques"
            )

        def cut(x):
            return np.asarray(x[:used], dtype=float).reshape(count, width, *x.shape[1:])[keep]

        times = log.t - log.t[0]  # the scenario's t = 0 is the log's first sample
        return cls(cut(times), cut(measured), cut(sigma), cut(log.torque), int(count - keep.sum()))
