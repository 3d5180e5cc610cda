"""Logs made from the simulator: a `wmrjax.Trajectory` sampled at a logging rate, with the
measurement noise of `LogNoise`."""

import math
from typing import NamedTuple

import numpy as np

from wmrjax.io.robot_log import RobotLog


class LogNoise(NamedTuple):
    """The measurement noise `log_from_trajectory` adds (Gaussian, independent per
    sample and component; 0 turns a term off).

    Attributes:
        pose_m: m, the standard deviation of the error on x_M and on y_M.
        heading_rad: rad, the standard deviation of the error on θ.
        wheel_speed_rel: the standard deviation n of a relative error on each wheel
            speed: φ̇ is logged as φ̇·(1 + n·ε), ε standard normal.
        torque_step: N·m, the resolution of the torques: each is rounded to the
            nearest multiple of it (0: not rounded).
    """

    pose_m: float = 0.01
    heading_rad: float = 0.01
    wheel_speed_rel: float = 0.01
    torque_step: float = 0.01

    def check(self) -> None:
        """Raise ValueError naming the first field that is not a finite number >= 0."""
        for name, value in zip(self._fields, self, strict=True):
            if not (_is_finite(value) and value >= 0):
                raise ValueError(f"noise.{name} must be a finite number >= 0, got {value!r}")


def _is_finite(value) -> bool:
    """value is a finite real number (a bool or a string is none)."""
    if isinstance(value, bool | str):
        return False
    try:
        return math.isfinite(value)
    except TypeError:
        return False


def log_from_trajectory(
    trajectory,
    *,
    rate: float = 100.0,
    noise: LogNoise = LogNoise(),
    seed: int = 0,
) -> RobotLog:
    """The `RobotLog` a logger at `rate` Hz would keep of one simulated
    `wmrjax.Trajectory`: every k-th step, k = 1/(rate·dt), with the noise of
    `noise` drawn from np.random.default_rng(seed); the target is logged exactly.

    ValueError if the trajectory is a batch, diverged, or if 1/rate is not a whole
    multiple of its step dt.
    """
    noise.check()
    t = np.asarray(trajectory.t, np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(
            f"log_from_trajectory takes one rollout (trajectory.t of shape (N,), N >= 2), "
            f"got trajectory.t of shape {t.shape}; pick one of a batch first"
        )
    if bool(np.asarray(trajectory.diverged)):
        raise ValueError(
            f"the trajectory diverged (t_diverged = {float(trajectory.t_diverged)} s): "
            "a log of a diverged run is not a log"
        )
    if not (_is_finite(rate) and rate > 0):
        raise ValueError(f"rate must be a finite number of Hz > 0, got {rate!r}")
    dt = (t[-1] - t[0]) / (t.shape[0] - 1)
    steps = 1 / (rate * dt)
    k = round(steps)
    if k < 1 or abs(steps - k) > 1e-9 * steps:
        raise ValueError(
            f"1/rate = {1 / rate} s must be a whole multiple of the trajectory's step "
            f"dt = {dt} s (rate = {rate} Hz)"
        )
    kept = np.arange(0, t.shape[0], k)
    rng = np.random.default_rng(seed)
    pose = np.array(trajectory.pose, np.float64)[kept]
    pose[:, :2] += noise.pose_m * rng.standard_normal((kept.size, 2))
    pose[:, 2] += noise.heading_rad * rng.standard_normal(kept.size)
    wheel_speed = np.array(trajectory.wheel_speed, np.float64)[kept]
    wheel_speed *= 1 + noise.wheel_speed_rel * rng.standard_normal(wheel_speed.shape)
    torque = np.array(trajectory.torque, np.float64)[kept]
    if noise.torque_step > 0:
        torque = np.round(torque / noise.torque_step) * noise.torque_step
    return RobotLog.of(
        t[kept], pose, wheel_speed, torque, np.array(trajectory.target, np.float64)[kept]
    )
