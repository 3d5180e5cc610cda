"""What users measure on a recorded rollout, each over a stated window.

A diverged rollout is frozen at its last healthy state, so its samples after
t_diverged repeat that state. Every metric here covers the healthy samples
only, t ≤ t_end = min(t_final, t_diverged), and says so: compare rollouts that
diverged at different times by their means (RMS) together with t_end, not by
their integrals.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from wmrjax._infra.numerics import safe_sqrt
from wmrjax.sim.solution import Trajectory


class Metrics(NamedTuple):
    """Measures of one `Trajectory` (a leading batch axis on each for a batch).

    Attributes:
        t_end: s, the end of the window: t_final, or t_diverged if it diverged.
        rms_error: m, RMS of ‖e‖ over the samples with error_start ≤ t ≤ t_end
            (NaN when that window is empty), as `Costs.rms_error` over the same
            window with `CostConfig.error_start`; error_start 0 (the default of
            both) is the whole run.
        max_error_settled: m, max ‖e‖ over the samples with settle ≤ t ≤ t_end;
            NaN when the rollout diverged before `settle` (the window is empty).
        settle: s, the start of that window.
        error_start: s, the start of the rms_error window.
        rms_torque: N·m, RMS of ‖τ‖ over the samples with t ≤ t_end.
        peak_torque: N·m, max |τ_R|, |τ_L| over the samples with t ≤ t_end.
        diverged: bool.
        t_diverged: s, +inf when healthy.
    """

    t_end: Array
    rms_error: Array
    max_error_settled: Array
    rms_torque: Array
    peak_torque: Array
    settle: Array
    error_start: Array
    diverged: Array
    t_diverged: Array


def _settle_time(traj: Trajectory, settle: float | None):
    """settle, or its default (half the horizon, at most 10 s); checked when concrete."""
    t_final = traj.t[..., -1].max()
    if settle is None:
        return jnp.minimum(10.0, t_final / 2)
    if isinstance(traj.t, jax.core.Tracer) or isinstance(settle, jax.core.Tracer):
        return settle
    t_final = float(t_final)
    if not 0 <= settle < t_final:
        raise ValueError(
            f"settle must be in [0, t_final) = [0, {t_final:g}) s, got {settle}: "
            "simulate a longer horizon or measure from an earlier time"
        )
    return settle


def _check_error_start(traj: Trajectory, error_start) -> None:
    """error_start must lie inside the horizon (checked when concrete)."""
    if isinstance(traj.t, jax.core.Tracer) or isinstance(error_start, jax.core.Tracer):
        return
    t_final = float(traj.t[..., -1].max())
    if not 0 <= error_start < t_final:
        raise ValueError(
            f"error_start must be in [0, t_final) = [0, {t_final:g}) s, got {error_start}"
        )


def trajectory_metrics(
    traj: Trajectory, settle: float | None = None, error_start: float = 0.0
) -> Metrics:
    """`Metrics` of a recorded rollout (from `simulate`, or a batch from `simulate_batch`).

    settle: s, from when `max_error_settled` is taken; it must lie inside the
    horizon. Default: 10 s (where the paper reads its figures), or half the
    horizon if that is shorter. error_start: s, from when `rms_error` is taken
    (as `CostConfig.error_start`); default 0, the whole run.
    """
    settle = _settle_time(traj, settle)
    _check_error_start(traj, error_start)
    if traj.t.ndim > 1:
        return jax.vmap(trajectory_metrics, in_axes=(0, None, None))(traj, settle, error_start)
    t_end = jnp.minimum(traj.t[-1], traj.t_diverged)
    healthy = traj.t <= t_end
    tracking = healthy & (traj.t >= error_start)
    settled = healthy & (traj.t >= settle)
    error_sq = jnp.sum(traj.error**2, axis=-1)
    torque_sq = jnp.sum(traj.torque**2, axis=-1)

    def mean(x, mask):
        return jnp.sum(jnp.where(mask, x, 0.0)) / jnp.maximum(jnp.sum(mask), 1)

    max_settled = jnp.max(jnp.where(settled, error_sq, 0.0))
    return Metrics(
        t_end=t_end,
        rms_error=jnp.where(jnp.any(tracking), safe_sqrt(mean(error_sq, tracking)), jnp.nan),
        max_error_settled=jnp.where(jnp.any(settled), safe_sqrt(max_settled), jnp.nan),
        rms_torque=safe_sqrt(mean(torque_sq, healthy)),
        peak_torque=jnp.max(jnp.where(healthy[:, None], jnp.abs(traj.torque), 0.0)),
        settle=jnp.asarray(settle, traj.t.dtype),
        error_start=jnp.asarray(error_start, traj.t.dtype),
        diverged=traj.diverged,
        t_diverged=traj.t_diverged,
    )
