"""Ready-made variations of a scenario: a figure-eight target, a slip window, a heavier
robot, motor torque limits.

Each takes a base scenario (default: `paper_scenario()`) and returns a new one;
all are plain functions of numbers, so they compose, and `jax.vmap` over one
of their arguments builds a batch:

    jax.vmap(lambda m: heavier_robot(factor=m))(jnp.linspace(1.0, 2.0, 8))
"""

import math

import jax.numpy as jnp

from wmrjax.model.scenario import Scenario, Target, float_array, paper_scenario


def _base(scenario: Scenario | None) -> Scenario:
    return paper_scenario() if scenario is None else scenario


def _check_positive(function: str, name: str, value) -> None:
    """A plain number must be finite and > 0 (arrays and tracers pass unchecked)."""
    if isinstance(value, int | float) and not (math.isfinite(value) and value > 0):
        raise ValueError(f"{function} needs a finite {name} > 0, got {value}")


def figure_eight(
    scenario: Scenario | None = None,
    *,
    center=(3.0, 0.0),
    size=(2.0, 1.0),
    period: float = 20.0,
) -> Scenario:
    """The target runs a figure eight: p_D = center + (A sin ωt, B sin 2ωt).

    center: (2,) m, where the eight crosses itself (and the target starts);
    size: (A, B) m, half-width along x and half-height along y; period: s, one
    lap (ω = 2π/period). The default starts 3 m ahead of the robot at the origin.
    A plain period is checked: finite and > 0.
    """
    _check_positive("figure_eight", "period", period)
    omega = 2 * jnp.pi / float_array(period)
    zero = jnp.zeros(2, jnp.result_type(float))
    target = Target(
        p0=float_array(center),
        vel=zero,
        amp=float_array(size),
        freq=jnp.stack([omega, 2 * omega]),
        phase=zero,
    )
    return _base(scenario)._replace(target=target)


def slip_window(
    scenario: Scenario | None = None,
    *,
    t_on: float,
    t_off: float,
    ramp: float = 0.0,
    scale: float = 1.0,
) -> Scenario:
    """The base scenario's slips, only between t_on and t_off (s), scaled by `scale`.

    ramp: s, the duration of each smooth edge of the window (0: hard steps; see
    `SlipProfile`). Plain numbers are checked: t_on < t_off and ramp ≥ 0.
    """
    if all(isinstance(x, int | float) for x in (t_on, t_off, ramp)):
        if not (t_on < t_off and ramp >= 0):
            raise ValueError(
                f"slip_window needs t_on < t_off and ramp >= 0, got {t_on}, {t_off}, {ramp}"
            )
    base = _base(scenario)
    slip = base.slip._replace(
        bias=base.slip.bias * scale,
        amp=base.slip.amp * scale,
        t_on=float_array(t_on),
        t_off=float_array(t_off),
        ramp=float_array(ramp),
    )
    return base._replace(slip=slip)


def heavier_robot(scenario: Scenario | None = None, *, factor: float = 1.5) -> Scenario:
    """The true robot's masses and inertias times `factor`; the controller's model unchanged.

    With the default model (80 % of the nominal robot) a factor f leaves the
    controller knowing 0.8/f of the true inertia. A plain factor is checked: finite and > 0.
    """
    _check_positive("heavier_robot", "factor", factor)
    base = _base(scenario)
    return base._replace(robot=base.robot.scaled_inertia(factor))


def torque_limited(
    scenario: Scenario | None = None, *, limit: float, model_limit: float | None = None
) -> Scenario:
    """The base scenario (or batch) with motors limited to ±limit N·m per wheel.

    model_limit: the limit the controller's model believes in (default: the
    true one); +inf is no limit. Works on a batch: every scenario gets the limits.
    """
    base = _base(scenario)
    model_limit = limit if model_limit is None else model_limit

    def with_limit(robot, value):
        return robot._replace(torque_limit=jnp.full_like(robot.m_g, value))

    return base._replace(
        robot=with_limit(base.robot, limit), estimate=with_limit(base.estimate, model_limit)
    )
