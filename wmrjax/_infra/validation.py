"""The generic argument checks that every layer's own checks are built from.

Values that are already tracers (inside a user's jit or vmap) cannot be read
and are skipped; shapes are still checked where they are known.
"""

import dataclasses

import jax
import numpy as np


def named_leaves(tree) -> list[tuple[str, object]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(".".join(str(getattr(k, "name", k)) for k in path), leaf) for path, leaf in flat]


def concrete(leaf) -> np.ndarray | None:
    if isinstance(leaf, jax.core.Tracer):
        return None
    return np.asarray(leaf)


def _is_sequence(leaf) -> bool:
    return isinstance(leaf, list | tuple) and not hasattr(leaf, "_fields")


def reject_sequences(tree, what: str, fix: str) -> None:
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


def check_batch_shape(name, shape, expected, batch_ndim, batch_shape, what):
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
