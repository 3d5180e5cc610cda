"""Argument checks at the edge, before tracing: bad input raises ValueError naming it.

Values that are already tracers (inside a user's jit or vmap) cannot be read
and are skipped; shapes are still checked where they are known.
"""

import dataclasses
import math

import jax
import numpy as np

from wmrjax.costs import CostConfig
from wmrjax.divergence import DivergenceLimits
from wmrjax.gains import SHAPES as _GAIN_SHAPES
from wmrjax.gains import Gains
from wmrjax.scenario import Scenario, paper_scenario

# +inf means "never switched off" and "no torque limit"
_INF_ALLOWED = {"slip.t_off", "robot.torque_limit", "estimate.torque_limit"}
_NONNEGATIVE = {"robot.a", "estimate.a"}  # G may sit on the axle


def _named_leaves(tree) -> list[tuple[str, object]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(".".join(str(getattr(k, "name", k)) for k in path), leaf) for path, leaf in flat]


def _concrete(leaf) -> np.ndarray | None:
    if isinstance(leaf, jax.core.Tracer):
        return None
    return np.asarray(leaf)


def _is_sequence(leaf) -> bool:
    return isinstance(leaf, list | tuple) and not hasattr(leaf, "_fields")


def _reject_sequences(tree, what: str, fix: str) -> None:
    """A list or tuple where an array belongs: name the field and the fix."""
    flat, _ = jax.tree_util.tree_flatten_with_path(tree, is_leaf=_is_sequence)
    for path, leaf in flat:
        if _is_sequence(leaf):
            name = ".".join(str(getattr(k, "name", k)) for k in path)
            raise ValueError(
                f"{what}.{name} is a {type(leaf).__name__}; fields must be arrays: "
                + fix.format(value=leaf)
            )


def _batch_hint(shape, expected, batch_ndim, what) -> str:
    if what != "scenario":
        return ""
    if batch_ndim == 0 and len(shape) == len(expected) + 1 and tuple(shape[1:]) == expected:
        return (
            f": this looks like a batch of {shape[0]} scenarios; use simulate_batch or "
            "tracking_cost_batch, or scenario_at(batch, i) for one of them"
        )
    if batch_ndim == 1 and tuple(shape) == expected:
        return (
            ": this looks like a single scenario; use simulate or tracking_cost, or "
            "stack_scenarios([scenario]) for a batch of one"
        )
    return ""


def _check_batch_shape(name, shape, expected, batch_ndim, batch_shape, what):
    if len(shape) != batch_ndim + len(expected) or tuple(shape[batch_ndim:]) != expected:
        raise ValueError(
            f"{what}.{name} must have shape {('batch',) * batch_ndim + expected}, got {shape}"
            + _batch_hint(shape, expected, batch_ndim, what)
        )
    if batch_shape is not None and tuple(shape[:batch_ndim]) != batch_shape:
        raise ValueError(
            f"{what}.{name} has batch shape {tuple(shape[:batch_ndim])}, but earlier fields "
            f"have {batch_shape}: every field of a batch needs the same leading axes"
        )
    return tuple(shape[:batch_ndim])


def check_gains(gains: Gains, batch_ndim: int = 0) -> None:
    """Every gain must have its shape, be finite and be strictly positive."""
    if not isinstance(gains, Gains):
        raise ValueError(f"gains must be a wmrjax.Gains, got {type(gains).__name__}")
    _reject_sequences(
        gains,
        "gains",
        "build them with Gains.create(lam=[2.0, 2.0], k=..., ...), which converts plain numbers",
    )
    batch_shape = None
    for name, leaf in zip(gains._fields, gains, strict=True):
        batch_shape = _check_batch_shape(
            name, np.shape(leaf), _GAIN_SHAPES[name], batch_ndim, batch_shape, "gains"
        )
        value = _concrete(leaf)
        if value is not None and not (np.all(np.isfinite(value)) and np.all(value > 0)):
            raise ValueError(f"gains.{name} must be finite and > 0, got {value}")


def check_scenario(scenario: Scenario, batch_ndim: int = 0) -> None:
    """Shapes as in `paper_scenario()`, no NaN, positive robots, no inf but +inf where
    allowed (slip.t_off: never off; the torque limits: none)."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a wmrjax.Scenario, got {type(scenario).__name__}")
    _reject_sequences(scenario, "scenario", "write jnp.asarray({value!r})")
    reference = dict(_named_leaves(paper_scenario()))
    reference.update(_knot_shapes(scenario.slip, batch_ndim))
    batch_shape = None
    for name, leaf in _named_leaves(scenario):
        batch_shape = _check_batch_shape(
            name, np.shape(leaf), np.shape(reference[name]), batch_ndim, batch_shape, "scenario"
        )
        value = _concrete(leaf)
        if value is None:
            continue
        if np.any(np.isnan(value)):
            raise ValueError(f"scenario.{name} contains NaN")
        if name in _INF_ALLOWED:
            bad_inf = np.isneginf(value)
        else:
            bad_inf = np.isinf(value)
        if np.any(bad_inf):
            raise ValueError(f"scenario.{name} contains inf")
        if name.startswith(("robot.", "estimate.")):
            low_ok = value >= 0 if name in _NONNEGATIVE else value > 0
            if not np.all(low_ok):
                raise ValueError(f"scenario.{name} must be positive, got {value}")
        if name == "slip.knot_step" and not np.all(value > 0):
            raise ValueError(f"scenario.slip.knot_step must be > 0 s, got {value}")
        if name == "slip.ramp" and np.any(value < 0):
            raise ValueError(f"scenario.slip.ramp must be >= 0 s (0: a hard step), got {value}")


def _knot_shapes(slip, batch_ndim: int) -> dict[str, np.ndarray]:
    """Templates of the knot leaves, (K, 3) and (), if the profile has knots; K ≥ 2."""
    if slip.knots is None and slip.knot_step is None:
        return {}
    if slip.knots is None or slip.knot_step is None:
        raise ValueError("scenario.slip needs knots and knot_step together (wmrjax.with_knots)")
    shape = np.shape(slip.knots)[batch_ndim:]
    if len(shape) != 2 or shape[0] < 2 or shape[1] != 3:
        raise ValueError(f"scenario.slip.knots must have shape (K, 3), K >= 2, got {shape}")
    return {"slip.knots": np.zeros(shape), "slip.knot_step": np.zeros(())}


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
        value = _concrete(leaf)
        if value is not None and not (np.all(np.isfinite(value)) and np.all(value >= 0)):
            raise ValueError(f"cost.{name} must be finite and >= 0, got {value}")


def check_limits(limits) -> None:
    """A `DivergenceLimits` whose bounds are > 0 (inf: no bound), zeta1_min ≥ 0 (0: none)."""
    if not isinstance(limits, DivergenceLimits):
        raise ValueError(f"limits must be a wmrjax.DivergenceLimits, got {type(limits).__name__}")
    for name, leaf in zip(limits._fields, limits, strict=True):
        value = _concrete(leaf)
        if value is None:
            continue
        if name == "zeta1_min":
            if not (np.all(value >= 0) and np.all(np.isfinite(value))):
                raise ValueError(f"limits.zeta1_min must be finite and >= 0 m, got {value}")
        elif not np.all(value > 0):
            raise ValueError(f"limits.{name} must be > 0 (inf: no bound), got {value}")


def check_option(name: str, value, choices) -> None:
    """A named option must be one of `choices` (a dict's keys or a sequence)."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")


def _hashable(value) -> bool:
    try:
        hash(value)
    except TypeError:
        return False
    return True


def check_component(name: str, value, base: type) -> None:
    """A controller, plant or saturation must be an instance of its base class and
    hashable (a frozen dataclass): `jax.jit` compiles one rollout per value."""
    if not isinstance(value, base):
        raise ValueError(
            f"{name} must be a wmrjax.{base.__name__} instance (or, in simulate and "
            f"tracking_cost, a registered name), got {value!r}"
        )
    frozen = dataclasses.is_dataclass(value) and value.__dataclass_params__.frozen
    if frozen and not _hashable(value):
        fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        unhashable = [
            f"its field {field} is a {type(v).__name__} ({v!r})"
            for field, v in fields.items()
            if not _hashable(v)
        ]
        if unhashable:
            raise ValueError(
                f"{name} {value!r} is a frozen dataclass, but unhashable: "
                f"{'; '.join(unhashable)}. Use a tuple (or another hashable value): jax.jit "
                "compiles one rollout per distinct value"
            )
    if not (frozen and _hashable(value)):
        raise ValueError(
            f"{name} {value!r} must be a frozen dataclass with hashable fields: define its "
            "class with @dataclasses.dataclass(frozen=True) (jax.jit compiles one rollout "
            "per distinct value)"
        )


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
        error_start = _concrete(cost.error_start)
        if error_start is not None and np.any(error_start >= t_final):
            raise ValueError(
                f"cost.error_start = {error_start} s must be before t_final = {t_final} s: "
                "no tracking error would be counted"
            )
    return n_steps
