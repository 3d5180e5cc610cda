"""Noise levels read off a log itself, for a user who gives none.

White noise of standard deviation σ on a signal that is smooth at the sampling rate:
the third difference x[i+3] - 3x[i+2] + 3x[i+1] - x[i] holds the signal's h³ x''' (far
below the noise at 50 Hz and faster) plus noise of variance 20 σ². Each channel's σ is
the median absolute deviation of its third differences × 1.4826 / √20, robust to the
few places where the signal is not smooth (a transient, a slip onset). Wheel speeds
are not smooth where the torque is not (a digital controller's, held between samples,
that changes sign at every update): their third differences are first taken less their
least-squares fit on the torques' second differences (both wheels, the two that overlap
each, and a constant: the wheels' accelerations are linear in the torques). Their noise
is relative (`LogNoise.wheel_speed_rel`): each third difference is divided by the root
of Σ c_j² φ̇², on samples faster than `SPEED_FLOOR` of the RMS wheel speed (where a
relative level means something, as in `Windows`).
"""

import numpy as np

from wmrjax.identification.windows import SPEED_FLOOR
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise

THIRD_DIFFERENCE = np.array([-1.0, 3.0, -3.0, 1.0])  # Σ c² = 20
MAD_TO_SIGMA = 1.4826  # σ over the median absolute deviation of a normal variable
REGULAR = 0.1  # a third difference counts where its three steps differ by at most this share
NOISE_FLOOR = LogNoise(1e-4, 1e-4, 1e-4, 0.0)  # m, rad, relative: the least level returned


def noise_from_log(log: RobotLog, floor: LogNoise = NOISE_FLOOR) -> LogNoise:
    """The noise levels of `log` (m, rad, relative; torque_step 0), each at least its
    `floor` entry (a noise-free log's residuals still have a level to be weighed by);
    ValueError where fewer than 20 samples are regularly spaced or too few wheel
    speeds are above the floor."""
    log.check()
    steps = np.diff(log.t)
    triples = np.lib.stride_tricks.sliding_window_view(steps, 3)
    regular = triples.max(axis=1) <= (1 + REGULAR) * triples.min(axis=1)
    if regular.sum() < 20:
        raise ValueError(
            f"the log holds {int(regular.sum())} runs of 4 evenly spaced samples: too few to "
            "read its noise levels from; give them (--pose-noise, --heading-noise, "
            "--wheel-speed-noise)"
        )

    def third(x: np.ndarray) -> np.ndarray:
        return np.lib.stride_tricks.sliding_window_view(x, 4, axis=0) @ THIRD_DIFFERENCE

    def level(z: np.ndarray) -> float:
        return float(MAD_TO_SIGMA * np.median(np.abs(z - np.median(z))))

    pose = third(log.pose)[regular] / np.sqrt(20.0)  # (n, 3)
    speed = log.wheel_speed
    fast = np.abs(speed) >= SPEED_FLOOR * np.sqrt(np.mean(speed**2))
    windows = np.lib.stride_tricks.sliding_window_view(speed, 4, axis=0)  # (n, 2, 4)
    spread = np.sqrt((windows**2) @ THIRD_DIFFERENCE**2)
    counted = regular[:, None] & np.lib.stride_tricks.sliding_window_view(fast, 4, axis=0).all(-1)
    torque = np.diff(log.torque, n=2, axis=0)
    regressors = np.column_stack([torque[:-1], torque[1:], np.ones(len(torque) - 1)])
    rows = counted.all(axis=1)  # both wheels', for the fit
    if rows.sum() < 20:
        raise ValueError(
            "too few wheel speeds above the floor to read their noise level from; give "
            "it (--wheel-speed-noise)"
        )
    coefficients = np.linalg.lstsq(regressors[rows], third(speed)[rows], rcond=None)[0]
    unexplained = third(speed) - regressors @ coefficients
    relative = (unexplained / np.where(counted, spread, 1.0))[counted]
    return LogNoise(
        pose_m=max(level(pose[:, :2].ravel()), floor.pose_m),
        heading_rad=max(level(pose[:, 2]), floor.heading_rad),
        wheel_speed_rel=max(level(relative), floor.wheel_speed_rel),
        torque_step=0.0,
    )


CHANNELS = ("pose_m", "heading_rad", "wheel_speed_rel")  # the levels a user may give


def chosen_noise(log: RobotLog, **given: float | None) -> tuple[LogNoise, dict]:
    """(the levels to weigh the residuals by, what was chosen): each of `CHANNELS` given
    (not None) as given, the others `noise_from_log`'s. The record: "used", "from_log"
    (None where every level was given and the log holds too few samples to read them
    from) and "source", by channel "flags" or "log". ValueError where a level must be
    read off a log that does not hold it."""
    unknown = set(given) - set(CHANNELS)
    if unknown:
        raise ValueError(f"unknown noise channel(s) {sorted(unknown)}; expected {CHANNELS}")
    try:
        from_log = noise_from_log(log)
    except ValueError:
        if any(given.get(name) is None for name in CHANNELS):
            raise
        from_log = None
    used = LogNoise(
        **{n: from_log[i] if given.get(n) is None else given[n] for i, n in enumerate(CHANNELS)},
        torque_step=0.0,
    )

    def by_channel(noise: LogNoise | None) -> dict | None:
        return None if noise is None else {n: float(getattr(noise, n)) for n in CHANNELS}

    record = {
        "used": by_channel(used),
        "from_log": by_channel(from_log),
        "source": {n: "log" if given.get(n) is None else "flags" for n in CHANNELS},
    }
    return used, record
