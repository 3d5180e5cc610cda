"""What a rollout returns: one `Solution` (its costs, its trajectory if recorded, the
user's metrics and a result code), as diffrax's `diffeqsolve` returns one `Solution`."""

from typing import Any, NamedTuple

from jax import Array

from wmrjax.sim.costs import Costs


class Trajectory(NamedTuple):
    """A rollout sampled at every step, t = 0, dt, ..., t_final (N = n_steps + 1).

    After divergence every sample repeats the last healthy one.

    Attributes:
        t: (N,) s.
        pose: (N, 3) (x_M m, y_M m, θ rad), the axle midpoint M and the heading.
        point: (N, 2) m, the tracked point P = M + c·(cos θ, sin θ), with the
            controller's c (`scenario.estimate.c`): the point driven onto the target.
        target: (N, 2) m, the target D, p_D(t).
        error: (N, 2) m, e = ζ - (c, 0) = R(θ)(p_D - P), in the body frame.
        s: (N, 2) rad/s, s = v - v_c.
        v_c: (N, 2) rad/s, the wheel-speed command of the kinematic law (15).
        wheel_speed: (N, 2) rad/s, v = (φ̇_R, φ̇_L).
        torque: (N, 2) N·m, (τ_R, τ_L) applied to the wheels: the command
            saturated to `scenario.robot.torque_limit`.
        commanded_torque: (N, 2) N·m, what the controller asked for.
        controller_state: the controller's state, its pytree with a leading (N,)
            axis on every leaf (the robust controller's: `AdaptiveGains`, Γ̂ m/s
            and Ŷ N·m; FL's: ()).
        slip: (N, 3) m/s, (γ̇_R, γ̇_L, η̇), the true slips (unknown to the controller).
        disturbance: (N, 2) N·m, τ_d.
        diverged: () bool.
        t_diverged: () s, as in `Costs`; +inf when the rollout stayed healthy.
        reason: () int32 `wmrjax.sim.divergence.Reason`.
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
    diverged: Array
    t_diverged: Array
    reason: Array


class Solution(NamedTuple):
    """One rollout's result (a pytree: a leading batch axis on every leaf from
    `rollout_batch`).

    An attribute it lacks is looked up on what `rollout` returned before it returned a
    Solution: on the trajectory when one was recorded, then on the costs
    (`rollout(...).loss` is `rollout(...).costs.loss`; with `SaveAt(steps=True)`,
    `.error` is `.trajectory.error`).

    Attributes:
        costs: `Costs`, the integrated costs (always computed).
        trajectory: `Trajectory` with `SaveAt(steps=True)`, else None.
        metrics: dict, the value of each metric of `Settings.metrics` by its name
            (`wmrjax.Metric.name`); empty without metrics.
        reason: () int32 `wmrjax.sim.divergence.Reason`, the result code (NONE: healthy).
    """

    costs: Costs
    trajectory: Trajectory | None
    metrics: dict[str, Array]
    reason: Array

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        parts = (self.costs,) if self.trajectory is None else (self.trajectory, self.costs)
        for part in parts:
            if name in part._fields:
                return getattr(part, name)
        raise AttributeError(
            f"a Solution has no attribute {name!r}, nor have its costs or trajectory "
            f"(its fields: {', '.join(self._fields)})"
        )
