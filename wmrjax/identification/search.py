"""The global search before identification's local solves: starting points found on the
equation error, with the slip and disturbance frequencies scanned over a grid.

The equation error compares the log's pose and wheel speeds, smoothed and differentiated
(Savitzky–Golay over `SMOOTHING` s), with the plant's rates at the smoothed states under
the logged torques: no integration, a plant call per sample, so a whole grid of
frequencies is scored in one vmapped program. Each sinusoid channel (γ̇_R, γ̇_L, η̇, τ_d1,
τ_d2) in turn is set to every frequency of `FREQUENCY_GRID` (from two phases, 0 and π/2)
while every other entry moves by `INNER_STEPS` Levenberg–Marquardt steps; the best
frequency stays, and the scan runs over the channels `PASSES` times. A channel whose
sinusoid does not explain the log is then taken out, by backward elimination: zeroed (the
other entries solved again), ‖r‖² must rise by `SIGNIFICANCE` residual variances or more
(the large-sample χ² test of the nested fit, 3 degrees of freedom: amplitude, phase and
frequency; nominally at 0.999, less after the best of the grid's frequencies), so that a
constant channel is not given a sinusoid that fits noise. A last
Levenberg–Marquardt run frees the frequencies too (not those taken out), from each of
`MASS_STARTS` (the robot's entries scaled). The local solves
(`wmrjax.identification.identify`) start from what this finds; the equation error itself
is biased by the smoothing and is never the fit.
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax.identification.windows import state_sigma, torque_second_difference
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.simulated_log import LogNoise
from wmrjax.model.plants import Plant
from wmrjax.model.signals import signals_at
from wmrjax.search.scenario_space import ScenarioSpace

FREQUENCY_GRID = np.round(np.arange(0.1, 2.0001, 0.1), 10)  # rad/s, scanned per channel
AMPLITUDE_START = 0.1  # m/s or N·m: a channel's amplitude to start from, if 0
MASS_STARTS = (0.5, 1.0, 2.0)  # the robot's entries scaled, for the last run
SMOOTHING = 0.3  # s, the Savitzky–Golay window of the equation error
INNER_STEPS = 6  # Levenberg–Marquardt steps per scanned frequency
FINAL_STEPS = 25  # of the first run (frequencies held) and the last (all entries free)
BATCH = len(FREQUENCY_GRID)  # points per run: the grid, the first run's robots, the mass starts
DAMPING = 1e-2  # Levenberg–Marquardt's first damping, relative to JᵀJ's diagonal
PASSES = 2  # scans over the channels
CHANNELS = (("slip", 3), ("disturbance", 2))  # sinusoids: leaf prefix, channels
DECIMATION = 0.2  # s between the samples kept: the smoothed ones are correlated closer
MIN_SAMPLES = 100  # the decimation keeps at least about these many, where the log holds them
BRIDGED = 3.5  # median steps: a longer interval (3 or more rows dropped) is not interpolated
SIGNIFICANCE = 16.27  # residual variances of ‖r‖² a sinusoid must explain: χ²₃'s 0.999 quantile


class Start(NamedTuple):
    """A starting point of the local solves.

    Attributes:
        theta: (size,) search coordinates of the space.
        cost: ½‖r‖² of the equation error there.
        label: how it was found ("robot 2x", ...), and the channels taken out.
    """

    theta: np.ndarray
    cost: float
    label: str


class EquationData(NamedTuple):
    """The log as the equation error uses it: n samples.

    t: (n,) s from the log's first sample; state: (n, 5) smoothed pose and wheel speeds;
    rate: (n, 5) their derivatives; torque: (n, 2) N·m; sigma: (n, 5) the derivatives'
    noise standard deviations.
    """

    t: np.ndarray
    state: np.ndarray
    rate: np.ndarray
    torque: np.ndarray
    sigma: np.ndarray


def equation_data(
    log: RobotLog, noise: LogNoise, torque_curvature: float, speed_floor: float
) -> EquationData:
    """The samples of `log`, on a uniform grid at its median step (a dropped row bridged
    by linear interpolation), whose Savitzky–Golay window spans no gap longer than
    `BRIDGED` steps and no torque faster than `torque_curvature` N·m of second
    difference (`wmrjax.identification.windows.torque_second_difference`; inf: none,
    for a held torque); noise: the log's levels; speed_floor: rad/s, the wheel-speed
    noise floor (as the windows weigh it)."""
    from scipy.signal import savgol_coeffs, savgol_filter

    step = log.sample_step
    t = step * np.arange(int(round((log.t[-1] - log.t[0]) / step)) + 1)
    width = max(5, 2 * int(round(SMOOTHING / step / 2)) + 1)
    if len(t) < 2 * width:
        raise ValueError(f"the log holds {len(log.t)} samples: too few for a search")
    logged = np.concatenate([log.pose, log.wheel_speed, log.torque], axis=1)
    columns = [np.interp(t, log.t - log.t[0], x) for x in logged.T]
    uniform = np.stack(columns, axis=1)
    measured, torque = uniform[:, :5], uniform[:, 5:]
    state = savgol_filter(measured, width, 2, axis=0, mode="interp")
    rate = savgol_filter(measured, width, 2, deriv=1, delta=step, axis=0, mode="interp")
    gain = float(np.linalg.norm(savgol_coeffs(width, 2, deriv=1, delta=step)))
    sigma = gain * state_sigma(noise, state, speed_floor)
    resampled = log._replace(t=t, pose=measured[:, :3], wheel_speed=measured[:, 3:], torque=torque)
    bad = torque_second_difference(resampled) > torque_curvature
    long_gaps = np.flatnonzero(np.diff(log.t) > BRIDGED * step)
    for i in long_gaps:  # no derivative across a gap that interpolation cannot bridge
        inside = (t > log.t[i] - log.t[0]) & (t < log.t[i + 1] - log.t[0])
        bad |= inside
    half = width // 2
    spread = np.convolve(bad.astype(float), np.ones(width), mode="same") > 0
    spread[:half] = spread[-half:] = True
    keep = ~spread & np.all(sigma > 0, axis=1)
    stride = max(1, min(int(round(DECIMATION / step)), int(keep.sum()) // MIN_SAMPLES))
    keep[np.arange(len(keep)) % stride != 0] = False
    if keep.sum() < 10:
        raise ValueError("the log holds too few samples with resolved torques for a search")
    return EquationData(t[keep], state[keep], rate[keep], torque[keep], sigma[keep])


def _channel_entries(space: ScenarioSpace) -> list[tuple[int, int | None, int | None]]:
    """(freq, phase, amp) indices into θ of each sinusoid channel whose frequency is fitted."""
    names = space.names()
    index = {name: i for i, name in enumerate(names)}
    found = []
    for prefix, count in CHANNELS:
        for k in range(1, count + 1):
            freq = index.get(f"{prefix}.freq{k}")
            if freq is not None:
                found.append((freq, index.get(f"{prefix}.phase{k}"), index.get(f"{prefix}.amp{k}")))
    return found


def _robot_entries(space: ScenarioSpace) -> np.ndarray:
    """(size,) bool: the θ entries of the robot's masses and inertias (log coordinates)."""
    return np.array([name.startswith("robot.") for name in space.names()])


class Search:
    """The equation-error programs of one space and plant, compiled once: every log of
    the same sample count evaluates them again."""

    def __init__(self, space: ScenarioSpace, plant: Plant):
        self.space, self.plant = space, plant
        self.pairs = [
            (p, a) for _, p, a in _channel_entries(space) if p is not None and a is not None
        ]
        low, high = space.box()
        for phase, amp in self.pairs:  # (a, b) = amp·(cos φ, sin φ), within amp's box
            bound = max(abs(low[amp]), abs(high[amp]))
            low[[phase, amp]], high[[phase, amp]] = -bound, bound
        low, high = jnp.asarray(low), jnp.asarray(high)

        def residual(theta, t, state, rate, torque, sigma):
            scenario = space.scenario(self._polar(theta))

            def one(ti, yi, taui):
                pose_dot, accel = plant(
                    signals_at(scenario, ti), yi[:3], yi[3:], taui, scenario.robot
                )
                return jnp.concatenate([pose_dot, accel])

            predicted = jax.vmap(one)(t, state, torque)
            return ((predicted - rate) / sigma).ravel()

        def solve(theta, free, steps, *data):
            """Levenberg–Marquardt on the entries where free is 1, `steps` steps."""

            def cost(th):
                r = residual(th, *data)
                return 0.5 * jnp.sum(jnp.where(jnp.isfinite(r), r, 1e150) ** 2)

            def step(_, carry):
                th, damping, c = carry
                r = residual(th, *data)
                jac = jax.jacfwd(residual)(th, *data) * free[None, :]
                hessian, gradient = jac.T @ jac, jac.T @ r
                diagonal = jnp.diag(hessian) + 1e-12 * jnp.max(jnp.diag(hessian)) + 1e-300
                system = hessian + damping * jnp.diag(diagonal) + jnp.diag(1.0 - free)
                new = jnp.clip(th - jnp.linalg.solve(system, gradient), low, high)
                new_cost = cost(new)
                better = new_cost < c  # NaN: not better
                return (
                    jnp.where(better, new, th),
                    jnp.where(better, damping * 0.3, damping * 4.0),
                    jnp.where(better, new_cost, c),
                )

            start = (theta, jnp.asarray(DAMPING), cost(theta))
            th, _, c = jax.lax.fori_loop(0, steps, step, start)
            return th, c

        batch = jax.vmap(solve, in_axes=(0, 0, None, None, None, None, None, None))
        self.solve_batch = jax.jit(batch)  # one program: every batch is BATCH points

    def starts(self, data: EquationData, count: int) -> list[Start]:
        """Up to `count` starting points, best (lowest equation error) first, distinct."""
        arrays = tuple(jnp.asarray(a) for a in data)
        size = self.space.size
        channels = _channel_entries(self.space)
        robot = _robot_entries(self.space)
        theta = self._cartesian(np.asarray(self.space.origin()))
        fixed_freq = np.ones(size)
        for freq, phase, amp in channels:
            fixed_freq[freq] = 0.0
            if phase is not None and amp is not None and np.hypot(theta[phase], theta[amp]) == 0:
                theta[amp] = AMPLITUDE_START  # a = amp: cos 0; b = 0
        spread = np.repeat(theta[None], BATCH, axis=0)
        spread[:, robot] += np.log(np.geomspace(0.3, 3.0, BATCH))[:, None]
        thetas, costs = self._run(spread, fixed_freq, FINAL_STEPS, arrays)
        theta = thetas[int(np.nanargmin(costs))]
        for _ in range(PASSES if channels else 0):
            for freq, _, _ in channels:
                candidates = np.repeat(theta[None], BATCH, axis=0)
                candidates[:, freq] = FREQUENCY_GRID
                thetas, costs = self._run(candidates, fixed_freq, INNER_STEPS, arrays)
                theta = thetas[int(np.nanargmin(costs))]
        theta, free, absent = self._without_silent_channels(theta, fixed_freq, arrays)
        scaled = np.repeat(theta[None], BATCH, axis=0)
        scaled[: len(MASS_STARTS), robot] += np.log(MASS_STARTS)[:, None]
        thetas, costs = self._run(scaled, free, FINAL_STEPS, arrays)
        thetas, costs = thetas[: len(MASS_STARTS)], costs[: len(MASS_STARTS)]
        low, high = self.space.box()
        without = f", without {', '.join(absent)}" if absent else ""
        found = [
            Start(
                np.clip(np.asarray(self._polar(t)), low, high), float(c), f"robot {f:g}x{without}"
            )
            for t, c, f in zip(thetas, costs, MASS_STARTS, strict=True)
        ]
        found.sort(key=lambda s: s.cost if np.isfinite(s.cost) else math.inf)
        return _distinct(found, self.space)[:count]

    def _without_silent_channels(self, theta, fixed_freq, arrays):
        """(θ, the entries the last run frees, the amplitude names of the channels taken
        out), by backward elimination: each channel still in zeroed in turn (one batch,
        the rest solved again with the frequencies held); the least significant is taken
        out where ‖r‖² rises by less than `SIGNIFICANCE` residual variances, and the others
        are tested again without it. A channel without both an amplitude and a phase
        entry is not tested."""
        names, size = self.space.names(), self.space.size
        channels = [(f, p, a) for f, p, a in _channel_entries(self.space) if p is not None]
        channels = [channel for channel in channels if channel[2] is not None]
        rows = int(arrays[2].size)  # the residual's entries: samples × 5 channels
        held, free, absent = fixed_freq.copy(), np.ones(size), []
        while channels:
            candidates = np.repeat(theta[None], BATCH, axis=0)
            frees = np.repeat(held[None], BATCH, axis=0)
            for k, (_, phase, amp) in enumerate(channels, start=1):
                candidates[k, [phase, amp]] = 0.0
                frees[k, [phase, amp]] = 0.0
            thetas, costs = self._run(candidates, frees, FINAL_STEPS, arrays)
            variance = 2.0 * costs[0] / max(rows - size, 1)
            rises = 2.0 * (costs[1 : len(channels) + 1] - costs[0]) / variance
            theta = thetas[0]
            if not np.any(rises < SIGNIFICANCE):  # NaN: kept
                break
            k = int(np.nanargmin(rises))
            freq, phase, amp = channels.pop(k)
            theta = thetas[k + 1]
            held[[phase, amp]] = 0.0
            free[[freq, phase, amp]] = 0.0
            absent.append(names[amp])
        return theta, free, absent

    def _polar(self, theta):
        """θ with each channel's (a, b) back as (amp, phase): amp sin(ωt + φ) = a sin ωt +
        b cos ωt."""
        theta = jnp.asarray(theta)
        for phase, amp in self.pairs:
            a, b = theta[amp], theta[phase]
            radius = jnp.sqrt(a**2 + b**2 + 1e-30)
            theta = theta.at[amp].set(radius).at[phase].set(jnp.arctan2(b, a + 1e-30))
        return theta

    def _cartesian(self, theta: np.ndarray) -> np.ndarray:
        """θ with each channel's (amp, phase) as (a, b) (`_polar`'s inverse)."""
        theta = theta.copy()
        for phase, amp in self.pairs:
            amp_, phi = theta[amp], theta[phase]
            theta[amp], theta[phase] = amp_ * np.cos(phi), amp_ * np.sin(phi)
        return theta

    def _run(self, thetas, free, steps, arrays):
        """LM from each of the BATCH points, `free` (size,) for all or (BATCH, size) each."""
        frees = np.broadcast_to(free, np.shape(thetas))
        th, c = self.solve_batch(jnp.asarray(thetas), jnp.asarray(frees), steps, *arrays)
        return np.array(th), np.asarray(c)


def _distinct(starts: list[Start], space: ScenarioSpace, tolerance: float = 0.02) -> list[Start]:
    """starts without those within `tolerance` (search coordinates, relative to the box
    width) of an earlier one on every entry."""
    low, high = space.box()
    width = np.where(np.isfinite(high - low), high - low, 1.0)
    kept: list[Start] = []
    for s in starts:
        if all(np.any(np.abs(s.theta - k.theta) > tolerance * width) for k in kept):
            kept.append(s)
    return kept


def natural_frequencies(space: ScenarioSpace, theta: Array) -> dict[str, float]:
    """The fitted frequencies of θ by entry name, rad/s."""
    names = space.names()
    values = np.asarray(
        jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(space.to_params(theta))])
    )
    return {n: float(v) for n, v in zip(names, values, strict=True) if ".freq" in n}
