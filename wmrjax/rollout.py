"""Closed-loop rollouts: RK4 steps over plant + controller, scanned in blocks.

`simulate` records a `Trajectory`; `tracking_cost` accumulates the integrated
costs in the scan carry and stores nothing per step. The steps are scanned in
blocks of `BLOCK_STEPS`: a block first evaluates the time-only signals of all
its RK4 nodes at once (`wmrjax.signals`, vectorised, outside the recursion over
the state), then scans its steps. Blocks are checkpointed: reverse mode keeps
one carry per block and recomputes one block at a time.

A rollout whose next state is unhealthy (`wmrjax.divergence.health`) is frozen
at its last healthy state: every later sample repeats it, costs stop growing
and the loss gets `CostConfig.divergence_penalty` per second of horizon lost.
The frozen branch steps a dummy copy of the initial state, so no NaN or inf
from the diverged state can reach a gradient.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax import feedback_linearization, robust
from wmrjax.control import AdaptiveGains, ControlOutput
from wmrjax.devices import over_devices
from wmrjax.divergence import DivergenceLimits, health
from wmrjax.fusion import materialize
from wmrjax.gains import Gains
from wmrjax.integrators import rk4
from wmrjax.plant import plant_rates
from wmrjax.scenario import Scenario
from wmrjax.signals import Signals, rk4_node_signals, signals_at
from wmrjax.validation import check_call

BLOCK_STEPS = 100  # steps whose time-only signals are evaluated together (and recomputed together)
CONTROLLERS = {"robust": robust.control, "fl": feedback_linearization.control}


class CostConfig(NamedTuple):
    """How a rollout is scored (a pytree: may be traced, e.g. swept with vmap)."""

    effort_weight: float = 1e-6  # 1/(N·m)²: weight of ∫‖τ‖²dt (N·m)²s against ∫‖e‖²dt m²s
    error_start: float = 0.0  # s: ∫‖e‖²dt counts from this time (skip the initial transient)
    divergence_penalty: float = 25.0  # m²: loss per second of horizon left at divergence


class Costs(NamedTuple):
    """Integrated costs of one rollout."""

    error: Array  # () m²·s, ∫‖e‖²dt from error_start until divergence
    torque: Array  # () (N·m)²·s, ∫‖τ‖²dt until divergence
    loss: Array  # () error + effort_weight·torque + divergence_penalty·(t_final - t_diverged)
    diverged: Array  # () bool
    t_diverged: Array  # () s; +inf when the rollout stayed healthy
    reason: Array  # () int32 `wmrjax.divergence.Reason`


class Trajectory(NamedTuple):
    """A rollout sampled at every step, t = 0, dt, ..., t_final (N = n_steps + 1)."""

    t: Array  # (N,) s
    pose: Array  # (N, 3) (x_M m, y_M m, θ rad)
    target: Array  # (N, 2) m, p_D(t)
    error: Array  # (N, 2) m, e = ζ - (C, 0)
    s: Array  # (N, 2) rad/s, v - v_c
    wheel_speed: Array  # (N, 2) rad/s
    torque: Array  # (N, 2) N·m
    gamma_hat: Array  # (N,) m/s
    y_hat: Array  # (N,) N·m
    diverged: Array  # () bool
    t_diverged: Array  # () s; +inf when the rollout stayed healthy
    reason: Array  # () int32 `wmrjax.divergence.Reason`


class LoopState(NamedTuple):
    """State of the closed-loop ODE that the rollout integrates."""

    pose: Array  # (3,) (x_M m, y_M m, θ rad)
    wheel_speed: Array  # (2,) rad/s
    adaptive: AdaptiveGains  # the controller's state
    cost_error: Array  # () m²·s, running ∫‖e‖²dt
    cost_torque: Array  # () (N·m)²·s, running ∫‖τ‖²dt


class _Sample(NamedTuple):
    pose: Array
    target: Array
    error: Array
    s: Array
    wheel_speed: Array
    torque: Array
    gamma_hat: Array
    y_hat: Array


class _Carry(NamedTuple):
    y: LoopState  # last healthy state
    status: Array  # int32 Reason
    k_diverged: Array  # int32 step index of the first unhealthy state
    last: _Sample | None  # last recorded sample (frozen after divergence)


def _where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


def closed_loop(controller, plant):
    """Plant + controller + cost integrands as one vector field f(u, y, args) -> (ẏ, aux).

    controller: a `wmrjax.control` function; plant: like `wmrjax.plant.plant_rates`;
    u: the `Signals` at the evaluation time; y: `LoopState`;
    args: (gains, scenario, cost); aux: the `ControlOutput` at (u, y).
    """

    def vector_field(u: Signals, y: LoopState, args) -> tuple[LoopState, ControlOutput]:
        gains, scenario, cost = args
        out = controller(u.target, y.pose, y.wheel_speed, y.adaptive, gains, scenario.estimate)
        pose_dot, accel = plant(u, y.pose, y.wheel_speed, out.torque, scenario.robot)
        error_rate = jnp.where(u.t >= cost.error_start, jnp.sum(out.error**2), 0.0)
        rates = LoopState(pose_dot, accel, out.adaptive_rate, error_rate, jnp.sum(out.torque**2))
        return materialize((rates, out), u.t)

    return vector_field


def _sample(u: Signals, y: LoopState, out: ControlOutput) -> _Sample:
    return _Sample(
        pose=y.pose,
        target=u.target.pos,
        error=out.error,
        s=out.s,
        wheel_speed=y.wheel_speed,
        torque=out.torque,
        gamma_hat=y.adaptive.gamma_hat,
        y_hat=y.adaptive.y_hat,
    )


def _rollout(gains, scenario, cost, limits, *, controller, dt, n_steps, plant, record):
    dtype = scenario.pose0.dtype
    vector_field = closed_loop(CONTROLLERS[controller], plant)
    step = rk4(vector_field, dt)
    args = (gains, scenario, cost)
    zero = jnp.zeros((), dtype)
    y0 = LoopState(scenario.pose0, jnp.zeros(2, dtype), AdaptiveGains.zeros(dtype), zero, zero)

    def check(u, y):
        return health(u, y.pose, y.wheel_speed, y.adaptive, scenario.estimate, limits)

    def sample_at(u, y):
        return _sample(u, y, vector_field(u, y, args)[1])

    block = min(BLOCK_STEPS, n_steps)
    n_blocks = -(-n_steps // block)  # the last block may run past n_steps: those steps are no-ops

    def step_body(carry: _Carry, xs):
        k, nodes = xs
        alive = (carry.status == 0) & (k < n_steps)
        y_in = _where(alive, carry.y, y0)  # frozen rollouts step a harmless dummy
        y_next, out = step(nodes[0].t, y_in, args, nodes)
        reason = check(nodes[2], y_next)
        status = jnp.where(alive, reason, carry.status)
        y = _where(alive & (reason == 0), y_next, carry.y)
        k_diverged = jnp.where(alive & (reason != 0), k + 1, carry.k_diverged)
        last = _where(alive, _sample(nodes[0], y_in, out), carry.last) if record else None
        return _Carry(y, status, k_diverged, last), last

    # the backward pass recomputes one block at a time: memory for one carry per block
    @functools.partial(jax.checkpoint, prevent_cse=False)
    def block_body(carry, first):
        steps = first + jnp.arange(block, dtype=jnp.int32)
        nodes = rk4_node_signals(scenario, first, dt, block, dtype)
        return jax.lax.scan(step_body, carry, (steps, nodes))

    u0 = signals_at(scenario, zero)
    status0 = check(u0, y0)
    carry0 = _Carry(y0, status0, jnp.zeros((), jnp.int32), sample_at(u0, y0) if record else None)
    starts = block * jnp.arange(n_blocks, dtype=jnp.int32)
    final, samples = jax.lax.scan(block_body, carry0, starts)

    diverged = final.status != 0
    t_end = n_steps * dt
    t_diverged = jnp.where(diverged, final.k_diverged.astype(dtype) * dt, jnp.inf)
    if not record:
        lost = jnp.where(diverged, t_end - t_diverged, 0.0)
        loss = (
            final.y.cost_error
            + cost.effort_weight * final.y.cost_torque
            + cost.divergence_penalty * lost
        )
        return Costs(
            final.y.cost_error, final.y.cost_torque, loss, diverged, t_diverged, final.status
        )
    u_last = signals_at(scenario, jnp.asarray(t_end, dtype))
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
        t_diverged=t_diverged,
        reason=final.status,
    )


_STATIC = ("controller", "dt", "n_steps", "plant", "record")
_rollout_jit = jax.jit(_rollout, static_argnames=_STATIC)


def simulate(
    gains: Gains,
    scenario: Scenario,
    *,
    controller: str = "robust",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
    plant=plant_rates,
) -> Trajectory:
    """Roll out one scenario with fixed-step RK4 and record every step.

    gains: `Gains`; scenario: one `Scenario` (vmap over a batch at the top, or use
    `simulate_batch`); controller: "robust" (the paper's) or "fl" (baseline);
    dt, t_final: step and horizon in s (the horizon is rounded to whole steps);
    limits: what counts as divergence; plant: the vector field, with the
    signature of `wmrjax.plant.plant_rates`.
    Works under jit (dt, t_final, controller, plant static), vmap and grad.
    Concrete bad inputs raise ValueError naming the field.
    """
    n_steps = check_call(gains, scenario, controller, dt, t_final, CONTROLLERS)
    return _rollout_jit(
        gains,
        scenario,
        CostConfig(),
        limits,
        controller=controller,
        dt=dt,
        n_steps=n_steps,
        plant=plant,
        record=True,
    )


def tracking_cost(
    gains: Gains,
    scenario: Scenario,
    cost: CostConfig = CostConfig(),
    *,
    controller: str = "robust",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
    plant=plant_rates,
) -> Costs:
    """Integrated `Costs` of one rollout, without storing the trajectory.

    The arguments are those of `simulate`, plus `cost` (`CostConfig`). The
    integrals are RK4 quadratures (the integrands are states of the ODE).
    Differentiate `Costs.loss` (or any field) with jax.grad / jax.jacfwd.
    """
    n_steps = check_call(gains, scenario, controller, dt, t_final, CONTROLLERS, cost=cost)
    return _rollout_jit(
        gains,
        scenario,
        cost,
        limits,
        controller=controller,
        dt=dt,
        n_steps=n_steps,
        plant=plant,
        record=False,
    )


def simulate_batch(
    gains: Gains,
    scenarios: Scenario,
    *,
    controller: str = "robust",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
    plant=plant_rates,
) -> Trajectory:
    """`simulate` vmapped over a batch of scenarios (a leading axis on every leaf).

    The batch is split over all devices (`wmrjax.devices.over_devices`).
    """
    check_call(gains, scenarios, controller, dt, t_final, CONTROLLERS, batch_ndim=1)
    fn = functools.partial(
        simulate, controller=controller, dt=dt, t_final=t_final, limits=limits, plant=plant
    )
    return over_devices(lambda batch: jax.vmap(fn, in_axes=(None, 0))(gains, batch), scenarios)


def tracking_cost_batch(
    gains: Gains,
    scenarios: Scenario,
    cost: CostConfig = CostConfig(),
    *,
    controller: str = "robust",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
    plant=plant_rates,
) -> Costs:
    """`tracking_cost` vmapped over a batch of scenarios; a diverged one is only a flag.

    The batch is split over all devices (`wmrjax.devices.over_devices`); this is
    the entry point the tuner uses too.
    """
    check_call(gains, scenarios, controller, dt, t_final, CONTROLLERS, cost=cost, batch_ndim=1)
    fn = functools.partial(
        tracking_cost, controller=controller, dt=dt, t_final=t_final, limits=limits, plant=plant
    )
    return over_devices(
        lambda batch: jax.vmap(fn, in_axes=(None, 0, None))(gains, batch, cost), scenarios
    )
