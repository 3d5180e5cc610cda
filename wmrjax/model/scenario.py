"""Scenarios: wheel slips, disturbance torque, target motion, initial pose, models.

A `Scenario` is a pytree of arrays describing one experiment. Batches are the
same pytree with a leading axis on every leaf (`sample_scenarios`,
`stack_scenarios`), ready for `jax.vmap(..., in_axes=(None, 0))`.
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax.model.robot import INERTIAL_FIELDS, RobotParams

ESTIMATE_FACTOR = 0.8  # default controller model: 80 % of the true masses and inertias


class SlipProfile(NamedTuple):
    """Slip velocities (γ̇_R, γ̇_L, η̇), m/s, switched on between t_on and t_off.

    value = window(t)·(bias + amp·sin(freq·t + phase)). The window rises from 0
    to 1 over [t_on, t_on + ramp] and falls over [t_off - ramp, t_off], each
    edge a C¹ cubic (smoothstep), so the slips and the losses are differentiable
    in t_on and t_off; a window shorter than 2·ramp never reaches 1 (the edges
    overlap). ramp = 0 (the default) is a hard step: the slip velocity jumps,
    the acceleration gets no impulse, and the derivatives in t_on, t_off are 0.

    A profile may add K knots (`with_knots`): values at t = 0, knot_step, …,
    (K - 1)·knot_step, joined by smoothsteps (C¹, flat at each knot, so the slip
    acceleration is continuous) and held at the last value after; not windowed.
    The largest slip rate between knots i and i + 1 is 1.5·|Δ value|/knot_step.

    Attributes:
        bias: (3,) m/s.
        amp: (3,) m/s.
        freq: (3,) rad/s.
        phase: (3,) rad.
        t_on: () s, the slips start here.
        t_off: () s, and end here (+inf: never).
        ramp: () s, ≥ 0, the duration of each edge of the window.
        knots: (K, 3) m/s, K ≥ 2, the knot values added to the sinusoid; None: none.
        knot_step: () s, > 0, the time between knots; None with knots None.
    """

    bias: Array
    amp: Array
    freq: Array
    phase: Array
    t_on: Array
    t_off: Array
    ramp: Array = 0.0
    knots: Array | None = None
    knot_step: Array | None = None


class Sinusoid(NamedTuple):
    """bias + amp·sin(freq·t + phase), per channel: the disturbance τ_d.

    Attributes:
        bias: (2,) N·m.
        amp: (2,) N·m.
        freq: (2,) rad/s.
        phase: (2,) rad.
    """

    bias: Array
    amp: Array
    freq: Array
    phase: Array


class Target(NamedTuple):
    """Target point D: p_D(t) = p0 + vel·t + amp·sin(freq·t + phase), m, per axis.

    The robot tracks it with the point P a distance c ahead of its axle
    (`Trajectory.point`). A target on the robot's axle line at t = 0 (for example
    p0 at the robot's own position) makes h of (14) singular: with the paper's
    kinematic law such a rollout is flagged `Reason.SINGULAR` at t = 0.

    Attributes:
        p0: (2,) m, position at t = 0 (world frame).
        vel: (2,) m/s, constant drift.
        amp: (2,) m, oscillation amplitude per axis.
        freq: (2,) rad/s.
        phase: (2,) rad.
    """

    p0: Array
    vel: Array
    amp: Array
    freq: Array
    phase: Array


class Scenario(NamedTuple):
    """One simulated experiment; the robot starts at rest at `pose0`.

    A batch is the same pytree with a leading axis on every leaf.

    Attributes:
        slip: `SlipProfile`, the wheel slips.
        disturbance: `Sinusoid`, τ_d in N·m.
        target: `Target`.
        pose0: (3,) (x_M m, y_M m, θ rad), the initial pose.
        robot: `RobotParams`, the true plant.
        estimate: `RobotParams`, the controllers' model (M̂, B̂, geometry).
    """

    slip: SlipProfile
    disturbance: Sinusoid
    target: Target
    pose0: Array
    robot: RobotParams
    estimate: RobotParams


def _edge(elapsed: Array, ramp: Array) -> tuple[Array, Array]:
    """Smoothstep from 0 to 1 over `ramp` s of elapsed time, and its derivative in 1/s."""
    smooth = ramp > 0
    width = jnp.where(smooth, ramp, 1.0)
    u = jnp.clip(elapsed, 0.0, width) / width  # clip first: no inf·0 in the gradient
    value = jnp.where(smooth, u**2 * (3 - 2 * u), (elapsed > 0).astype(u.dtype))
    rate = jnp.where(smooth, 6 * u * (1 - u) / width, 0.0)
    return value, rate


def slip_at(slip: SlipProfile, t: Array) -> tuple[Array, Array]:
    """Slip velocities (3,) m/s and their exact time derivatives (3,) m/s² at time t.

    With ramp = 0 the switch is a step in velocity that adds no impulse to the
    acceleration.
    """
    arg = slip.freq * t + slip.phase
    return slip_with_phase(slip, t, jnp.sin(arg), jnp.cos(arg))


def slip_with_phase(slip: SlipProfile, t: Array, sin: Array, cos: Array) -> tuple[Array, Array]:
    """`slip_at` given sin and cos (3,) of the sinusoid's argument freq·t + phase at t."""
    rise, rise_rate = _edge(t - slip.t_on, slip.ramp)
    fall, fall_rate = _edge(slip.t_off - t, slip.ramp)
    window, window_rate = rise * fall, rise_rate * fall - rise * fall_rate
    base = slip.bias + slip.amp * sin
    vel = window * base
    acc = window_rate * base + window * slip.amp * slip.freq * cos
    if slip.knots is None:
        return vel, acc
    knot_vel, knot_acc = _knot_profile(slip.knots, slip.knot_step, t)
    return vel + knot_vel, acc + knot_acc


def _knot_profile(knots: Array, step: Array, t: Array) -> tuple[Array, Array]:
    """The knots' smoothstep profile (3,) m/s and its time derivative (3,) m/s² at t."""
    position = jnp.clip(t / step, 0.0, knots.shape[0] - 1.0)
    index = jnp.minimum(jnp.floor(position), knots.shape[0] - 2).astype(jnp.int32)
    u = position - index
    jump = knots[index + 1] - knots[index]
    vel = knots[index] + jump * u**2 * (3 - 2 * u)
    acc = jump * 6 * u * (1 - u) / step  # 0 outside the knots, where u is 0 or 1
    return vel, acc


def with_knots(scenario: Scenario, count: int, step: float, values=None) -> Scenario:
    """The scenario with `count` slip knots every `step` s (values (count, 3) m/s, default 0)
    added to its slips; on a batch, the same knots for every scenario."""
    if count < 2 or not step > 0:
        raise ValueError(f"knots need count >= 2 and step > 0, got count={count}, step={step}")
    values = jnp.zeros((count, 3)) if values is None else values
    knots = float_array(values)
    if knots.shape != (count, 3):
        raise ValueError(f"knot values must have shape ({count}, 3), got {knots.shape}")
    batch = jnp.shape(scenario.slip.t_on)
    slip = scenario.slip._replace(
        knots=jnp.broadcast_to(knots, (*batch, count, 3)),
        knot_step=jnp.broadcast_to(float_array(step), batch),
    )
    return scenario._replace(slip=slip)


def sinusoid_at(wave: Sinusoid, t: Array) -> Array:
    """Value of a `Sinusoid` at time t."""
    return sinusoid_with_phase(wave, jnp.sin(wave.freq * t + wave.phase))


def sinusoid_with_phase(wave: Sinusoid, sin: Array) -> Array:
    """`sinusoid_at` given sin (2,) of the argument freq·t + phase at t."""
    return wave.bias + wave.amp * sin


def target_at(target: Target, t: Array) -> tuple[Array, Array, Array]:
    """Target position (2,) m, velocity (2,) m/s and acceleration (2,) m/s² at t."""
    arg = target.freq * t + target.phase
    return target_with_phase(target, t, jnp.sin(arg), jnp.cos(arg))


def target_with_phase(
    target: Target, t: Array, sin: Array, cos: Array
) -> tuple[Array, Array, Array]:
    """`target_at` given sin and cos (2,) of the argument freq·t + phase at t."""
    pos = target.p0 + target.vel * t + target.amp * sin
    vel = target.vel + target.amp * target.freq * cos
    acc = -target.amp * target.freq**2 * sin
    return pos, vel, acc


def float_array(x) -> Array:
    """x as an array of the default float dtype (float64 with x64 enabled)."""
    return jnp.asarray(x, dtype=jnp.result_type(float))


def _robot_arrays(robot: RobotParams) -> RobotParams:
    return RobotParams(*(float_array(v) for v in robot))


def paper_scenario() -> Scenario:
    """Section 4 of the paper, exactly.

    Slips [2 sin t, 1.5 cos 0.5t, 0.5] m/s for t > 2 s; τ_d = [3 + sin 0.5t,
    2.5 + cos 0.4t] N·m; target x_D = 4 + 0.5t, y_D = -0.5 + 0.25t; robot at rest
    at the origin with θ = 0; controller model at 80 % of the inertial parameters.
    """
    robot = RobotParams()
    return Scenario(
        slip=SlipProfile(
            bias=float_array([0.0, 0.0, 0.5]),
            amp=float_array([2.0, 1.5, 0.0]),
            freq=float_array([1.0, 0.5, 0.0]),
            phase=float_array([0.0, math.pi / 2, 0.0]),
            t_on=float_array(2.0),
            t_off=float_array(math.inf),
            ramp=float_array(0.0),
        ),
        disturbance=Sinusoid(
            bias=float_array([3.0, 2.5]),
            amp=float_array([1.0, 1.0]),
            freq=float_array([0.5, 0.4]),
            phase=float_array([0.0, math.pi / 2]),
        ),
        target=Target(
            p0=float_array([4.0, -0.5]),
            vel=float_array([0.5, 0.25]),
            amp=float_array([0.0, 0.0]),
            freq=float_array([0.0, 0.0]),
            phase=float_array([0.0, 0.0]),
        ),
        pose0=float_array([0.0, 0.0, 0.0]),
        robot=_robot_arrays(robot),
        estimate=_robot_arrays(robot.scaled_inertia(ESTIMATE_FACTOR)),
    )


def nominal_scenario() -> Scenario:
    """The paper's target and start with no slip, no disturbance and an exact model."""
    paper = paper_scenario()
    zero3, zero2 = jnp.zeros_like(paper.slip.bias), jnp.zeros_like(paper.disturbance.bias)
    return paper._replace(
        slip=paper.slip._replace(bias=zero3, amp=zero3),
        disturbance=Sinusoid(zero2, zero2, zero2, zero2),
        estimate=paper.robot,
    )


class SampleRanges(NamedTuple):
    """Uniform ranges (low, high) that `sample_scenarios` draws from.

    The defaults cover what users test around the paper's Section 4 (whose
    values are given in brackets): slips up to 1.5× the paper's, slip windows
    that stop (about half of them inside a 20 s horizon), curved targets, a
    controller model 50 % light to 20 % heavy, and initial headings.

    Attributes:
        long_amp: γ̇_R, γ̇_L amplitude, m/s [2, 1.5].
        long_freq: γ̇_R, γ̇_L frequency, rad/s [1, 0.5].
        lateral: η̇ bias, m/s [0.5].
        t_on: slip onset, s [2].
        slip_duration: s, t_off - t_on [inf: the paper's slips never stop].
        slip_ramp: s, edge of the slip window [0: a step].
        dist_bias: τ_d bias per wheel, N·m [3, 2.5].
        dist_amp: τ_d amplitude, N·m [1, 1].
        dist_freq: τ_d frequency, rad/s [0.5, 0.4].
        estimate_factor: controller model / true robot, per inertial parameter [0.8].
        target_speed: target drift speed, m/s [0.56].
        target_heading: target drift direction, rad [0.46].
        target_curve_amp: m, amplitude of the target's sinusoid per axis [0: a line].
        target_curve_freq: rad/s, its frequency per axis [-].
        heading0: rad, the robot's initial heading [0].
    """

    long_amp: tuple[float, float] = (0.5, 3.0)
    long_freq: tuple[float, float] = (0.3, 1.2)
    lateral: tuple[float, float] = (-0.75, 0.75)
    t_on: tuple[float, float] = (1.0, 4.0)
    slip_duration: tuple[float, float] = (4.0, 30.0)
    slip_ramp: tuple[float, float] = (0.0, 0.5)
    dist_bias: tuple[float, float] = (1.0, 4.0)
    dist_amp: tuple[float, float] = (0.0, 1.5)
    dist_freq: tuple[float, float] = (0.2, 1.0)
    estimate_factor: tuple[float, float] = (0.5, 1.2)
    target_speed: tuple[float, float] = (0.3, 0.8)
    target_heading: tuple[float, float] = (0.0, 0.9)
    target_curve_amp: tuple[float, float] = (0.0, 0.8)
    target_curve_freq: tuple[float, float] = (0.2, 0.6)
    heading0: tuple[float, float] = (-0.5, 0.5)

    def check(self) -> None:
        """Raise ValueError naming the first field that is not a finite (low, high) with
        low <= high, or that leaves its floor (`RANGE_FLOORS`); traced values pass."""
        for name, pair in zip(self._fields, self, strict=True):
            if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(pair)):
                continue
            is_pair = isinstance(pair, tuple | list) and len(pair) == 2
            if not (is_pair and all(_is_number(x) for x in pair)):
                raise ValueError(f"ranges.{name} must be a pair (low, high), got {pair!r}")
            low, high = (float(x) for x in pair)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(
                    f"ranges.{name} must be finite with low <= high, got ({low}, {high})"
                )
            if name in RANGE_FLOORS and low < RANGE_FLOORS[name]:
                raise ValueError(
                    f"ranges.{name} must start at >= {RANGE_FLOORS[name]}, got ({low}, {high})"
                )


# the lowest value a range may reach: a model needs mass, a slip edge takes time ≥ 0
RANGE_FLOORS = {"estimate_factor": 1e-3, "slip_ramp": 0.0}


def _is_number(x) -> bool:
    """A real number, a NumPy scalar or a 0-d array; not a bool or a string."""
    return not isinstance(x, bool | str) and jnp.ndim(x) == 0 and jnp.isrealobj(x)


def sample_scenarios(key: Array, n: int, ranges: SampleRanges = SampleRanges()) -> Scenario:
    """Draw a batch of `n` scenarios around `paper_scenario()` (leading axis n).

    Drawn independently per scenario, each from its own key (so narrowing one
    range changes no other draw): longitudinal slip amplitudes, frequencies
    and phases (each wheel), lateral slip, the slip window (onset, duration,
    edge), disturbance bias, amplitude, frequency and phase (each wheel), the
    controller model's factor on each of the five inertial parameters, the
    target's drift speed and heading and its sinusoid (amplitude, frequency,
    phase per axis), and the robot's initial heading. The target starts where
    the paper's line does (plus its sinusoid), the robot at the origin.
    """
    if n < 1:
        raise ValueError(f"n must be a positive number of scenarios, got {n}")
    ranges.check()
    keys = dict(zip(_DRAWS, jax.random.split(key, len(_DRAWS)), strict=True))

    def uniform(name, bounds, shape=()):
        low, high = bounds
        return jax.random.uniform(keys[name], (n, *shape), minval=low, maxval=high)

    two_pi = (0.0, 2 * math.pi)
    zeros = jnp.zeros((n, 1))
    paper = paper_scenario()
    speed = uniform("target_speed", ranges.target_speed)
    heading = uniform("target_heading", ranges.target_heading)
    t_on = uniform("t_on", ranges.t_on)
    slip = SlipProfile(
        bias=jnp.concatenate([jnp.zeros((n, 2)), uniform("lateral", ranges.lateral, (1,))], axis=1),
        amp=jnp.concatenate([uniform("long_amp", ranges.long_amp, (2,)), zeros], axis=1),
        freq=jnp.concatenate([uniform("long_freq", ranges.long_freq, (2,)), zeros], axis=1),
        phase=jnp.concatenate([uniform("slip_phase", two_pi, (2,)), zeros], axis=1),
        t_on=t_on,
        t_off=t_on + uniform("slip_duration", ranges.slip_duration),
        ramp=uniform("slip_ramp", ranges.slip_ramp),
    )
    disturbance = Sinusoid(
        bias=uniform("dist_bias", ranges.dist_bias, (2,)),
        amp=uniform("dist_amp", ranges.dist_amp, (2,)),
        freq=uniform("dist_freq", ranges.dist_freq, (2,)),
        phase=uniform("dist_phase", two_pi, (2,)),
    )
    target = Target(
        p0=jnp.broadcast_to(paper.target.p0, (n, 2)),
        vel=jnp.stack([speed * jnp.cos(heading), speed * jnp.sin(heading)], axis=1),
        amp=uniform("target_curve_amp", ranges.target_curve_amp, (2,)),
        freq=uniform("target_curve_freq", ranges.target_curve_freq, (2,)),
        phase=uniform("target_curve_phase", two_pi, (2,)),
    )
    robot = RobotParams(*(jnp.broadcast_to(v, (n,)) for v in paper.robot))
    factors = uniform("estimate_factor", ranges.estimate_factor, (len(INERTIAL_FIELDS),))
    estimate = robot._replace(
        **{name: getattr(robot, name) * factors[:, i] for i, name in enumerate(INERTIAL_FIELDS)}
    )
    heading0 = uniform("heading0", ranges.heading0)
    return Scenario(
        slip=slip,
        disturbance=disturbance,
        target=target,
        pose0=jnp.concatenate([jnp.zeros((n, 2)), heading0[:, None]], axis=1),
        robot=robot,
        estimate=estimate,
    )


_DRAWS = (*SampleRanges._fields, "slip_phase", "dist_phase", "target_curve_phase")


def stack_scenarios(scenarios: list[Scenario]) -> Scenario:
    """Stack single scenarios into a batch (leading axis)."""
    if not scenarios:
        raise ValueError("stack_scenarios needs at least one scenario")
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *scenarios)


def scenario_at(batch: Scenario, i: int) -> Scenario:
    """The i-th scenario of a batch."""
    return jax.tree.map(lambda leaf: leaf[i], batch)
