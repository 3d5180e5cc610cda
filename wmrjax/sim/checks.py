"""The checks of a rollout call at the edge, before tracing: bad input raises ValueError
naming it. Values that are already tracers are skipped; shapes are still checked."""

import math

import jax
import numpy as np

from wmrjax._infra.validation import concrete
from wmrjax.model.checks import check_scenario
from wmrjax.sim.costs import CostConfig
from wmrjax.sim.divergence import DivergenceLimits


def check_timing(dt: float, t_final: float) -> int:
    """dt > 0 and t_final ≥ dt, both plain finite numbers; returns round(t_final/dt)."""
    for name, value in (("dt", dt), ("t_final", t_final)):
        if isinstance(value, jax.core.Tracer) or not np.ndim(value) == 0:
            raise ValueError(f"{name} must be a plain number (it fixes the number of steps)")
        if not math.isfinite(float(value)):
            raise ValueError(f"{name} must be finite, got {value}")
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    if t_final < dt:
        raise ValueError(f"t_final must be at least dt = {dt}, got {t_final}")
    return int(round(t_final / dt))


def check_cost(cost) -> None:
    """A `CostConfig` whose weights are finite and non-negative."""
    if not isinstance(cost, CostConfig):
        raise ValueError(
            f"cost must be a wmrjax.CostConfig, got {type(cost).__name__} ({cost!r}); "
            "dt, t_final, limits and the options (controller, layers, ...) are keyword-only, "
            "e.g. tracking_cost(gains, scenario, dt=1e-3)"
        )
    for name, leaf in zip(cost._fields, cost, strict=True):
        value = concrete(leaf)
        if value is not None and not (np.all(np.isfinite(value)) and np.all(value >= 0)):
            raise ValueError(f"cost.{name} must be finite and >= 0, got {value}")


def check_limits(limits) -> None:
    """A `DivergenceLimits` whose bounds are > 0 (inf: no bound), zeta1_min ≥ 0 (0: none)."""
    if not isinstance(limits, DivergenceLimits):
        raise ValueError(f"limits must be a wmrjax.DivergenceLimits, got {type(limits).__name__}")
    for name, leaf in zip(limits._fields, limits, strict=True):
        value = concrete(leaf)
        if value is None:
            continue
        if name == "zeta1_min":
            if not (np.all(value >= 0) and np.all(np.isfinite(value))):
                raise ValueError(f"limits.zeta1_min must be finite and >= 0 m, got {value}")
        elif not np.all(value > 0):
            raise ValueError(f"limits.{name} must be > 0 (inf: no bound), got {value}")


def check_call(
    controller,
    params,
    scenario,
    dt,
    t_final,
    *,
    limits,
    cost=None,
    batch_ndim=0,
) -> int:
    """All checks of a rollout call but the plant's and saturation's; returns the
    number of steps."""
    controller.check_params(params)
    check_limits(limits)
    check_scenario(scenario, batch_ndim)
    n_steps = check_timing(dt, t_final)
    if cost is not None:
        check_cost(cost)
        error_start = concrete(cost.error_start)
        if error_start is not None and np.any(error_start >= t_final):
            raise ValueError(
                f"cost.error_start = {error_start} s must be before t_final = {t_final} s: "
                "no tracking error would be counted"
            )
    return n_steps
