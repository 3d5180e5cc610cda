"""A log cut into the windows that an identification fits, and their noise levels.

Where rows were dropped (an interval of `GAP` median steps or more) the window that spans
them is bridged or split, never left out for the gap. Bridged where the torque is
linear between samples, or held and smooth either side of the gap at the sampling rate
(its second difference at the median step within `torque_curvature`): nodes are put in
the gap, evenly, about a median step apart, so that the replay's step stays near
uniform; their pose and wheel speeds were not logged (no residual: sigma inf) and their
torques are interpolated, which a smooth torque allows. Split where a held torque is
not smooth (a digital controller's that changes sign at every update: the torque of a
dropped row is then unknown, and no interpolation replays it): the window ends at the
gap (the rest of it padded, without residuals) and the next starts after it from a
state of its own. Windows are runs of nodes, as many as `window` s holds
at the median step: each covers `window` s of time whatever rows were dropped.
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise

STATE = ("x", "y", "theta", "wheel_speed_r", "wheel_speed_l")  # residual channels
SPEED_FLOOR = 0.1  # wheel-speed noise floor, as a fraction of the log's RMS wheel speed
TORQUE_CURVATURE = 1.0  # N·m, the largest second difference of the logged torque a window keeps
GAP = 1.5  # median steps: a sample interval this long or longer holds dropped rows
SHORTEST = 0.25  # of a window's nodes: a window cut short by a split gap is kept with this many
# the torque between samples: held at each sample's value until the next ("zoh", as a
# digital controller applies it) or linear between samples
HOLDS = ("zoh", "linear")
DEFAULT_HOLD = "linear"


@dataclasses.dataclass(frozen=True)
class Windows:
    """A log cut into K windows of W nodes, as the fit uses it.

    t: (K, W) s from the log's first sample (the scenario's t = 0); measured: (K, W, 5)
    pose and wheel speeds (interpolated at nodes no sample was logged at); sigma: (K, W,
    5) their noise standard deviations (inf where not logged: no residual); torque:
    (K, W, 2) N·m; observed: (K, W) bool, a logged sample at the node; left_out: windows
    of the log not kept for their torque (`TORQUE_CURVATURE`); gaps_bridged: runs of
    dropped rows inside the kept windows; gaps_split: gaps that end a window (padded:
    its last node repeated, not observed) and start the next; samples_used: logged
    samples in the kept windows; samples_left_out: the log's others (in windows left
    out, in the rest of a run too short for a window, past the last whole window);
    noise: the levels that sigma is made of; hold: the torque between samples (`HOLDS`).
    """

    t: np.ndarray
    measured: np.ndarray
    sigma: np.ndarray
    torque: np.ndarray
    observed: np.ndarray
    left_out: int
    gaps_bridged: int
    gaps_split: int
    samples_used: int
    samples_left_out: int
    noise: LogNoise
    hold: str

    @classmethod
    def of(
        cls,
        log: RobotLog,
        window: float,
        noise: LogNoise,
        torque_curvature: float = math.inf,
        hold: str = DEFAULT_HOLD,
        shortest: float = SHORTEST,
    ) -> "Windows":
        """The windows of `log`; with `hold` "linear", only those whose torques' second
        difference (at the median step) stays within `torque_curvature` N·m (the
        linear interpolation between samples is then close to the torque applied);
        with "zoh" every window (a held torque is exact between samples). A window cut
        short by a split gap is kept if it holds `shortest` of a window's nodes."""
        if hold not in HOLDS:
            raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
        step = log.sample_step
        width = int(round(window / step))
        if width < 2 or len(log.t) < width:
            raise ValueError(
                f"a window of {window} s holds {width} samples of {step:g} s, and the log "
                f"{len(log.t)}: need at least 2 samples per window and one window"
            )
        floor = speed_floor(log)
        if floor == 0:
            raise ValueError("the log's wheel speeds are all 0: the robot never moved")
        pose_sigma = np.array([noise.pose_m, noise.pose_m, noise.heading_rad])
        if not (np.all(pose_sigma > 0) and noise.wheel_speed_rel > 0):
            raise ValueError(f"every noise level must be > 0 to weigh the residuals, got {noise}")

        curvature = torque_second_difference(log)
        gap = np.diff(log.t) >= GAP * step
        # held torques where they are not smooth: a dropped update is unknown (with a
        # linear hold, a window whose torque is not smooth is left out whole anyway)
        smooth = np.maximum(curvature[:-1], curvature[1:]) <= torque_curvature
        split = gap & ~smooth if hold == "zoh" else np.zeros_like(gap)
        node = _nodes(log.t, step, gap & ~split, split)
        starts = _window_starts(node.ends, width, max(2, math.ceil(shortest * width)))
        if len(starts) == 0:
            raise ValueError(
                f"a window of {window} s holds {width} samples of {step:g} s: the log holds "
                "none between its gaps"
            )
        index = np.minimum(starts[:, None] + np.arange(width), node.ends[starts][:, None] - 1)
        real = starts[:, None] + np.arange(width) < node.ends[starts][:, None]  # not padding

        def at_nodes(x: np.ndarray) -> np.ndarray:
            x = np.asarray(x, dtype=float)
            f = node.fraction.reshape(-1, *([1] * (x.ndim - 1)))
            return x[node.left] + f * (x[node.left + 1] - x[node.left])

        measured = at_nodes(np.concatenate([log.pose, log.wheel_speed], axis=1))
        sigma = state_sigma(noise, measured, floor)
        observed = node.observed[index] & real
        sigma = np.where(observed[..., None], sigma[index], np.inf)

        if hold == "linear":
            sample = node.left + (node.fraction == 1)  # the sample at each observed node
            node_curvature = np.where(node.observed, curvature[sample], 0.0)
            keep = np.where(observed, node_curvature[index], 0.0).max(axis=1) <= torque_curvature
        else:
            keep = np.ones(len(starts), bool)
        if not keep.any():
            raise ValueError(
                f"every window's torque has a second difference above torque_curvature "
                f"{torque_curvature} N·m: the log does not resolve its torques"
            )
        inserted = ~node.observed[index] & real
        gap_starts = inserted & ~np.concatenate(
            [np.zeros((len(index), 1), bool), inserted[:, :-1]], 1
        )
        samples_used = int(observed[keep].sum())
        return cls(
            t=(node.t - log.t[0])[index][keep],  # the scenario's t = 0 is the log's first sample
            measured=measured[index][keep],
            sigma=sigma[keep],
            torque=at_nodes(log.torque)[index][keep],
            observed=observed[keep],
            left_out=int((~keep).sum()),
            gaps_bridged=int(gap_starts[keep].sum()),
            gaps_split=int(split.sum()),
            samples_used=samples_used,
            samples_left_out=len(log.t) - samples_used,
            noise=noise,
            hold=hold,
        )


class _Nodes(NamedTuple):
    """The log's samples and the nodes put in its bridged gaps: t (n,) s; observed (n,)
    bool, a sample; left (n,), the sample each node follows; fraction (n,), of the way
    to the next; ends (n,), the end (exclusive) of the run of nodes each belongs to (runs
    end at split gaps and at the log's end)."""

    t: np.ndarray
    observed: np.ndarray
    left: np.ndarray
    fraction: np.ndarray
    ends: np.ndarray


def _nodes(t: np.ndarray, step: float, bridged: np.ndarray, split: np.ndarray) -> _Nodes:
    """Every sample a node, and round(h/step) - 1 more, evenly, in each `bridged`
    interval h; runs of nodes cut at each `split` interval."""
    h = np.diff(t)
    parts = np.where(bridged, np.maximum(np.rint(h / step), 1), 1).astype(int)
    left = np.append(np.repeat(np.arange(len(h)), parts), len(h) - 1)
    offset = np.arange(parts.sum()) - np.repeat(np.cumsum(parts) - parts, parts)
    fraction = np.append(offset / np.repeat(parts, parts), 1.0)
    observed = (fraction == 0) | (np.arange(len(left)) == len(left) - 1)
    sample_node = np.flatnonzero(observed)  # the node of each sample
    cuts = np.append(sample_node[np.flatnonzero(split) + 1], len(left))
    ends = cuts[np.searchsorted(cuts, np.arange(len(left)), side="right")]
    return _Nodes(t[left] + fraction * h[left], observed, left, fraction, ends)


def _window_starts(ends: np.ndarray, width: int, shortest: int) -> np.ndarray:
    """The first node of each window: `width` nodes at a time along each run of nodes,
    and the rest of a run cut by a split gap if it holds `shortest` nodes or more (the
    log's own last, shorter rest is left out)."""
    starts, begin, total = [], 0, len(ends)
    while begin < total:
        end = int(ends[begin])
        whole = np.arange(begin, end - width + 1, width)
        starts.extend(whole.tolist())
        rest = begin + len(whole) * width
        if end < total and end - rest >= shortest:
            starts.append(rest)
        begin = end
    return np.asarray(starts, int)


def speed_floor(log: RobotLog) -> float:
    """rad/s, the wheel-speed noise floor: `SPEED_FLOOR` × the log's RMS wheel speed."""
    return SPEED_FLOOR * float(np.sqrt(np.mean(log.wheel_speed**2)))


def state_sigma(noise: LogNoise, states: np.ndarray, floor: float) -> np.ndarray:
    """(N, 5) the noise standard deviations of pose and wheel speeds at `states` (N, 5):
    the pose's levels, and the wheel speeds' relative level × max(|φ̇|, floor rad/s)."""
    pose = np.broadcast_to([noise.pose_m, noise.pose_m, noise.heading_rad], (len(states), 3))
    speed = noise.wheel_speed_rel * np.maximum(np.abs(states[:, 3:]), floor)
    return np.concatenate([pose, speed], axis=1)


def torque_second_difference(log: RobotLog) -> np.ndarray:
    """(N,) N·m, the larger |second difference| of the two torques at each sample, at
    the median step (|τ''| by divided differences × step²; 0 at the ends): what
    `TORQUE_CURVATURE` bounds. A dropped row changes the spacing, not the estimate."""
    h = np.diff(log.t)[:, None]
    slope = np.diff(log.torque, axis=0) / h
    out = np.zeros(len(log.t))
    out[1:-1] = np.abs(2 * np.diff(slope, axis=0) / (h[:-1] + h[1:])).max(axis=1)
    return out * log.sample_step**2
