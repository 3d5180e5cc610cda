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
"""

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax.identification.dynamics import dynamics_of
from wmrjax.identification.leaves import DEFAULT_LEAVES, space_of
from wmrjax.identification.prediction import predictions
from wmrjax.identification.replay import replay
from wmrjax.identification.result import Identification
from wmrjax.identification.windows import TORQUE_CURVATURE, Windows
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise
from wmrjax.model.plants import PaperPlant, Plant
from wmrjax.model.scenario import Scenario
from wmrjax.search.scenario_space import ScenarioSpace

SINGULAR = 1e-10  # eigenvalue of the scaled JᵀJ, relative to its largest, counted as 0
BOX_TOLERANCE = 1e-3  # of an entry's box width (search coordinates): nearer a bound is on it


def natural(space: ScenarioSpace, theta: Array) -> Array:
    """The entries of θ in natural units (size,), in the order of `space.names()`."""
    return jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(space.params.to_params(theta))])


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
    return space_of(leaves, base), Windows.of(log, window, noise, torque_curvature)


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
        prediction=predictions(base, scenario, log, plant, substeps, torque_curvature),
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
