"""Identification: fit leaves of a scenario (the true robot, the slips, the disturbance)
to a logged run, by least squares through the plant.

The model replays the log open loop, driven by the logged torques (linear between
samples). Open-loop replay drifts, so the log is cut into windows of `window` s, each
started from a free state of its own (pose and wheel speeds: nuisance parameters), and
integrated with RK4 (`substeps` per sample interval): a windowed output-error fit, the
multiple-shooting form without continuity constraints. The residuals are predicted minus
logged pose and wheel speeds at every sample, each over its noise's standard deviation
(`wmrjax.io.logs.LogNoise`). scipy's trust-region least squares ("trf", bounded by the
space's box) minimises them, with the Jacobian from JAX in forward mode (one window at a
time, vmapped). Standard errors come from (JᵀJ)⁻¹ times the residual variance per degree
of freedom, marginal over the window states; an entry in a direction that the log does
not excite (JᵀJ singular there) gets an infinite one and is flagged not identifiable.

What the plant's dynamics depend on, with the geometry (a, b, c, r) known: m_G (through
B(v)'s coefficient m_G a r²/2b), I_G + 2 I_D and m_W r² + I_W (through M's entries).
`ROBOT_LEAVES` fits m_G, I_G and I_W and holds I_D and m_W at the base scenario's: their
shares of the two sums go to I_G and I_W.

A fit can be wrong while its solver succeeds: `verdict` says whether it explains its log
(residuals near the noise, predictions better than the base's, no entry on its box, a
solver that converged) and, if not, why and what to try.
"""

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax._infra.numerics import finite_or_none
from wmrjax.io.logs import LogNoise, RobotLog
from wmrjax.io.scenario_file import load_scenario, scenario_to_dict
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.model.robot import RobotParams, _skew_gain, mass_entries
from wmrjax.model.scenario import Scenario, paper_scenario, with_knots
from wmrjax.model.signals import signals_at
from wmrjax.params.space import DOMAINS, Positive, Real, load_json, path_name
from wmrjax.search.scenario_space import ScenarioSpace
from wmrjax.sim.integrators import rk4

ROBOT_LEAVES = ("robot.m_g", "robot.i_g", "robot.i_w")  # what the dynamics can tell apart
SLIP_LEAVES = ("slip.amp", "slip.bias")  # linear in the slips: no local minima
DISTURBANCE_LEAVES = ("disturbance.bias", "disturbance.amp")
DEFAULT_LEAVES = ROBOT_LEAVES + SLIP_LEAVES + DISTURBANCE_LEAVES
KNOT_LEAVES = ROBOT_LEAVES + ("slip.knots",) + DISTURBANCE_LEAVES  # for a `knotted` base
STATE = ("x", "y", "theta", "wheel_speed_r", "wheel_speed_l")  # residual channels
SPEED_FLOOR = 0.1  # wheel-speed noise floor, as a fraction of the log's RMS wheel speed
TORQUE_CURVATURE = 1.0  # N·m, the largest second difference of the logged torque a window keeps
SINGULAR = 1e-10  # eigenvalue of the scaled JᵀJ, relative to its largest, counted as 0
PREDICTION_HORIZON = 2.0  # s, of the open-loop predictions that the verdict compares
RESIDUAL_LIMIT = 1.5  # noise levels: a channel whose residual RMS is above it is not explained
PREDICTION_GAIN = 0.5  # the fit's prediction error must be at most this fraction of the base's
BOX_TOLERANCE = 1e-3  # of an entry's box width (search coordinates): nearer a bound is on it


def _without_slip_sinusoids(scenario: Scenario) -> Scenario:
    zero = jnp.zeros(3)
    return scenario._replace(slip=scenario.slip._replace(amp=zero, bias=zero))


def guess_scenario() -> Scenario:
    """The model before identification: the paper's robot, target, slip frequencies and
    onset, with no slip or disturbance known (their amplitudes and biases 0)."""
    paper = _without_slip_sinusoids(paper_scenario())
    zero = jnp.zeros(2)
    return paper._replace(disturbance=paper.disturbance._replace(amp=zero, bias=zero))


def knotted(base: Scenario, log: RobotLog, count: int, step: float | None) -> Scenario:
    """base with its sinusoidal slips off and `count` knots (0) over the log instead
    (`step` s apart; None: spread over the log)."""
    duration = float(log.t[-1] - log.t[0])
    step = duration / (count - 1) if step is None else step
    return with_knots(_without_slip_sinusoids(base), count, step)


def default_domain(leaf: str, base: Scenario):
    """The box an identified leaf may move in: a robot's masses and inertias 1/100 to
    100 times the base's; slips ±10 m/s; disturbance ±100 N·m; frequencies 0–10 rad/s;
    phases ±2π rad; the slip onset anywhere in 0–100 s."""
    part, _, field = leaf.partition(".")
    if part in ("robot", "estimate") and field in RobotParams._fields:
        value = float(getattr(getattr(base, part), field))
        return Positive(value / 100, value * 100)
    boxes = {
        "slip.amp": Real(-10.0, 10.0),
        "slip.bias": Real(-10.0, 10.0),
        "slip.knots": Real(-10.0, 10.0),
        "slip.freq": Real(0.0, 10.0),
        "slip.phase": Real(-2 * math.pi, 2 * math.pi),
        "slip.t_on": Real(0.0, 100.0),
        "disturbance.bias": Real(-100.0, 100.0),
        "disturbance.amp": Real(-100.0, 100.0),
        "disturbance.freq": Real(0.0, 10.0),
        "disturbance.phase": Real(-2 * math.pi, 2 * math.pi),
    }
    if leaf not in boxes:
        raise ValueError(
            f"no default box for {leaf!r}; pass a wmrjax.ScenarioSpace, or one of "
            f"robot.<field>, estimate.<field>, {sorted(boxes)}"
        )
    return boxes[leaf]


def dynamics_of(robot: RobotParams) -> Array:
    """(m11, m12, m_G a r²/2b) in kg·m²: M's entries and B(v)'s coefficient of (12)."""
    m11, m12 = mass_entries(robot)
    return jnp.stack([m11, m12, _skew_gain(robot)])


DYNAMICS = ("m11", "m12", "coriolis")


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


def replay(scenario: Scenario, plant: Plant, state0: Array, t: Array, torque: Array, substeps: int):
    """States (W, 5) (pose, wheel speeds) at the times t (W,) s, from state0 (5,) at t[0],
    open loop under the torques (W, 2) N·m (linear between samples), RK4 with `substeps`
    steps per sample interval."""

    def field(node, y, _):
        time_, tau = node
        pose_dot, accel = plant(signals_at(scenario, time_), y[:3], y[3:], tau, scenario.robot)
        return jnp.concatenate([pose_dot, accel]), None

    def interval(y, inputs):
        t0, t1, tau0, tau1 = inputs
        h = (t1 - t0) / substeps

        def node(fraction):
            return t0 + fraction * (t1 - t0), tau0 + fraction * (tau1 - tau0)

        for m in range(substeps):
            nodes = tuple(node((m + f) / substeps) for f in (0.0, 0.5, 1.0))
            y, _ = rk4(field, h)(t0, y, None, nodes)
        return y, y

    inputs = (t[:-1], t[1:], torque[:-1], torque[1:])
    _, states = jax.lax.scan(interval, state0, inputs)
    return jnp.concatenate([state0[None], states])


class Prediction(NamedTuple):
    """Open-loop predictions over the log (`prediction_error`).

    Attributes:
        horizon_s: s, each prediction's length.
        base_m: m, the RMS position error of the base scenario's.
        identified_m: m, the same of the identified scenario's.
    """

    horizon_s: float
    base_m: float
    identified_m: float


class Verdict(NamedTuple):
    """Whether an identification explains its log (`verdict`).

    Attributes:
        failed: True where any cause holds: the fit must not be used as the robot.
        causes: one sentence per reason it failed (empty if it did not).
        advice: what to try, by cause ("residuals: ...; solver: ..."; "" if none), in
            tuning.identify's flags.
        notes: what could not be judged (a log too short for a prediction).
    """

    failed: bool
    causes: tuple[str, ...]
    advice: str
    notes: tuple[str, ...]


@dataclasses.dataclass
class Identification:
    """What `identify` found.

    space: the `ScenarioSpace` fitted; scenario: the base with the fitted leaves;
    names, estimate, stderr: per entry of the space (natural units; stderr inf where
    not identifiable); identifiable: (size,) bool; dynamics, dynamics_stderr: (3,)
    kg·m², `DYNAMICS` of the fitted robot; residual_rms: per channel of `STATE` in its
    units (m, rad, rad/s); residual_rms_sigma: the same over its noise level (≈ 1 for a
    model that explains the log); base_residual_rms_sigma: the same of the base, the
    residuals at its values and the windows' fitted states (no solver step of its own);
    prediction: the `PREDICTION_HORIZON` s predictions of the base and of the fit (None
    where the log holds no such segment whose torques it resolves); replay_t, replay:
    (K·W,) s and (K·W, 5), the windows' predictions; measured: the log's samples at
    those times; windows (fitted), windows_left_out (`Windows`), samples, evaluations:
    counts; wall_s: s; converged: whether the solver met a tolerance (not its evaluation
    limit); at_bound: (size,) bool, entries on their box (their standard errors do not
    hold there); solver: scipy's message. dynamics_stderr is inf where the dynamics
    depend on an entry that is not identifiable, NaN where they depend on no fitted entry.
    """

    space: ScenarioSpace
    scenario: Scenario
    names: tuple
    estimate: np.ndarray
    stderr: np.ndarray
    identifiable: np.ndarray
    dynamics: np.ndarray
    dynamics_stderr: np.ndarray
    residual_rms: np.ndarray
    residual_rms_sigma: np.ndarray
    base_residual_rms_sigma: np.ndarray
    prediction: Prediction | None
    replay_t: np.ndarray
    replay: np.ndarray
    measured: np.ndarray
    windows: int
    windows_left_out: int
    samples: int
    evaluations: int
    wall_s: float
    converged: bool
    at_bound: np.ndarray
    solver: str

    def leaf_stderr(self) -> dict[str, np.ndarray]:
        """Standard errors by leaf path, shaped as the leaf (natural units)."""
        params, out, offset = self.space.params, {}, 0
        for name, shape in zip(params.leaf_names, params.shapes, strict=True):
            count = int(np.prod(shape))
            out[name] = self.stderr[offset : offset + count].reshape(shape)
            offset += count
        return out

    def robot_stderr(self) -> dict[str, float | None]:
        """The true robot's standard errors by `RobotParams` field; None: not fitted or
        not identifiable."""
        leaves = self.leaf_stderr()
        return {f: finite_or_none(leaves.get(f"robot.{f}")) for f in RobotParams._fields}

    def to_dict(self) -> dict:
        """What identified.json holds: the true robot as `robot` (SI units) with
        `robot_stderr`, `dynamics` with theirs, the slips and disturbance found, every
        fitted entry, the spread by leaf that the tuner draws from (`spread`), the
        residuals (the fit's and the base's), the predictions, the counts and the
        `verdict` (`load_identified` refuses a failed one); `scenario` is the whole
        scenario found."""
        found = scenario_to_dict(self.scenario)
        spread = {
            name: {"kind": domain.kind, "stderr": finite_or_none(value)}
            for (name, value), domain in zip(
                self.leaf_stderr().items(), self.space.params.domains, strict=True
            )
        }
        return {
            "robot": found["robot"],
            "robot_stderr": self.robot_stderr(),
            "dynamics": dict(zip(DYNAMICS, self.dynamics.tolist(), strict=True)),
            "dynamics_stderr": dict(
                zip(DYNAMICS, (finite_or_none(x) for x in self.dynamics_stderr), strict=True)
            ),
            "slip": found["slip"],
            "disturbance": found["disturbance"],
            "fitted": [
                {
                    "name": n,
                    "estimate": float(e),
                    "stderr": finite_or_none(s),
                    "identifiable": bool(i),
                    "at_bound": bool(b),
                }
                for n, e, s, i, b in zip(
                    self.names,
                    self.estimate,
                    self.stderr,
                    self.identifiable,
                    self.at_bound,
                    strict=True,
                )
            ],
            "spread": spread,
            "residual_rms": dict(zip(STATE, self.residual_rms.tolist(), strict=True)),
            "residual_rms_over_noise": dict(
                zip(STATE, self.residual_rms_sigma.tolist(), strict=True)
            ),
            "base_residual_rms_over_noise": dict(
                zip(STATE, self.base_residual_rms_sigma.tolist(), strict=True)
            ),
            "prediction": None if self.prediction is None else self.prediction._asdict(),
            "windows": self.windows,
            "windows_left_out": self.windows_left_out,
            "samples": self.samples,
            "evaluations": self.evaluations,
            "converged": self.converged,
            "wall_time_s": self.wall_s,
            "solver": self.solver,
            "verdict": verdict(self)._asdict(),
            "scenario": found,
        }


_ADVICE = {
    "residuals": "knots for slips of a shape the sinusoids cannot hold (--knots COUNT), "
    "another --plant, and check the log's units (s, m, rad, rad/s, N·m) and noise levels "
    "(--pose-noise, --heading-noise, --wheel-speed-noise)",
    "prediction": "knots (--knots), another --plant, or a --base nearer the robot",
    "box": "a --base nearer the robot (a mass or inertia may move from 1/100 to 100 times "
    "the base's), or a model that can explain the log (--knots, --plant)",
    "solver": "more --max-evaluations, or a --base nearer the robot",
}  # what to try, by cause (tuning.identify's flags)


def verdict(fit: Identification) -> Verdict:
    """Whether `fit` explains its log. It is failed, with a cause for each, where:
    a channel's residual RMS is above `RESIDUAL_LIMIT` noise levels; its
    `PREDICTION_HORIZON` s prediction error is not at most `PREDICTION_GAIN` × the
    base's (unless the base's residuals are all within `RESIDUAL_LIMIT`: the base
    already explains the log); an identifiable entry is on its box; or the solver
    stopped at its evaluation limit. A log without a prediction is judged on the rest."""
    causes, kinds, notes = [], [], []
    high = [
        f"{name} {value:.3g}"
        for name, value in zip(STATE, fit.residual_rms_sigma, strict=True)
        if not value <= RESIDUAL_LIMIT  # NaN too
    ]
    if high:
        causes.append(f"residual RMS above {RESIDUAL_LIMIT} noise levels: {', '.join(high)}")
        kinds.append("residuals")
    base_explains = bool(np.all(fit.base_residual_rms_sigma <= RESIDUAL_LIMIT))
    p = fit.prediction
    if p is None:
        notes.append(
            f"no {PREDICTION_HORIZON:g} s prediction: the log holds no {PREDICTION_HORIZON:g} s "
            "segment whose torques it resolves; judged on the rest"
        )
    elif not base_explains and not p.identified_m <= PREDICTION_GAIN * p.base_m:
        worst = float(np.max(fit.base_residual_rms_sigma))
        causes.append(
            f"{p.horizon_s:g} s prediction error {p.identified_m:.4g} m, not at most "
            f"{PREDICTION_GAIN:g} of the base's {p.base_m:.4g} m (whose residuals reach "
            f"{worst:.3g} noise levels)"
        )
        kinds.append("prediction")
    bounded = [
        f"{name} = {value:.4g}"
        for name, value, on, seen in zip(
            fit.names, fit.estimate, fit.at_bound, fit.identifiable, strict=True
        )
        if on and seen
    ]
    if bounded:
        causes.append(f"on the box: {', '.join(bounded)}")
        kinds.append("box")
    if not fit.converged:
        causes.append(
            f"the solver stopped at its evaluation limit ({fit.evaluations}) before converging"
        )
        kinds.append("solver")
    advice = "; ".join(f"{kind}: {_ADVICE[kind]}" for kind in kinds)
    return Verdict(bool(causes), tuple(causes), advice, tuple(notes))


def natural(space: ScenarioSpace, theta: Array) -> Array:
    """The entries of θ in natural units (size,), in the order of `space.names()`."""
    return jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(space.params.to_params(theta))])


def load_identified(path, accept_failed: bool = False) -> tuple[Scenario, dict]:
    """(scenario, spread) of an identified.json; a plain scenario file (`save_scenario`)
    gives an empty spread. A file whose verdict is failed raises ValueError naming its
    causes, unless accept_failed."""
    data = load_json(path, lambda d: d)
    data = data if isinstance(data, dict) else {}
    causes = failure_causes(data)
    if causes and not accept_failed:
        raise ValueError(
            f"{path} is a failed identification ({'; '.join(causes)}): identify again "
            "(tuning.identify's WARNING says what to try), or --accept-failed-identification "
            "to use it anyway"
        )
    return load_scenario(path), data.get("spread", {})


def failure_causes(data) -> list[str]:
    """The causes of an identified.json's failed verdict (data: its JSON value); [] where
    it passed, or holds no verdict (a plain scenario file)."""
    judged = (data.get("verdict") if isinstance(data, dict) else None) or {}
    return list(judged.get("causes") or ["failed"]) if judged.get("failed") else []


def draws_around(scenario: Scenario, spread: dict, key: Array, n: int, widen: float = 1.0):
    """n scenarios (a batch) around `scenario`: each leaf of `spread` drawn with standard
    deviation widen × its standard error (its domain's `perturbed`: log-normal for a
    `Positive` leaf, so that it stays positive; an entry without one is kept), every
    other leaf as in `scenario`. A kind not in `wmrjax.params.space.DOMAINS` raises ValueError."""
    if n < 1 or not widen >= 0:
        raise ValueError(f"need n >= 1 and widen >= 0, got n={n}, widen={widen}")
    batch = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), scenario)
    flat, treedef = jax.tree_util.tree_flatten_with_path(batch)
    keys = dict(zip(sorted(spread), jax.random.split(key, max(len(spread), 1)), strict=False))
    leaves = []
    for path, leaf in flat:
        name = path_name(path)
        if name not in spread:
            leaves.append(leaf)
            continue
        stderr = np.array(spread[name]["stderr"], dtype=float)  # None (not identifiable): NaN
        stderr = np.nan_to_num(stderr, nan=0.0).reshape(np.shape(leaf)[1:]) * widen
        stderr = jnp.broadcast_to(stderr, leaf.shape)
        noise = jax.random.normal(keys[name], jnp.shape(leaf), leaf.dtype)
        leaves.append(_domain_of(name, spread[name]).perturbed(leaf, stderr, noise))
    return treedef.unflatten(leaves)


def _domain_of(name: str, entry: dict):
    """The domain (`wmrjax.params.space.DOMAINS`) of a spread entry, by the kind it names."""
    kind = entry.get("kind")
    if not isinstance(kind, str) or kind not in DOMAINS:
        raise ValueError(f"spread.{name}.kind must be one of {sorted(DOMAINS)}, got {kind!r}")
    return DOMAINS[kind]


def prediction_error(
    scenario: Scenario,
    log: RobotLog,
    *,
    plant: Plant = PaperPlant(),
    horizon: float = PREDICTION_HORIZON,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
) -> float:
    """m, RMS position error of open-loop predictions over `horizon` s: the log cut into
    segments of that length (those whose torque the samples resolve, as in `Windows`),
    each replayed from its first logged state under the logged torques. ValueError
    where the log holds no such segment."""
    segments = Windows.of(log, horizon, LogNoise(), torque_curvature)
    return _position_error(scenario, segments, plant, substeps)


def _position_error(scenario: Scenario, segments: Windows, plant: Plant, substeps: int) -> float:
    states = np.asarray(
        _predict(
            scenario,
            jnp.asarray(segments.measured[:, 0]),
            jnp.asarray(segments.t),
            jnp.asarray(segments.torque),
            plant=plant,
            substeps=substeps,
        )
    )
    error = states[..., :2] - segments.measured[..., :2]
    return float(np.sqrt(np.mean(np.sum(error**2, axis=-1))))


@functools.partial(jax.jit, static_argnames=("plant", "substeps"))
def _predict(scenario, state0, t, torque, *, plant, substeps):
    """`replay` of each segment (vmapped), one program for every scenario."""
    one = functools.partial(replay, scenario, plant, substeps=substeps)
    return jax.vmap(one)(state0, t, torque)


def _prediction(
    base: Scenario,
    found: Scenario,
    log: RobotLog,
    plant: Plant,
    substeps: int,
    torque_curvature: float,
) -> Prediction | None:
    try:
        segments = Windows.of(log, PREDICTION_HORIZON, LogNoise(), torque_curvature)
    except ValueError:  # the log is shorter, or no segment's torques are resolved
        return None
    return Prediction(
        PREDICTION_HORIZON,
        _position_error(base, segments, plant, substeps),
        _position_error(found, segments, plant, substeps),
    )


def _near_bound(theta: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(size,) bool: entries within `BOX_TOLERANCE` of their box width from a bound (at
    it, for a box unbounded on one side); the solver's active set names only the
    bounds it holds exactly."""
    width = high - low
    margin = np.where(np.isfinite(width), BOX_TOLERANCE * width, 0.0)
    return (theta - low <= margin) | (high - theta <= margin)


def _space_of(leaves, base: Scenario) -> ScenarioSpace:
    if isinstance(leaves, ScenarioSpace):
        return leaves
    return ScenarioSpace(base, {leaf: default_domain(leaf, base) for leaf in leaves})


def check_identify(
    log: RobotLog,
    base: Scenario,
    leaves=DEFAULT_LEAVES,
    *,
    noise: LogNoise = LogNoise(),
    window: float = 0.5,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
    max_evaluations: int = 100,
) -> tuple[ScenarioSpace, Windows]:
    """(the space, the windows) that `identify` fits with these arguments (its own), or
    a ValueError naming the first that is wrong; cheap, nothing compiled."""
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    if max_evaluations < 1:
        raise ValueError(f"max_evaluations must be >= 1, got {max_evaluations}")
    if jnp.result_type(float) != jnp.float64:
        raise ValueError("identify needs float64: jax.config.update('jax_enable_x64', True)")
    log.check()
    noise.check()
    return _space_of(leaves, base), Windows.of(log, window, noise, torque_curvature)


def identify(
    log: RobotLog,
    base: Scenario,
    leaves=DEFAULT_LEAVES,
    *,
    plant: Plant = PaperPlant(),
    noise: LogNoise = LogNoise(),
    window: float = 0.5,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
    max_evaluations: int = 100,
    on_evaluation: Callable[[float], None] | None = None,
) -> Identification:
    """Fit `leaves` of `base` to `log` (see the module docstring); `verdict` judges it.

    base: a single `Scenario`, the model before identification (its fitted leaves the
    starting point; its target and controller model are not used); leaves: leaf paths
    (boxes from `default_domain`) or a `ScenarioSpace` over base; plant: the model's
    dynamics; noise: the log's noise levels, which weigh the residuals; window: s, the
    length of each free-start window; substeps: RK4 steps per sample interval;
    torque_curvature: N·m, windows whose logged torque has a larger second difference
    are left out (fast torques that the log's samples do not resolve, e.g. a transient);
    max_evaluations: of the residuals, for scipy; on_evaluation: called with the cost
    ½‖r‖² (r: the residuals over their noise) after each of the solver's evaluations.
    """
    import scipy.optimize  # here: `import wmrjax` need not load it

    started = time.perf_counter()
    space, data = check_identify(
        log,
        base,
        leaves,
        noise=noise,
        window=window,
        substeps=substeps,
        torque_curvature=torque_curvature,
        max_evaluations=max_evaluations,
    )
    count, width = data.t.shape
    size = space.size
    arrays = tuple(jnp.asarray(a) for a in (data.t, data.torque, data.measured, data.sigma))

    def window_residual(state0, theta, t, torque, measured, sigma):
        states = replay(space.scenario(theta), plant, state0, t, torque, substeps)
        return ((states - measured) / sigma).ravel()

    every = jax.vmap(window_residual, in_axes=(0, None, 0, 0, 0, 0))
    jacobians = jax.vmap(jax.jacfwd(window_residual, argnums=(0, 1)), in_axes=(0, None, 0, 0, 0, 0))
    # the log is an argument, not a constant: the same program for every log of its shape
    residual_fn = jax.jit(lambda z, *a: every(z[size:].reshape(count, 5), z[:size], *a).ravel())
    blocks_fn = jax.jit(lambda z, *a: jacobians(z[size:].reshape(count, 5), z[:size], *a))

    def residuals(z):
        return np.asarray(residual_fn(jnp.asarray(z), *arrays))

    def jacobian(z):
        by_state, by_theta = (np.asarray(b) for b in blocks_fn(jnp.asarray(z), *arrays))
        rows = width * 5
        full = np.zeros((count * rows, size + 5 * count))
        full[:, :size] = by_theta.reshape(count * rows, size)
        for k in range(count):
            full[k * rows : (k + 1) * rows, size + 5 * k : size + 5 * (k + 1)] = by_state[k]
        return full

    low, high = (np.asarray(b) for b in space.box())
    z0 = np.concatenate([np.asarray(space.origin()), data.measured[:, 0].ravel()])
    # entries that no nearby point lets the log see (the amplitude of a slip whose
    # sinusoid is sin(0), an onset with a hard step) stay at the base's value
    probe = z0.copy()
    nudge = 1e-3 * np.random.default_rng(0).standard_normal(size)
    probe[:size] = np.clip(z0[:size] + nudge, low, high)
    free = np.linalg.norm(jacobian(probe), axis=0) > 0
    free[size:] = True
    bounds = (
        np.concatenate([low, np.full(5 * count, -np.inf)]),
        np.concatenate([high, np.full(5 * count, np.inf)]),
    )

    def full(z_free):
        z = z0.copy()
        z[free] = z_free
        return z

    def solver_residuals(z_free):
        r = residuals(full(z_free))
        if on_evaluation is not None:
            on_evaluation(0.5 * float(r @ r))
        return r

    fit = scipy.optimize.least_squares(
        solver_residuals,
        z0[free],
        jac=lambda zf: jacobian(full(zf))[:, free],
        bounds=(bounds[0][free], bounds[1][free]),
        method="trf",
        x_scale="jac",
        max_nfev=max_evaluations,
    )
    z = full(fit.x)
    theta = jnp.asarray(z[:size])
    covariance = np.zeros((len(z), len(z)))
    covariance[np.ix_(free, free)], seen = _covariance(jacobian(z)[:, free], fit.fun)
    identifiable = _scatter(seen, free)[:size]
    cov_theta = covariance[:size, :size]
    to_natural = np.asarray(jax.jacfwd(lambda th: natural(space, th))(theta))
    stderr = np.sqrt(np.maximum(np.diag(to_natural @ cov_theta @ to_natural.T), 0.0))
    stderr = np.where(identifiable, stderr, np.inf)
    scenario = space.scenario(theta)
    dynamics_jacobian = np.asarray(
        jax.jacfwd(lambda th: dynamics_of(space.scenario(th).robot))(theta)
    )
    dynamics_stderr = np.sqrt(
        np.maximum(np.diag(dynamics_jacobian @ cov_theta @ dynamics_jacobian.T), 0.0)
    )
    moved = dynamics_jacobian != 0
    dynamics_stderr = np.where(np.any(moved & ~identifiable, axis=1), np.inf, dynamics_stderr)
    dynamics_stderr = np.where(np.any(moved & identifiable, axis=1), dynamics_stderr, np.nan)
    weighted = residuals(z).reshape(count, width, 5)
    error = (weighted * data.sigma).reshape(-1, 5)
    # the base's leaves with the windows' states found: the first logged states' noise
    # would carry through each window (≈ 1.4 noise levels for a base that is the truth)
    base_weighted = residuals(np.concatenate([z0[:size], z[size:]])).reshape(-1, 5)
    return Identification(
        space=space,
        scenario=scenario,
        names=space.names(),
        estimate=np.asarray(natural(space, theta)),
        stderr=stderr,
        identifiable=identifiable,
        dynamics=np.asarray(dynamics_of(scenario.robot)),
        dynamics_stderr=dynamics_stderr,
        residual_rms=np.sqrt(np.mean(error**2, axis=0)),
        residual_rms_sigma=np.sqrt(np.mean(weighted.reshape(-1, 5) ** 2, axis=0)),
        base_residual_rms_sigma=np.sqrt(np.mean(base_weighted**2, axis=0)),
        prediction=_prediction(base, scenario, log, plant, substeps, torque_curvature),
        replay_t=data.t.ravel(),
        replay=(data.measured + weighted * data.sigma).reshape(-1, 5),
        measured=data.measured.reshape(-1, 5),
        windows=count,
        windows_left_out=data.left_out,
        samples=count * width,
        evaluations=int(fit.nfev),
        wall_s=time.perf_counter() - started,
        converged=bool(fit.status > 0),
        at_bound=_scatter(fit.active_mask != 0, free)[:size] | _near_bound(z[:size], low, high),
        solver=str(fit.message),
    )


def _scatter(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros(mask.shape, values.dtype)
    out[mask] = values
    return out


def _covariance(jacobian: np.ndarray, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(covariance of the fitted vector, identifiable per entry) from the Jacobian at
    the optimum: (JᵀJ)⁻¹ · ‖r‖²/(m - n), by eigenvectors of the column-scaled JᵀJ; an
    entry with weight on a (numerically) null direction is not identifiable."""
    m, n = jacobian.shape
    scale = np.linalg.norm(jacobian, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    scaled = jacobian / scale
    values, vectors = np.linalg.eigh(scaled.T @ scaled)
    null = values <= SINGULAR * values.max()
    identifiable = ~np.any(np.abs(vectors[:, null]) > 1e-6, axis=1)
    inverse = (vectors[:, ~null] / values[~null]) @ vectors[:, ~null].T
    variance = float(residual @ residual) / max(m - n, 1)
    return inverse / np.outer(scale, scale) * variance, identifiable
