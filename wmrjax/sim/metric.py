"""A metric of the user's own: an object that the rollout updates at every healthy step.

A `Metric` is an `(init, update, value)` triple, as optax's `GradientTransformation`
is an `(init, update)` pair: its accumulator is a pytree carried through the rollout's
scan, `update` folds in one `Sample` per healthy step, and `value` turns the last
accumulator into the number that `Solution.metrics[name]` holds. The rollout needs no
edit to add one: pass it in `wmrjax.Settings(metrics=(...,))`.
"""

import abc
from typing import Any, NamedTuple

from jax import Array

from wmrjax._infra.validation import check_component


class Sample(NamedTuple):
    """The closed loop at the start of one RK4 step, t = k·dt: what a `Metric` sees.

    Attributes:
        t: () s.
        pose: (3,) (x_M m, y_M m, θ rad), the axle midpoint M and the heading.
        point: (2,) m, the tracked point P = M + c·(cos θ, sin θ) (the controller's c).
        target: (2,) m, the target D, p_D(t).
        error: (2,) m, e = R(θ)(p_D - P), in the body frame.
        s: (2,) rad/s, s = v - v_c.
        v_c: (2,) rad/s, the wheel-speed command of the kinematic law.
        wheel_speed: (2,) rad/s, v = (φ̇_R, φ̇_L).
        torque: (2,) N·m, (τ_R, τ_L) applied: the command saturated to the true
            robot's `RobotParams.torque_limit`.
        commanded_torque: (2,) N·m, what the controller asked for.
        controller_state: the controller's state (`Controller.init_state`'s pytree).
        slip: (3,) m/s, (γ̇_R, γ̇_L, η̇), the true slips (unknown to the controller).
        disturbance: (2,) N·m, τ_d.
    """

    t: Array
    pose: Array
    point: Array
    target: Array
    error: Array
    s: Array
    v_c: Array
    wheel_speed: Array
    torque: Array
    commanded_torque: Array
    controller_state: Any
    slip: Array
    disturbance: Array


class Metric(abc.ABC):
    """Base class of metrics; subclass it as a `@dataclass(frozen=True)`.

    Its fields are static options (hashable: `jax.jit` compiles one rollout per
    value). The rollout calls `init` once, `update` once per healthy step with the
    step's start `Sample` (t = 0, dt, ..., up to the last step that starts healthy,
    as `Costs.peak_torque` counts them), and `value` at the end; all three are traced,
    so the value has gradients (jax.grad, jax.jacfwd) where they are smooth.
    """

    @property
    def name(self) -> str:
        """The key of its value in `Solution.metrics`: the class name unless a subclass
        gives a `name` field (to hold two of one class)."""
        return type(self).__name__

    @abc.abstractmethod
    def init(self, dtype) -> Any:
        """The accumulator before the first step: a pytree of arrays of `dtype`
        (the scenario's float dtype)."""

    @abc.abstractmethod
    def update(self, accumulator: Any, sample: Sample, dt: float) -> Any:
        """The accumulator after one healthy step that starts at `sample`; dt: s, the step."""

    @abc.abstractmethod
    def value(self, accumulator: Any, t_end: Array) -> Array:
        """The metric from the last accumulator; t_end: s, the end of the healthy window
        (`Costs.t_end` = min(t_final, t_diverged))."""


def check_metrics(metrics) -> None:
    """`Settings.metrics` must be a tuple of `Metric`s, frozen dataclasses with distinct
    string names; a ValueError names the fault."""
    if not isinstance(metrics, tuple):
        raise ValueError(
            f"metrics must be a tuple of wmrjax.Metric (hashable: jax.jit compiles one "
            f"rollout per value), got a {type(metrics).__name__}: {metrics!r}"
        )
    names = []
    for metric in metrics:
        if not isinstance(metric, Metric):
            raise ValueError(f"each of metrics must be a wmrjax.Metric instance, got {metric!r}")
        check_component("metric", metric, Metric)
        if not isinstance(metric.name, str):
            raise ValueError(f"metric {metric!r}: its name must be a str, got {metric.name!r}")
        names.append(metric.name)
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(
            f"metrics must have distinct names (the keys of Solution.metrics); {repeated} "
            "appear more than once: give each a name field"
        )
