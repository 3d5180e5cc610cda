"""What depends on time only: slips, disturbance and target, at one instant or step by step.

Every sinusoid of a scenario (slips, disturbance, target) enters through the
sine and cosine of its argument ω·t + φ (`Phases`). The rollout advances them
from a step's start to its middle and end nodes by angle addition, with
rotations computed once per rollout (`Clock`), so a node costs a few
multiply-adds instead of 12 transcendentals. It re-anchors them exactly
(`phases_at`) at the start of every block of steps, so the rounding of the
rotations never accumulates over more than one block (about 1e-14 relative in
float64).
"""

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from wmrjax.model.scenario import Scenario, sinusoid_with_phase, slip_with_phase, target_with_phase


class TargetState(NamedTuple):
    """The target D at one instant: all that the controllers know of the future.

    Attributes:
        pos: (2,) m, p_D.
        vel: (2,) m/s, ṗ_D.
        acc: (2,) m/s², p̈_D.
    """

    pos: Array
    vel: Array
    acc: Array


class Signals(NamedTuple):
    """Every time-only input of the closed loop at one instant.

    Attributes:
        t: () s.
        slip_vel: (3,) m/s, (γ̇_R, γ̇_L, η̇).
        slip_acc: (3,) m/s², their time derivatives.
        disturbance: (2,) N·m, τ_d.
        target: `TargetState`, the target at t.
    """

    t: Array
    slip_vel: Array
    slip_acc: Array
    disturbance: Array
    target: TargetState


class Phase(NamedTuple):
    """sin and cos of a vector of angles, rad."""

    sin: Array
    cos: Array


class Phases(NamedTuple):
    """`Phase` of each sinusoid's argument ω·t + φ at one instant.

    Attributes:
        slip: (3,) each, of `SlipProfile`'s freq·t + phase.
        disturbance: (2,) each, of `Sinusoid`'s.
        target: (2,) each, of `Target`'s.
    """

    slip: Phase
    disturbance: Phase
    target: Phase


def _phases(scenario: Scenario, angle) -> Phases:
    """`Phases` of angle(freq, phase) for each sinusoid of the scenario."""
    waves = (scenario.slip, scenario.disturbance, scenario.target)
    angles = [angle(wave.freq, wave.phase) for wave in waves]
    return Phases(*(Phase(jnp.sin(a), jnp.cos(a)) for a in angles))


def phases_at(scenario: Scenario, t: Array) -> Phases:
    """The scenario's `Phases` at time t (s), evaluated exactly."""
    return _phases(scenario, lambda freq, phase: freq * t + phase)


def signals_with_phases(scenario: Scenario, t: Array, phases: Phases) -> Signals:
    """The scenario's signals at time t (s), given its `Phases` there."""
    slip_vel, slip_acc = slip_with_phase(scenario.slip, t, *phases.slip)
    disturbance = sinusoid_with_phase(scenario.disturbance, phases.disturbance.sin)
    target = TargetState(*target_with_phase(scenario.target, t, *phases.target))
    return Signals(t, slip_vel, slip_acc, disturbance, target)


def signals_at(scenario: Scenario, t: Array) -> Signals:
    """The scenario's signals at time t (s)."""
    return signals_with_phases(scenario, t, phases_at(scenario, t))


class Clock(NamedTuple):
    """The rotations of every `Phases` angle over half a step and over a whole step."""

    half: Phases
    full: Phases


def clock(scenario: Scenario, dt: float) -> Clock:
    """`Clock` for steps of dt (s): the `Phases` of ω·dt/2 and ω·dt."""
    half = _phases(scenario, lambda freq, _: freq * (dt / 2))
    return Clock(half, _phases(scenario, lambda freq, _: freq * dt))


def advance(phases: Phases, rotation: Phases) -> Phases:
    """`Phases` of the angles plus the rotation's, by angle addition."""

    def add(a: Phase, b: Phase) -> Phase:
        return Phase(a.sin * b.cos + a.cos * b.sin, a.cos * b.cos - a.sin * b.sin)

    return Phases(*(add(a, b) for a, b in zip(phases, rotation, strict=True)))


def rk4_nodes(
    scenario: Scenario, step: Array, dt: float, phases: Phases, rotations: Clock, dtype
) -> tuple[tuple[Signals, Signals, Signals], Phases]:
    """The signals at the RK4 nodes of step `step` (int) of dt (s), and the next step's phases.

    phases: the `Phases` at the step's start, k·dt; returns ((start, middle,
    end), phases at (k + 1)·dt), the nodes at k·dt, (k + ½)·dt, (k + 1)·dt
    (times from integer counters).
    """
    times = (2 * step + jnp.arange(3, dtype=jnp.int32)).astype(dtype) * (dt / 2)
    middle, end = advance(phases, rotations.half), advance(phases, rotations.full)
    nodes = tuple(
        signals_with_phases(scenario, times[i], p) for i, p in enumerate((phases, middle, end))
    )
    return nodes, end
