"""Closed-loop rollouts: RK4 steps over plant + controller, scanned in blocks.

`rollout(controller, params, scenario, settings, save=...)` is the one rollout and
returns one `Solution`: the integrated `Costs`, accumulated in the scan carry,
always; the `Trajectory` of every step with `SaveAt(steps=True)` (by default
nothing is stored per step); and the values of the user's metrics
(`Settings.metrics`, `wmrjax.Metric`), each accumulated in the carry from the
`Sample` at the start of every healthy step. `rollout_batch` vmaps it over
scenarios, split over all devices. The controller, plant and saturation are
objects (`wmrjax.Controller`, `wmrjax.Plant`, `wmrjax.Saturation`); `simulate`,
`tracking_cost` and their `_batch` forms (`wmrjax.shorthands`) take them by name.
The steps are scanned in blocks of `BLOCK_STEPS`: a block evaluates the sines and
cosines of the time signals exactly at its start, and each step advances them to its
RK4 nodes by angle addition (`wmrjax.model.signals.rk4_nodes`: no transcendental per
node). Blocks and steps are checkpointed: reverse mode keeps one carry per block,
recomputes a block's carries one block at a time, and each step's intermediates from
its carry as that step is differentiated (docs/performance.md, "2026-12-21: a
checkpoint per step, and large batches in chunks").

A rollout whose next state is unhealthy (`wmrjax.sim.divergence.health`) is frozen
at its last healthy state: every later sample repeats it, costs stop growing
and the loss gets `CostConfig.divergence_penalty` per second of horizon lost.
The time of divergence is placed between the two steps by interpolating the
margin to the limit crossed, so that it, and the penalty, have gradients.
The frozen branch steps a dummy copy of the initial state, so no NaN or inf
from the diverged state can reach a gradient.

The plant gets the controller's torque saturated to the true robot's
`RobotParams.torque_limit` (`wmrjax.control.saturation`); the costs count that applied
torque, and a `Trajectory` records both.
"""

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax._infra.devices import over_devices
from wmrjax._infra.fusion import materialize
from wmrjax._infra.validation import check_component
from wmrjax.control.protocol import Controller, ControlOutput
from wmrjax.control.saturation import Saturation
from wmrjax.model.plants import Plant
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario
from wmrjax.model.signals import Phases, Signals, clock, phases_at, rk4_nodes, signals_at
from wmrjax.sim.checks import check_call
from wmrjax.sim.costs import Totals, barrier_rate, integrated_costs
from wmrjax.sim.divergence import Margins, crossing_fraction, health
from wmrjax.sim.integrators import rk4
from wmrjax.sim.metric import Sample, check_metrics
from wmrjax.sim.settings import Settings, with_options
from wmrjax.sim.solution import Solution, Trajectory
from wmrjax.sim.stiffness import step_stiffness

BLOCK_STEPS = 100  # steps between exact evaluations of the time signals (and per recomputation)


@dataclasses.dataclass(frozen=True)
class SaveAt:
    """What `rollout` keeps besides the costs and metrics. steps: the `Trajectory` of
    every step in `Solution.trajectory`; False (the default): nothing stored per step."""

    steps: bool = False


class LoopState(NamedTuple):
    """State of the closed-loop ODE that the rollout integrates.

    Attributes:
        pose: (3,) (x_M m, y_M m, θ rad).
        wheel_speed: (2,) rad/s.
        control_state: the controller's state (`Controller.init_state`).
        cost_error: m²·s, running ∫‖e‖²dt from `CostConfig.error_start`.
        cost_transient: m²·s, running ∫‖e‖²dt before it.
        cost_torque: (N·m)²·s, running ∫‖τ‖²dt of the applied torque.
    """

    pose: Array
    wheel_speed: Array
    control_state: Any
    cost_error: Array
    cost_transient: Array
    cost_torque: Array


_PER_ROLLOUT = ("t", "diverged", "t_diverged", "reason")  # the fields not recorded per step
_Recorded = NamedTuple(  # what a step records: the per-sample fields of Trajectory
    "_Recorded", [(name, Array) for name in Trajectory._fields if name not in _PER_ROLLOUT]
)


def _recorded(sample: Sample) -> _Recorded:
    return _Recorded(**{name: getattr(sample, name) for name in _Recorded._fields})


class _Carry(NamedTuple):
    y: LoopState  # last healthy state
    margins: Margins  # of y
    barrier: Array  # s, ∫φ dt so far (trapezoids on the steps' margins; see `CostConfig`)
    peak_torque: Array  # N·m, max |τ| over the healthy steps so far
    max_error_sq_settled: Array  # m², max ‖e‖² over the healthy steps from `CostConfig.settle` on
    status: Array  # int32 Reason
    t_diverged: Array  # s, +inf while healthy
    accumulators: tuple  # one per metric of Settings.metrics, () without
    last: _Recorded | None  # last recorded sample (frozen after divergence)


def _where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


class Evaluation(NamedTuple):
    """What the closed loop computes at one instant besides the rates.

    Attributes:
        control: `ControlOutput`, with the commanded torque.
        applied_torque: (2,) N·m, the command saturated to the true robot's limit.
    """

    control: ControlOutput
    applied_torque: Array


def _check_output(controller: Controller, out: ControlOutput, state) -> ControlOutput:
    """At trace time: a controller's output is a `ControlOutput` of arrays with the
    shapes the rollout integrates; its state rate is cast to the state's dtypes."""
    if not isinstance(out, ControlOutput):
        raise ValueError(
            f"{controller!r} returned a {type(out).__name__}, not a "
            "wmrjax.ControlOutput(torque, state_rate, error, s)"
        )
    arrays = jax.Array | np.ndarray | np.generic  # a tracer is a jax.Array
    for name in ("torque", "error", "s"):
        value = getattr(out, name)
        if not isinstance(value, arrays):
            raise ValueError(
                f"{controller!r} returned {name} as a {type(value).__name__}; {name} must be "
                "a (2,) array, e.g. jnp.stack([...])"
            )
    shapes = {name: np.shape(getattr(out, name)) for name in ("torque", "error", "s")}
    bad = {name: shape for name, shape in shapes.items() if shape != (2,)}
    if bad:
        raise ValueError(f"{controller!r} returned {bad}; torque, error and s must be (2,)")
    rate_shapes = jax.tree.map(np.shape, out.state_rate)
    if rate_shapes != jax.tree.map(np.shape, state):
        raise ValueError(
            f"{controller!r}: its state_rate {rate_shapes} must have the structure and "
            f"shapes of its state (init_state) {jax.tree.map(np.shape, state)}"
        )
    for path, leaf in jax.tree_util.tree_flatten_with_path(out.state_rate)[0]:
        if not isinstance(leaf, arrays):
            key = jax.tree_util.keystr(path)
            raise ValueError(
                f"{controller!r} returned state_rate{key} as a {type(leaf).__name__}; it "
                f"must be an array shaped as state{key} (init_state)"
            )
    return out._replace(
        state_rate=jax.tree.map(lambda r, x: r.astype(x.dtype), out.state_rate, state)
    )


def closed_loop(controller: Controller, plant: Plant, saturate: Saturation):
    """Plant + controller + cost integrands as one vector field f(u, y, args) -> (ẏ, aux).

    u: the `Signals` at the evaluation time; y: `LoopState`; args: (params,
    scenario, cost); aux: the `Evaluation` at (u, y).
    """

    def vector_field(u: Signals, y: LoopState, args) -> tuple[LoopState, Evaluation]:
        params, scenario, cost = args
        out = controller(
            u.target, y.pose, y.wheel_speed, y.control_state, params, scenario.estimate
        )
        out = _check_output(controller, out, y.control_state)
        applied = saturate(out.torque, scenario.robot.torque_limit)
        pose_dot, accel = plant(u, y.pose, y.wheel_speed, applied, scenario.robot)
        error_sq, counted = jnp.sum(out.error**2), u.t >= cost.error_start
        rates = LoopState(
            pose_dot,
            accel,
            out.state_rate,
            jnp.where(counted, error_sq, 0.0),
            jnp.where(counted, 0.0, error_sq),
            jnp.sum(applied**2),
        )
        return materialize((rates, Evaluation(out, applied)), u.t)

    return vector_field


def _sample(u: Signals, y: LoopState, evaluation: Evaluation, model: RobotParams) -> Sample:
    theta, out = y.pose[2], evaluation.control
    return Sample(
        t=u.t,
        pose=y.pose,
        point=y.pose[:2] + model.c * jnp.stack([jnp.cos(theta), jnp.sin(theta)]),
        target=u.target.pos,
        error=out.error,
        s=out.s,
        v_c=y.wheel_speed - out.s,
        wheel_speed=y.wheel_speed,
        torque=evaluation.applied_torque,
        commanded_torque=out.torque,
        controller_state=y.control_state,
        slip=u.slip_vel,
        disturbance=u.disturbance,
    )


def _rollout(
    params, scenario, cost, limits, *, controller, plant, saturation, metrics, dt, n_steps, record
):
    dtype = scenario.pose0.dtype
    vector_field = closed_loop(controller, plant, saturation)
    step = rk4(vector_field, dt)
    args = (params, scenario, cost)
    model = scenario.estimate
    zero = jnp.zeros((), dtype)
    state0 = jax.tree.map(lambda x: jnp.asarray(x, dtype), controller.init_state(params, model))
    y0 = LoopState(scenario.pose0, jnp.zeros(2, dtype), state0, zero, zero, zero)

    singular = controller.singular  # a law with a singular set has a limit and a barrier on it

    def check(u, y):
        return health(u, y.pose, y.wheel_speed, y.control_state, model, limits, singular)

    def barrier(margins: Margins):  # 0 without a singular set, and no inf in its gradient
        return barrier_rate(margins.zeta1, cost) if singular else jnp.zeros((), dtype)

    def sample_at(u, y):
        return _recorded(_sample(u, y, vector_field(u, y, args)[1], model))

    block = min(BLOCK_STEPS, n_steps)
    n_blocks = -(-n_steps // block)  # the last block may run past n_steps: those steps are no-ops

    rotations = clock(scenario, dt)

    def step_body(carry_phases: tuple[_Carry, Phases], k):
        carry, phases = carry_phases
        nodes, next_phases = rk4_nodes(scenario, k, dt, phases, rotations, dtype)
        alive = (carry.status == 0) & (k < n_steps)
        y_in = _where(alive, carry.y, y0)  # frozen rollouts step a harmless dummy
        y_next, evaluation = step(nodes[0].t, y_in, args, nodes)
        error, applied = evaluation.control.error, evaluation.applied_torque
        reason, margins_next = check(nodes[2], y_next)
        healthy = alive & (reason == 0)
        crossing = nodes[0].t + dt * crossing_fraction(carry.margins, margins_next, reason)
        phi = barrier(carry.margins) + barrier(margins_next)
        settled = alive & (nodes[0].t >= cost.settle)
        # the step's start sample, built only for what uses it: no op without either
        sample = _sample(nodes[0], y_in, evaluation, model) if record or metrics else None
        next_carry = _Carry(
            y=_where(healthy, y_next, carry.y),
            margins=_where(healthy, margins_next, carry.margins),
            barrier=jnp.where(healthy, carry.barrier + dt / 2 * phi, carry.barrier),
            peak_torque=jnp.where(
                alive,
                jnp.maximum(carry.peak_torque, jnp.max(jnp.abs(applied))),
                carry.peak_torque,
            ),
            max_error_sq_settled=jnp.where(
                settled,
                jnp.maximum(carry.max_error_sq_settled, jnp.sum(error**2)),
                carry.max_error_sq_settled,
            ),
            status=jnp.where(alive, reason, carry.status),
            t_diverged=jnp.where(alive & (reason != 0), crossing, carry.t_diverged),
            accumulators=tuple(
                _where(alive, metric.update(acc, sample, dt), acc)
                for metric, acc in zip(metrics, carry.accumulators, strict=True)
            ),
            last=_where(alive, _recorded(sample), carry.last) if record else None,
        )
        return (next_carry, next_phases), next_carry.last

    # the backward pass recomputes one block at a time (memory for one carry per block),
    # and within it each step from its carry: no per-step intermediates are stored
    recomputed_step = jax.checkpoint(step_body, prevent_cse=False)

    @functools.partial(jax.checkpoint, prevent_cse=False)
    def block_body(carry, first):
        steps = first + jnp.arange(block, dtype=jnp.int32)
        phases = phases_at(scenario, first.astype(dtype) * dt)  # exact at every block's start
        (carry, _), samples = jax.lax.scan(recomputed_step, (carry, phases), steps)
        return carry, samples

    u0 = signals_at(scenario, zero)
    status0, margins0 = check(u0, y0)
    carry0 = _Carry(
        y=y0,
        margins=margins0,
        barrier=zero,
        peak_torque=zero,
        max_error_sq_settled=zero,
        status=status0,
        t_diverged=jnp.where(status0 != 0, zero, jnp.inf),
        accumulators=tuple(metric.init(dtype) for metric in metrics),
        last=sample_at(u0, y0) if record else None,
    )
    starts = block * jnp.arange(n_blocks, dtype=jnp.int32)
    final, samples = jax.lax.scan(block_body, carry0, starts)

    t_final = n_steps * dt
    gain = controller.inner_gain(params, final.y.control_state, model)
    totals = Totals(
        error=final.y.cost_error,
        transient_error=final.y.cost_transient,
        torque=final.y.cost_torque,
        barrier=final.barrier,
        peak_torque=final.peak_torque,
        max_error_sq_settled=final.max_error_sq_settled,
        stiffness=zero if gain is None else step_stiffness(gain, scenario.robot, dt),
    )
    costs = integrated_costs(totals, cost, t_final, final.t_diverged, final.status)
    values = {
        metric.name: metric.value(acc, costs.t_end)
        for metric, acc in zip(metrics, final.accumulators, strict=True)
    }
    trajectory = None
    if record:
        trajectory = _trajectory(scenario, final, samples, sample_at, y0, n_steps, dt)
    return Solution(costs=costs, trajectory=trajectory, metrics=values, reason=final.status)


def _trajectory(scenario, final: _Carry, samples, sample_at, y0, n_steps, dt) -> Trajectory:
    """The `Trajectory` from the blocks' recorded samples and the last carry."""
    dtype, t_final = scenario.pose0.dtype, n_steps * dt
    diverged = final.status != 0
    u_last = signals_at(scenario, jnp.asarray(t_final, dtype))
    last = _where(diverged, final.last, sample_at(u_last, _where(diverged, y0, final.y)))
    samples = jax.tree.map(
        lambda seq, x: jnp.concatenate([seq.reshape(-1, *x.shape)[:n_steps], x[None]]),
        samples,
        last,
    )
    return Trajectory(
        t=jnp.arange(n_steps + 1, dtype=dtype) * dt,
        **samples._asdict(),
        diverged=diverged,
        t_diverged=final.t_diverged,
        reason=final.status,
    )


_rollout_jit = jax.jit(
    _rollout,
    static_argnames=("controller", "plant", "saturation", "metrics", "dt", "n_steps", "record"),
)


def _checked(
    caller: str, controller, params, scenario, settings, save, options, batch_ndim: int
) -> tuple[Settings, int]:
    """(the settings with `options` applied, the number of steps), after every check of
    a `rollout` or `rollout_batch` call."""
    settings = with_options(settings, options, caller)
    check_component("controller", controller, Controller)
    check_component("plant", settings.plant, Plant)
    check_component("saturation", settings.saturation, Saturation)
    check_metrics(settings.metrics)
    if not isinstance(save, SaveAt):
        raise ValueError(f"save must be a wmrjax.SaveAt, got {save!r}")
    n_steps = check_call(
        controller,
        params,
        scenario,
        settings.dt,
        settings.t_final,
        limits=settings.limits,
        cost=settings.cost,
        batch_ndim=batch_ndim,
    )
    return settings, n_steps


def rollout(
    controller: Controller,
    params,
    scenario: Scenario,
    settings: Settings | None = None,
    *,
    save: SaveAt = SaveAt(),
    **options,
) -> Solution:
    """Roll out one scenario with fixed-step RK4: its `Solution`.

    **Arguments:**

    - `controller`: a `wmrjax.Controller` (e.g. `wmrjax.Robust()`).
    - `params`: its parameters (a pytree shaped like `controller.default_params()`).
    - `scenario`: one `Scenario` (`rollout_batch` for a batch).
    - `settings`: a `wmrjax.Settings` (plant, saturation, dt, t_final, cost, limits,
        metrics; default `Settings()`).
    - `options`: any of its fields as keywords, which replace those of `settings`
        (`rollout(c, p, s, dt=5e-4)`); another keyword is a TypeError.
    - `save`: `SaveAt(steps=True)` to record the `Trajectory` too.

    **Returns:** a `Solution`: `.costs` (RK4 quadratures; differentiate `.costs.loss`,
    or any field, with jax.grad / jax.jacfwd), `.trajectory` (None unless recorded),
    `.metrics` (the values of `settings.metrics` by name) and `.reason`.

    Works under jit (everything but params, scenario, cost and limits static),
    vmap and grad. Concrete bad inputs raise ValueError naming the field.
    """
    settings, n_steps = _checked(
        "rollout", controller, params, scenario, settings, save, options, batch_ndim=0
    )
    return _rollout_jit(
        params,
        scenario,
        settings.cost,
        settings.limits,
        controller=controller,
        plant=settings.plant,
        saturation=settings.saturation,
        metrics=settings.metrics,
        dt=float(settings.dt),
        n_steps=n_steps,
        record=save.steps,
    )


def rollout_batch(
    controller: Controller,
    params,
    scenarios: Scenario,
    settings: Settings | None = None,
    *,
    save: SaveAt = SaveAt(),
    **options,
) -> Solution:
    """`rollout` vmapped over a batch of scenarios: a `Solution` with a leading axis on
    every leaf.

    settings, options, save: as in `rollout`. The batch is split over all devices, and
    on a CPU run in chunks of at most `wmrjax._infra.devices.CPU_CHUNK` scenarios per device
    (`wmrjax._infra.devices.over_devices`); a diverged scenario is only a flag. This
    is the entry point the tuner uses too.
    """
    settings, _ = _checked(
        "rollout_batch", controller, params, scenarios, settings, save, options, batch_ndim=1
    )
    one = functools.partial(rollout, controller, settings=settings, save=save)
    return over_devices(
        lambda batch, params: jax.vmap(one, in_axes=(None, 0))(params, batch), scenarios, (params,)
    )
