"""How a rollout is scored: the cost configuration, the integrated costs, the barrier."""

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from wmrjax._infra.numerics import safe_sqrt


class CostConfig(NamedTuple):
    """How a rollout is scored (a pytree: may be traced, e.g. swept with vmap).

    loss = error + effort_weight·torque + divergence_penalty·(barrier + lost), where
    lost = t_final - t_diverged is the horizon lost to divergence (0 if healthy)
    and barrier = ∫φ dt rises smoothly from 0, at |ζ1| = zeta1_min + barrier_width,
    to 1 per second at the divergence limit |ζ1| = zeta1_min: φ = (1 - d/width)²
    for d = |ζ1| - zeta1_min < width, else 0 (always 0 for kinematic_law="point",
    which has no singular set). A lost second therefore costs
    the same as a second at the limit, and the loss has a gradient both before
    divergence (the barrier) and after it (t_diverged is placed between steps).

    Attributes:
        effort_weight: 1/(N·m)², weight of ∫‖τ‖²dt ((N·m)²·s) against ∫‖e‖²dt (m²·s).
        error_start: s, ∫‖e‖²dt counts from this time (skip the initial transient).
        divergence_penalty: m², loss per second of horizon lost to divergence,
            and per second at the |ζ1| limit. The default, error_max² of
            `DivergenceLimits()`, makes a lost second cost as much as the worst
            second of a healthy rollout.
        barrier_width: m, width of the barrier on |ζ1| (0 switches it off).
        settle: s, `Costs.max_error_settled` is taken from this time on
            (where the paper reads its figures).
    """

    effort_weight: float = 1e-6
    error_start: float = 0.0
    divergence_penalty: float = 400.0
    barrier_width: float = 0.1
    settle: float = 10.0


class Costs(NamedTuple):
    """Integrated costs of one rollout: RK4 quadratures of states of the ODE.

    The integrals cover the healthy part of the rollout only: from their start
    to `t_end` = min(t_final, t_diverged) (to the last healthy step, within one
    step of t_end). Compare rollouts that diverge at
    different times with the RMS fields (means over each one's own window,
    stated by t_end) or with `loss` (which charges the lost horizon).

    The maxima are taken over the samples t = 0, dt, ... before t_end (the
    start of every healthy step), as `trajectory_metrics` takes them; their
    gradients flow through the sample where the maximum is reached.

    Attributes:
        error: m²·s, ∫‖e‖²dt from CostConfig.error_start to t_end.
        transient_error: m²·s, ∫‖e‖²dt from 0 to min(error_start, t_end);
            error + transient_error is ∫‖e‖²dt over the whole window.
        torque: (N·m)²·s, ∫‖τ‖²dt from 0 to t_end.
        barrier: s, ∫φ dt from 0 to t_end (see `CostConfig`), by trapezoids on the steps.
        loss: m²·s, error + effort_weight·torque + divergence_penalty·(barrier + lost).
        rms_error: m, √(error / (t_end - error_start)); NaN if the rollout
            diverged before error_start (an empty window).
        rms_torque: N·m, √(torque / t_end); NaN if it diverged at t = 0.
        peak_torque: N·m, max |τ_R|, |τ_L| over the samples before t_end.
        max_error_settled: m, max ‖e‖ over the samples from CostConfig.settle
            to t_end; NaN if that window is empty (settle ≥ t_end).
        stiffness: dt × the fastest rate of the inner loop at the last healthy
            state (`wmrjax.sim.stiffness.step_stiffness`; Ŷ is largest there, its
            laws only raise it); above `RK4_REAL_LIMIT` (2.785) the step is too
            long for these gains and the torque chatters.
        t_end: s, the end of the window the integrals cover.
        diverged: bool.
        t_diverged: s, when the first limit was crossed (interpolated between
            steps); +inf when the rollout stayed healthy.
        reason: int32 `wmrjax.sim.divergence.Reason`.
    """

    error: Array
    transient_error: Array
    torque: Array
    barrier: Array
    loss: Array
    rms_error: Array
    rms_torque: Array
    peak_torque: Array
    max_error_settled: Array
    stiffness: Array
    t_end: Array
    diverged: Array
    t_diverged: Array
    reason: Array


def barrier_rate(zeta1_margin: Array, cost: CostConfig) -> Array:
    """φ of `CostConfig` at a distance |ζ1| - zeta1_min (m): 0 far from the limit, 1 at it.

    The rollout integrates it with the trapezoidal rule on the margins that its
    divergence check computes at every step (`wmrjax.sim.divergence.Margins.zeta1`).
    """
    width = jnp.where(cost.barrier_width > 0, cost.barrier_width, 1.0)
    closeness = 1.0 - jnp.minimum(zeta1_margin / width, 1.0)
    return jnp.where(cost.barrier_width > 0, closeness**2, 0.0)


class Totals(NamedTuple):
    """What a rollout accumulates for its `Costs` (fields as there, except as noted).

    Attributes:
        error: m²·s.
        transient_error: m²·s.
        torque: (N·m)²·s.
        barrier: s.
        peak_torque: N·m.
        max_error_sq_settled: m², max ‖e‖² from settle on; 0 while none is sampled.
        stiffness: as in `Costs`.
    """

    error: Array
    transient_error: Array
    torque: Array
    barrier: Array
    peak_torque: Array
    max_error_sq_settled: Array
    stiffness: Array


def integrated_costs(totals: Totals, cost: CostConfig, t_final, t_diverged, status) -> Costs:
    """`Costs` from the `Totals` at the end of a rollout.

    t_final: s, the horizon; t_diverged: s (+inf if healthy); status: `Reason` code.
    """
    error, torque, barrier = totals.error, totals.torque, totals.barrier
    diverged = status != 0
    t_end = jnp.minimum(t_final, t_diverged)
    lost = t_final - t_end
    error_window = t_end - jnp.minimum(cost.error_start, t_end)
    loss = error + cost.effort_weight * torque + cost.divergence_penalty * (barrier + lost)

    def rms(total, window):  # NaN for an empty window: no healthy time to average over
        return jnp.where(window > 0, safe_sqrt(total / jnp.where(window > 0, window, 1.0)), jnp.nan)

    settled = t_end > cost.settle
    return Costs(
        error=error,
        transient_error=totals.transient_error,
        torque=torque,
        barrier=barrier,
        loss=loss,
        rms_error=rms(error, error_window),
        rms_torque=rms(torque, t_end),
        peak_torque=totals.peak_torque,
        max_error_settled=jnp.where(settled, safe_sqrt(totals.max_error_sq_settled), jnp.nan),
        stiffness=totals.stiffness,
        t_end=t_end,
        diverged=diverged,
        t_diverged=t_diverged,
        reason=status,
    )
