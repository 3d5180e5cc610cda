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
The time of divergence is placed between the two steps by interpolating the
margin to the limit crossed, so that it, and the penalty, have gradients.
The frozen branch steps a dummy copy of the initial state, so no NaN or inf
from the diverged state can reach a gradient.

The plant gets the controller's torque saturated to the true robot's
`RobotParams.torque_limit` (`wmrjax.saturation`); the costs count that applied
torque, and a `Trajectory` records both.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax import feedback_linearization, robust
from wmrjax.control import AdaptiveGains, ControlOutput
from wmrjax.costs import CostConfig, Costs, Totals, barrier_rate, integrated_costs
from wmrjax.devices import over_devices
from wmrjax.divergence import DivergenceLimits, Margins, crossing_fraction, health
from wmrjax.fusion import materialize
from wmrjax.gains import Gains
from wmrjax.integrators import rk4
from wmrjax.kinematic_law import KINEMATIC_LAWS
from wmrjax.layers import LAYERS
from wmrjax.plants import PLANTS
from wmrjax.robot import RobotParams
from wmrjax.saturation import SATURATIONS
from wmrjax.scenario import Scenario
from wmrjax.signals import Signals, rk4_node_signals, signals_at
from wmrjax.stiffness import step_stiffness
from wmrjax.validation import check_call

BLOCK_STEPS = 100  # steps whose time-only signals are evaluated together (and recomputed together)
CONTROLLERS = {"robust": robust.control, "fl": feedback_linearization.control}
INNER_GAINS = {"robust": robust.inner_gain, "fl": feedback_linearization.inner_gain}


def control_law(controller: str, layers: str, adaptation: str, kinematic_law: str):
    """The controller function of a name, with its outer law, and the robust terms'
    layers and adaptive laws (FL has no robust term: neither of those enters it)."""
    if controller == "robust":
        return functools.partial(
            robust.control,
            layers=LAYERS[layers],
            adaptation=adaptation,
            kinematic_law=kinematic_law,
        )
    return functools.partial(CONTROLLERS[controller], kinematic_law=kinematic_law)


class Trajectory(NamedTuple):
    """A rollout sampled at every step, t = 0, dt, ..., t_final (N = n_steps + 1).

    After divergence every sample repeats the last healthy one.

    Fields:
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
        gamma_hat: (N,) m/s, Γ̂.
        y_hat: (N,) N·m, Ŷ.
        slip: (N, 3) m/s, (γ̇_R, γ̇_L, η̇), the true slips (unknown to the controller).
        disturbance: (N, 2) N·m, τ_d.
        diverged: () bool.
        t_diverged: () s, as in `Costs`; +inf when the rollout stayed healthy.
        reason: () int32 `wmrjax.divergence.Reason`.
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
    gamma_hat: Array
    y_hat: Array
    slip: Array
    disturbance: Array
    diverged: Array
    t_diverged: Array
    reason: Array


class LoopState(NamedTuple):
    """State of the closed-loop ODE that the rollout integrates.

    Fields:
        pose: (3,) (x_M m, y_M m, θ rad).
        wheel_speed: (2,) rad/s.
        adaptive: `AdaptiveGains`, the controller's state.
        cost_error: m²·s, running ∫‖e‖²dt from `CostConfig.error_start`.
        cost_transient: m²·s, running ∫‖e‖²dt before it.
        cost_torque: (N·m)²·s, running ∫‖τ‖²dt of the applied torque.
    """

    pose: Array
    wheel_speed: Array
    adaptive: AdaptiveGains
    cost_error: Array
    cost_transient: Array
    cost_torque: Array


_PER_ROLLOUT = ("t", "diverged", "t_diverged", "reason")  # the fields not recorded per step
_Sample = NamedTuple(  # what a step records: the per-sample fields of Trajectory
    "_Sample", [(name, Array) for name in Trajectory._fields if name not in _PER_ROLLOUT]
)


class _Carry(NamedTuple):
    y: LoopState  # last healthy state
    margins: Margins  # of y
    barrier: Array  # s, ∫φ dt so far (trapezoids on the steps' margins; see `CostConfig`)
    peak_torque: Array  # N·m, max |τ| over the healthy steps so far
    max_error_sq_settled: Array  # m², max ‖e‖² over the healthy steps from `CostConfig.settle` on
    status: Array  # int32 Reason
    t_diverged: Array  # s, +inf while healthy
    last: _Sample | None  # last recorded sample (frozen after divergence)


def _where(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


class Evaluation(NamedTuple):
    """What the closed loop computes at one instant besides the rates.

    Fields:
        control: `ControlOutput`, with the commanded torque.
        applied_torque: (2,) N·m, the command saturated to the true robot's limit.
    """

    control: ControlOutput
    applied_torque: Array


def closed_loop(controller, plant, saturate):
    """Plant + controller + cost integrands as one vector field f(u, y, args) -> (ẏ, aux).

    controller: a `wmrjax.control` function; plant: like `wmrjax.plant.plant_rates`;
    saturate: a `wmrjax.saturation` function; u: the `Signals` at the evaluation
    time; y: `LoopState`; args: (gains, scenario, cost); aux: the `Evaluation` at (u, y).
    """

    def vector_field(u: Signals, y: LoopState, args) -> tuple[LoopState, Evaluation]:
        gains, scenario, cost = args
        out = controller(u.target, y.pose, y.wheel_speed, y.adaptive, gains, scenario.estimate)
        applied = saturate(out.torque, scenario.robot.torque_limit)
        pose_dot, accel = plant(u, y.pose, y.wheel_speed, applied, scenario.robot)
        error_sq, counted = jnp.sum(out.error**2), u.t >= cost.error_start
        rates = LoopState(
            pose_dot,
            accel,
            out.adaptive_rate,
            jnp.where(counted, error_sq, 0.0),
            jnp.where(counted, 0.0, error_sq),
            jnp.sum(applied**2),
        )
        return materialize((rates, Evaluation(out, applied)), u.t)

    return vector_field


def _sample(u: Signals, y: LoopState, evaluation: Evaluation, model: RobotParams) -> _Sample:
    theta, out = y.pose[2], evaluation.control
    return _Sample(
        pose=y.pose,
        point=y.pose[:2] + model.c * jnp.stack([jnp.cos(theta), jnp.sin(theta)]),
        target=u.target.pos,
        error=out.error,
        s=out.s,
        v_c=y.wheel_speed - out.s,
        wheel_speed=y.wheel_speed,
        torque=evaluation.applied_torque,
        commanded_torque=out.torque,
        gamma_hat=y.adaptive.gamma_hat,
        y_hat=y.adaptive.y_hat,
        slip=u.slip_vel,
        disturbance=u.disturbance,
    )


def _rollout(
    gains,
    scenario,
    cost,
    limits,
    *,
    controller,
    layers,
    adaptation,
    kinematic_law,
    plant,
    saturation,
    dt,
    n_steps,
    record,
):
    dtype = scenario.pose0.dtype
    vector_field = closed_loop(
        control_law(controller, layers, adaptation, kinematic_law),
        PLANTS[plant],
        SATURATIONS[saturation],
    )
    step = rk4(vector_field, dt)
    args = (gains, scenario, cost)
    model = scenario.estimate
    zero = jnp.zeros((), dtype)
    y0 = LoopState(
        scenario.pose0, jnp.zeros(2, dtype), AdaptiveGains.zeros(dtype), zero, zero, zero
    )

    singular = kinematic_law == "paper"  # only h(ζ) has a singular set, and a barrier

    def check(u, y):
        return health(u, y.pose, y.wheel_speed, y.adaptive, model, limits, singular)

    def barrier(margins: Margins):  # 0 without a singular set, and no inf in its gradient
        return barrier_rate(margins.zeta1, cost) if singular else jnp.zeros((), dtype)

    def sample_at(u, y):
        return _sample(u, y, vector_field(u, y, args)[1], model)

    block = min(BLOCK_STEPS, n_steps)
    n_blocks = -(-n_steps // block)  # the last block may run past n_steps: those steps are no-ops

    def step_body(carry: _Carry, xs):
        k, nodes = xs
        alive = (carry.status == 0) & (k < n_steps)
        y_in = _where(alive, carry.y, y0)  # frozen rollouts step a harmless dummy
        y_next, evaluation = step(nodes[0].t, y_in, args, nodes)
        error, applied = evaluation.control.error, evaluation.applied_torque
        reason, margins_next = check(nodes[2], y_next)
        healthy = alive & (reason == 0)
        crossing = nodes[0].t + dt * crossing_fraction(carry.margins, margins_next, reason)
        phi = barrier(carry.margins) + barrier(margins_next)
        settled = alive & (nodes[0].t >= cost.settle)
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
            last=(
                _where(alive, _sample(nodes[0], y_in, evaluation, model), carry.last)
                if record
                else None
            ),
        )
        return next_carry, next_carry.last

    # the backward pass recomputes one block at a time: memory for one carry per block
    @functools.partial(jax.checkpoint, prevent_cse=False)
    def block_body(carry, first):
        steps = first + jnp.arange(block, dtype=jnp.int32)
        nodes = rk4_node_signals(scenario, first, dt, block, dtype)
        return jax.lax.scan(step_body, carry, (steps, nodes))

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
        last=sample_at(u0, y0) if record else None,
    )
    starts = block * jnp.arange(n_blocks, dtype=jnp.int32)
    final, samples = jax.lax.scan(block_body, carry0, starts)

    t_final = n_steps * dt
    if not record:
        totals = Totals(
            error=final.y.cost_error,
            transient_error=final.y.cost_transient,
            torque=final.y.cost_torque,
            barrier=final.barrier,
            peak_torque=final.peak_torque,
            max_error_sq_settled=final.max_error_sq_settled,
            stiffness=step_stiffness(
                INNER_GAINS[controller](gains, final.y.adaptive, model), scenario.robot, dt
            ),
        )
        return integrated_costs(totals, cost, t_final, final.t_diverged, final.status)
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


_STATIC = (
    "controller",
    "layers",
    "adaptation",
    "kinematic_law",
    "plant",
    "saturation",
    "dt",
    "n_steps",
    "record",
)
_rollout_jit = jax.jit(_rollout, static_argnames=_STATIC)
# the static options of every rollout function and the names each one accepts
CHOICES = {
    "controller": CONTROLLERS,
    "layers": LAYERS,
    "adaptation": robust.ADAPTATIONS,
    "kinematic_law": KINEMATIC_LAWS,
    "plant": PLANTS,
    "saturation": SATURATIONS,
}


def simulate(
    gains: Gains,
    scenario: Scenario,
    *,
    controller: str = "robust",
    layers: str = "smooth",
    adaptation: str = "paper",
    kinematic_law: str = "paper",
    plant: str = "paper",
    saturation: str = "hard",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
) -> Trajectory:
    """Roll out one scenario with fixed-step RK4 and record every step.

    gains: `Gains`; scenario: one `Scenario` (vmap over a batch at the top, or use
    `simulate_batch`); controller: "robust" (the paper's) or "fl" (baseline);
    layers: the robust terms' boundary layers, "smooth" (differentiable, the
    default) or "paper" (the printed piecewise (29), (36); stiff inside the
    layer, so use a converged dt): see `wmrjax.layers`;
    adaptation: the robust controller's adaptive laws, "paper", "conditional"
    (anti-windup under torque limits) or "bounded" (conditional, with the outer
    loop's feedback bounded to a braking speed of the model): `wmrjax.robust`;
    kinematic_law: where the outer law (15) takes h, "paper" (h(ζ), singular on
    the axle line) or "point" (h(ζ_d): the velocity of P, never singular, so
    `limits.zeta1_min` does not apply): `wmrjax.kinematic_law`;
    plant: "paper" (the printed dynamics (12), `wmrjax.plant`) or "lagrangian"
    (derived from the kinetic energy, `wmrjax.lagrangian`);
    saturation: how `RobotParams.torque_limit` clips the torque, "hard" or
    "smooth" (`wmrjax.saturation`; no effect without a limit);
    dt, t_final: step and horizon in s (the horizon is rounded to whole steps);
    limits: what counts as divergence.
    Works under jit (everything but gains, scenario and limits static), vmap
    and grad. Concrete bad inputs raise ValueError naming the field.
    """
    options = dict(
        controller=controller,
        layers=layers,
        adaptation=adaptation,
        kinematic_law=kinematic_law,
        plant=plant,
        saturation=saturation,
    )
    n_steps = check_call(gains, scenario, dt, t_final, CHOICES, limits=limits, **options)
    return _rollout_jit(
        gains, scenario, CostConfig(), limits, dt=float(dt), n_steps=n_steps, record=True, **options
    )


def tracking_cost(
    gains: Gains,
    scenario: Scenario,
    cost: CostConfig = CostConfig(),
    *,
    controller: str = "robust",
    layers: str = "smooth",
    adaptation: str = "paper",
    kinematic_law: str = "paper",
    plant: str = "paper",
    saturation: str = "hard",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
) -> Costs:
    """Integrated `Costs` of one rollout, without storing the trajectory.

    The arguments are those of `simulate`, plus `cost` (`CostConfig`). The
    integrals are RK4 quadratures (the integrands are states of the ODE).
    Differentiate `Costs.loss` (or any field) with jax.grad / jax.jacfwd.
    """
    options = dict(
        controller=controller,
        layers=layers,
        adaptation=adaptation,
        kinematic_law=kinematic_law,
        plant=plant,
        saturation=saturation,
    )
    n_steps = check_call(gains, scenario, dt, t_final, CHOICES, limits=limits, cost=cost, **options)
    return _rollout_jit(
        gains, scenario, cost, limits, dt=float(dt), n_steps=n_steps, record=False, **options
    )


def simulate_batch(
    gains: Gains,
    scenarios: Scenario,
    *,
    controller: str = "robust",
    layers: str = "smooth",
    adaptation: str = "paper",
    kinematic_law: str = "paper",
    plant: str = "paper",
    saturation: str = "hard",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
) -> Trajectory:
    """`simulate` vmapped over a batch of scenarios (a leading axis on every leaf).

    The batch is split over all devices (`wmrjax.devices.over_devices`).
    """
    options = dict(
        controller=controller,
        layers=layers,
        adaptation=adaptation,
        kinematic_law=kinematic_law,
        plant=plant,
        saturation=saturation,
    )
    check_call(gains, scenarios, dt, t_final, CHOICES, limits=limits, batch_ndim=1, **options)
    fn = functools.partial(simulate, dt=dt, t_final=t_final, limits=limits, **options)
    return over_devices(lambda batch: jax.vmap(fn, in_axes=(None, 0))(gains, batch), scenarios)


def tracking_cost_batch(
    gains: Gains,
    scenarios: Scenario,
    cost: CostConfig = CostConfig(),
    *,
    controller: str = "robust",
    layers: str = "smooth",
    adaptation: str = "paper",
    kinematic_law: str = "paper",
    plant: str = "paper",
    saturation: str = "hard",
    dt: float = 1e-3,
    t_final: float = 20.0,
    limits: DivergenceLimits = DivergenceLimits(),
) -> Costs:
    """`tracking_cost` vmapped over a batch of scenarios; a diverged one is only a flag.

    The batch is split over all devices (`wmrjax.devices.over_devices`); this is
    the entry point the tuner uses too.
    """
    options = dict(
        controller=controller,
        layers=layers,
        adaptation=adaptation,
        kinematic_law=kinematic_law,
        plant=plant,
        saturation=saturation,
    )
    check_call(
        gains, scenarios, dt, t_final, CHOICES, limits=limits, cost=cost, batch_ndim=1, **options
    )
    fn = functools.partial(tracking_cost, dt=dt, t_final=t_final, limits=limits, **options)
    return over_devices(
        lambda batch: jax.vmap(fn, in_axes=(None, 0, None))(gains, batch, cost), scenarios
    )
