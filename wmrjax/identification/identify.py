"""Identification: fit leaves of a scenario (the true robot, the slips, the disturbance)
to a logged run, by least squares through the plant.

The model replays the log open loop, driven by the logged torques (linear between
samples; `wmrjax.identification.replay`). Open-loop replay drifts, so the log is cut into
windows of `window` s (`wmrjax.identification.windows`), each started from a free state of
its own (pose and wheel speeds: nuisance parameters), and integrated with RK4 (`substeps`
per sample interval): a windowed output-error fit, the multiple-shooting form without
continuity constraints. The residuals are predicted minus logged pose and wheel speeds at
every sample, each over its noise's standard deviation (`wmrjax.LogNoise`). scipy's
trust-region least squares ("trf", bounded by the space's box) minimises them, with the
Jacobian from JAX in forward mode (one window at a time, vmapped). Standard errors come
from (JᵀJ)⁻¹ times the residual variance per degree of freedom, marginal over the window
states; an entry in a direction that the log does not excite (JᵀJ singular there) gets an
infinite one and is flagged not identifiable. A fit can be wrong while its solver
succeeds: `wmrjax.identification.verdict` judges it.

The local solve is one of several: the global search (`wmrjax.identification.search`,
on the equation error: the slip and disturbance frequencies over a grid, the robot from
several scales) gives the starting points; each start is solved on the windows not held
out (every `HOLD_OUT`-th is), with one compiled program for every start and stage (the
log and each window's weight are its arguments); the held-out windows' states are then
fitted with θ held, to judge the fit on windows it did not see; and the best start is
solved again on every window, which gives the estimates and standard errors.
"""

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax.identification.dynamics import dynamics_of
from wmrjax.identification.leaves import DEFAULT_LEAVES, SEARCH_LEAVES, slip_model, space_of
from wmrjax.identification.noise_level import noise_from_log
from wmrjax.identification.prediction import predictions
from wmrjax.identification.replay import replay
from wmrjax.identification.result import Identification, LocalSolve
from wmrjax.identification.search import Search, equation_data, natural_frequencies
from wmrjax.identification.windows import (
    DEFAULT_HOLD,
    TORQUE_CURVATURE,
    Windows,
    speed_floor,
)
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.model.scenario import Scenario
from wmrjax.search.scenario_space import ScenarioSpace

SILENT_AMPLITUDE = 0.02  # m/s or N·m: a sinusoid this small is taken as absent
HOLD_OUT = 5  # every 5th window is held out of the local solves, to judge them
SINGULAR = 1e-10  # eigenvalue of the scaled JᵀJ, relative to its largest, counted as 0
BOX_TOLERANCE = 1e-3  # of an entry's box width (search coordinates): nearer a bound is on it


def natural(space: ScenarioSpace, theta: Array) -> Array:
    """The entries of θ in natural units (size,), in the order of `space.names()`."""
    return jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(space.params.to_params(theta))])


class _Local(NamedTuple):
    """One local solve: how it started, its cost ½‖r‖², its z, its evaluations."""

    label: str
    cost: float
    z: np.ndarray
    evaluations: int


def _near_bound(theta: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(size,) bool: entries within `BOX_TOLERANCE` of their box width from a bound (at
    it, for a box unbounded on one side); the solver's active set names only the
    bounds it holds exactly."""
    width = high - low
    margin = np.where(np.isfinite(width), BOX_TOLERANCE * width, 0.0)
    return (theta - low <= margin) | (high - theta <= margin)


def check_identify(
    log: RobotLog,
    base: Scenario,
    leaves=DEFAULT_LEAVES,
    *,
    noise: LogNoise | None = None,
    window: float = 0.5,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
    hold: str = DEFAULT_HOLD,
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
    noise = noise_from_log(log) if noise is None else noise
    noise.check()
    return space_of(leaves, base), Windows.of(log, window, noise, torque_curvature, hold)


def identify(
    log: RobotLog,
    base: Scenario,
    leaves=None,
    *,
    plant: Plant = PaperPlant(),
    noise: LogNoise | None = None,
    window: float = 0.5,
    substeps: int = 2,
    torque_curvature: float = TORQUE_CURVATURE,
    hold: str = DEFAULT_HOLD,
    max_evaluations: int = 100,
    on_evaluation: Callable[[float], None] | None = None,
    search: bool = False,
    starts: int | None = None,
    hold_out: int = HOLD_OUT,
) -> Identification:
    """Fit `leaves` of `base` to `log` (see the module docstring); `verdict` judges it.

    base: a single `Scenario`, the model before identification (its fitted leaves the
    starting point; its target and controller model are not used); leaves: leaf paths
    (boxes from `default_domain`) or a `ScenarioSpace` over base (None: `DEFAULT_LEAVES`,
    the slips' and disturbance's frequencies held at the base's; with search,
    `SEARCH_LEAVES`, which fits them too); plant: the model's
    dynamics; noise: the log's noise levels, which weigh the residuals (None: read off
    the log, `noise_from_log`); window: s, the length of each free-start window;
    substeps: RK4 steps per sample interval; torque_curvature: N·m, with hold "linear",
    windows whose logged torque has a larger second difference are left out (fast
    torques that the log's samples do not resolve, e.g. a transient); hold: the torque
    between samples, "zoh" (held, as a digital controller applies it) or "linear";
    max_evaluations: of the residuals, for scipy, per local solve; on_evaluation: called
    with the cost ½‖r‖² (r: the residuals over their noise) after each of the solver's
    evaluations; search: start the local solves from the global search
    (`wmrjax.identification.search`; False: from the base alone); starts: local solves
    (>= 1; None: 2 with search, else 1; with 2 or more the verdict can tell a log that
    does not pin the robot);
    hold_out: every hold_out-th window is left out of the local solves and judged after
    (0: none), then every window is fitted from the best.
    """
    import scipy.optimize  # here: `import wmrjax` need not load it

    if leaves is None:
        leaves = SEARCH_LEAVES if search else DEFAULT_LEAVES
    if starts is None:
        starts = 2 if search else 1
    if starts < 1 or hold_out < 0:
        raise ValueError(f"need starts >= 1 and hold_out >= 0, got {starts}, {hold_out}")

    started = time.perf_counter()
    space, data = check_identify(
        log,
        base,
        leaves,
        noise=noise,
        window=window,
        substeps=substeps,
        torque_curvature=torque_curvature,
        hold=hold,
        max_evaluations=max_evaluations,
    )
    count, width = data.t.shape
    size = space.size
    arrays = tuple(jnp.asarray(a) for a in (data.t, data.torque, data.measured, data.sigma))

    def window_residual(state0, theta, t, torque, measured, sigma):
        states = replay(space.scenario(theta), plant, state0, t, torque, substeps, hold)
        return ((states - measured) / sigma).ravel()

    every = jax.vmap(window_residual, in_axes=(0, None, 0, 0, 0, 0))
    jacobians = jax.vmap(jax.jacfwd(window_residual, argnums=(0, 1)), in_axes=(0, None, 0, 0, 0, 0))
    # the log is an argument, not a constant: the same program for every log of its shape
    # and each window's weight (1 fitted, 0 held out) too: one program for every stage
    residual_fn = jax.jit(
        lambda z, w, *a: (every(z[size:].reshape(count, 5), z[:size], *a) * w[:, None]).ravel()
    )
    blocks_fn = jax.jit(
        lambda z, w, *a: tuple(
            b * w[:, None, None] for b in jacobians(z[size:].reshape(count, 5), z[:size], *a)
        )
    )
    every_window = np.ones(count)

    def residuals(z, weight=every_window):
        return np.asarray(residual_fn(jnp.asarray(z), jnp.asarray(weight), *arrays))

    def jacobian(z, weight=every_window):
        by_state, by_theta = (
            np.asarray(b) for b in blocks_fn(jnp.asarray(z), jnp.asarray(weight), *arrays)
        )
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

    def solve(start, weight, moved):
        """scipy's local solve from z = start, the entries `moved` free, windows weighed."""

        def full(z_free):
            z = start.copy()
            z[moved] = z_free
            return z

        def solver_residuals(z_free):
            r = residuals(full(z_free), weight)
            if on_evaluation is not None:
                on_evaluation(0.5 * float(r @ r))
            return r

        fit = scipy.optimize.least_squares(
            solver_residuals,
            np.clip(start[moved], bounds[0][moved], bounds[1][moved]),
            jac=lambda zf: jacobian(full(zf), weight)[:, moved],
            bounds=(bounds[0][moved], bounds[1][moved]),
            method="trf",
            x_scale="jac",
            max_nfev=max_evaluations,
        )
        return fit, full(fit.x)

    held = held_out_windows(count, hold_out)
    window_states = np.repeat(np.arange(count), 5)
    points = _starts(
        space, plant, log, data, search, starts, z0[:size], low, high, torque_curvature
    )
    # a sinusoid the search found (next to) absent: its frequency and phase, which the
    # log cannot see, are held where the search left them
    free[:size] &= ~silent_sinusoids(space, points[0][0])
    fitted_free = free & np.concatenate([np.ones(size, bool), ~held[window_states]])
    local = []
    for theta_start, label in points:  # every start on the fitted windows: one program
        fit, z = solve(np.concatenate([theta_start, z0[size:]]), 1.0 * ~held, fitted_free)
        local.append(_Local(label, 0.5 * float(fit.fun @ fit.fun), z, int(fit.nfev)))
    best = min(local, key=lambda f: f.cost if np.isfinite(f.cost) else np.inf)
    evaluations = sum(f.evaluations for f in local)
    held_rms = fitted_rms = None
    if held.any():  # the held-out windows' states only, the fit's θ held
        held_free = np.concatenate([np.zeros(size, bool), held[window_states]])
        fit, z_held = solve(best.z, 1.0 * held, held_free)
        evaluations += int(fit.nfev)
        held_rms = _channel_rms(residuals(z_held, 1.0 * held), count, width, held, data)
        fitted_rms = _channel_rms(residuals(best.z, 1.0 * ~held), count, width, ~held, data)
        best = best._replace(z=np.where(held_free, z_held, best.z))
    fit, z = solve(best.z, every_window, free)  # every window, from the best start
    evaluations += int(fit.nfev)
    theta = jnp.asarray(z[:size])
    covariance = np.zeros((len(z), len(z)))
    logged = np.repeat(data.observed.ravel(), 5)  # rows of logged samples (not gaps' nodes)
    covariance[np.ix_(free, free)], seen = _covariance(
        jacobian(z)[np.ix_(logged, free)], fit.fun[logged]
    )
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
    weighted = residuals(z).reshape(count, width, 5)[data.observed]
    error = weighted * data.sigma[data.observed]
    # the base's leaves with the windows' states found: the first logged states' noise
    # would carry through each window (≈ 1.4 noise levels for a base that is the truth)
    base_weighted = residuals(np.concatenate([z0[:size], z[size:]]))
    base_weighted = base_weighted.reshape(count, width, 5)[data.observed]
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
        residual_rms_sigma=np.sqrt(np.mean(weighted**2, axis=0)),
        base_residual_rms_sigma=np.sqrt(np.mean(base_weighted**2, axis=0)),
        prediction=predictions(base, scenario, log, plant, substeps, torque_curvature, hold),
        replay_t=data.t[data.observed],
        replay=data.measured[data.observed] + error,
        measured=data.measured[data.observed],
        windows=count,
        windows_left_out=data.left_out,
        samples=data.samples_used,
        samples_left_out=data.samples_left_out,
        gaps_bridged=data.gaps_bridged,
        noise=data.noise,
        torque_hold=data.hold,
        evaluations=evaluations,
        wall_s=time.perf_counter() - started,
        converged=bool(fit.status > 0),
        at_bound=_scatter(fit.active_mask != 0, free)[:size] | _near_bound(z[:size], low, high),
        solver=str(fit.message),
        starts=tuple(
            LocalSolve(
                f.label,
                f.cost,
                np.asarray(dynamics_of(space.scenario(jnp.asarray(f.z[:size])).robot)),
                natural_frequencies(space, f.z[:size]),
            )
            for f in local
        ),
        held_out_rms_sigma=held_rms,
        fitted_rms_sigma=fitted_rms,
        slip_model=slip_model(space, theta),
        degrees_of_freedom=int(logged.sum() - free.sum()),
    )


def silent_sinusoids(space: ScenarioSpace, theta) -> np.ndarray:
    """(size,) bool: the frequency and phase entries of the sinusoid channels whose
    amplitude at θ is below `SILENT_AMPLITUDE` (m/s or N·m)."""
    names = space.names()
    index = {name: i for i, name in enumerate(names)}
    values = np.asarray(natural(space, jnp.asarray(theta)))
    silent = np.zeros(len(names), bool)
    for name, i in index.items():
        prefix, _, rest = name.partition(".amp")
        if not rest or abs(values[i]) >= SILENT_AMPLITUDE:
            continue
        for part in ("freq", "phase"):
            j = index.get(f"{prefix}.{part}{rest}")
            if j is not None:
                silent[j] = True
    return silent


def held_out_windows(count: int, every: int) -> np.ndarray:
    """(count,) bool: every `every`-th window from the (every // 2)-th, held out of the
    fit to judge it (none where every is 0 or fewer than 2·every windows)."""
    held = np.zeros(count, bool)
    if every and count >= 2 * every:
        held[every // 2 :: every] = True
    return held


def _channel_rms(weighted, count, width, windows, data) -> np.ndarray:
    """(5,) RMS per channel of the residuals over noise of the logged samples of `windows`."""
    rows = weighted.reshape(count, width, 5)[windows][data.observed[windows]]
    return np.sqrt(np.mean(rows**2, axis=0))


def _starts(space, plant, log, data, search, count, origin, low, high, curvature):
    """[(θ, label)]: the search's starting points (`wmrjax.identification.search`), or
    the base's alone; with fewer distinct than `count`, the best again with the robot's
    entries doubled, so that two local solves test whether the log pins the robot."""
    points = [(origin, "the base")]
    if search:
        try:
            held = math.inf if data.hold == "zoh" else curvature  # a held torque is exact
            equations = equation_data(log, data.noise, held, speed_floor(log))
        except ValueError as exc:  # a log too short to smooth: the base alone
            points = [(origin, f"the base ({exc})")]
        else:
            found = Search(space, plant).starts(equations, count)
            points = [(s.theta, f"search, {s.label}") for s in found]
    if len(points) < count:
        robot = np.array([n.startswith("robot.") for n in space.names()])
        doubled = np.clip(points[0][0] + np.log(2.0) * robot, low, high)
        points.append((doubled, f"{points[0][1]}, robot doubled"))
    return points[:count]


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
