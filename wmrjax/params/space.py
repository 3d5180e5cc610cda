"""Bounded parameter spaces over any pytree: what a tuner (or an adversary) searches.

A `ParamSpace` pairs a template pytree of arrays (the default parameters) with a
pytree of the same structure whose leaves are `Positive` or `Real`: each leaf's
domain, box bounds in natural units and transform. The search runs in the
transformed, flattened coordinates θ (`to_vector`, `to_params`;
`jax.flatten_util.ravel_pytree` order), where a positive gain is its log, so a
step of 0.1 is about 10 %, and the box is a clip (`project`). Columns of a
history are named by tree path (`names`): "lam1", "lam2" for the entries of a
(2,) leaf `lam`, "h" for a scalar one.
"""

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array
from jax.flatten_util import ravel_pytree

from wmrjax._infra.numerics import all_finite


@dataclasses.dataclass(frozen=True)
class Positive:
    """A leaf > 0, searched as its log; low, high: box bounds in its units (inf: none)."""

    low: float = 0.0
    high: float = math.inf

    def __post_init__(self):
        if not self.low >= 0:
            raise ValueError(f"Positive needs low >= 0 (its log is searched), got {self.low}")

    def forward(self, x: Array, xp=jnp) -> Array:
        """Natural units → search coordinates (xp: jax.numpy, or numpy for NumPy arrays)."""
        with np.errstate(divide="ignore"):  # a bound at 0 is -inf
            return xp.log(x)

    def inverse(self, u: Array, xp=jnp) -> Array:
        """Search coordinates → natural units."""
        return xp.exp(u)

    def admits(self, x: np.ndarray) -> bool:
        """Whether every entry of x is in the domain."""
        return bool(all_finite(x, np) and np.all(x > 0))

    def perturbed(self, x: Array, stderr: Array, noise: Array) -> Array:
        """x moved by `noise` (standard normal draws) at standard error `stderr` (x's
        units): log-normal, x·exp(stderr/x·noise), so that it stays > 0."""
        return x * jnp.exp(stderr / x * noise)

    kind = "Positive"  # its name in files (`DOMAINS`)
    requirement = "finite and > 0"


@dataclasses.dataclass(frozen=True)
class Real:
    """A real leaf, searched as it is; low, high: box bounds in its units (inf: none)."""

    low: float = -math.inf
    high: float = math.inf

    def forward(self, x: Array, xp=jnp) -> Array:
        """Natural units → search coordinates: the identity."""
        del xp
        return x

    def inverse(self, u: Array, xp=jnp) -> Array:
        """Search coordinates → natural units: the identity."""
        del xp
        return u

    def admits(self, x: np.ndarray) -> bool:
        """Whether every entry of x is in the domain."""
        return bool(all_finite(x, np))

    def perturbed(self, x: Array, stderr: Array, noise: Array) -> Array:
        """x moved by `noise` (standard normal draws) at standard error `stderr` (x's
        units): normal, x + stderr·noise."""
        return x + stderr * noise

    kind = "Real"  # its name in files (`DOMAINS`)
    requirement = "finite"


# the domains by the name that files give them (identified.json's spread "kind")
DOMAINS = {domain.kind: domain for domain in (Positive(), Real())}


def _is_domain(leaf) -> bool:
    return isinstance(leaf, Positive | Real)


def path_name(path) -> str:
    """A tree path as a name: "robot.r" for attributes and keys, "lam" for a field."""
    parts = []
    for key in path:
        part = getattr(key, "name", None) or getattr(key, "key", None)
        parts.append(str(part if part is not None else getattr(key, "idx", key)))
    return ".".join(parts)


class ParamSpace:
    """A bounded, transformed space of parameter pytrees shaped like `default`.

    default: the default parameters, a pytree of float arrays; domains: a pytree
    of the same structure with a `Positive` or `Real` at each leaf. The box
    bounds of a leaf apply to each of its entries.
    """

    def __init__(self, default: Any, domains: Any):
        leaves, self.treedef = jax.tree.flatten(default)
        domain_leaves, domain_def = jax.tree.flatten(domains, is_leaf=_is_domain)
        if domain_def != self.treedef or not all(map(_is_domain, domain_leaves)):
            raise ValueError(
                "domains must have the structure of the default parameters, with a "
                f"wmrjax.Positive or wmrjax.Real at each leaf; got {domains!r} for {default!r}"
            )
        self.default = default
        self.domains = tuple(domain_leaves)
        self.shapes = tuple(np.shape(x) for x in leaves)
        paths = [path_name(p) for p, _ in jax.tree_util.tree_flatten_with_path(default)[0]]
        self.leaf_names = tuple(paths)
        self.size = sum(int(np.prod(s)) for s in self.shapes)
        for name, domain in zip(self.leaf_names, self.domains, strict=True):
            if not domain.low <= domain.high:
                raise ValueError(f"the bounds of {name} must have low <= high, got {domain}")
        self.check(default, "default")
        if len(set(self.names())) != self.size:
            raise ValueError(f"the entries' names {self.names()} must be distinct")

    def names(self) -> tuple[str, ...]:
        """One name per entry of θ: the leaf's path, plus a 1-based index for arrays."""
        out = []
        for name, shape in zip(self.leaf_names, self.shapes, strict=True):
            count = int(np.prod(shape))
            out += [name] if shape == () else [f"{name}{i + 1}" for i in range(count)]
        return tuple(out)

    def to_vector(self, params) -> Array:
        """params → θ (size,): each leaf transformed, then flattened in tree order."""
        leaves = self.treedef.flatten_up_to(params)
        return ravel_pytree([d.forward(x) for d, x in zip(self.domains, leaves, strict=True)])[0]

    def to_params(self, theta: Array, xp=jnp):
        """θ (size,) → params, the inverse of `to_vector` (xp=numpy: on NumPy arrays)."""
        leaves, offset = [], 0
        for domain, shape in zip(self.domains, self.shapes, strict=True):
            count = int(np.prod(shape))
            leaves.append(domain.inverse(xp.reshape(theta[offset : offset + count], shape), xp))
            offset += count
        return self.treedef.unflatten(leaves)

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of θ, each (size,): the bounds transformed (±inf where none)."""
        low, high = [], []
        for domain, shape in zip(self.domains, self.shapes, strict=True):
            count = int(np.prod(shape))
            bounds = domain.forward(np.array([domain.low, domain.high], dtype=float), np)
            low += [bounds[0]] * count
            high += [bounds[1]] * count
        return np.array(low, dtype=float), np.array(high, dtype=float)

    def project(self, theta: Array) -> Array:
        """θ (..., size) clipped into the box (`optax.projections.projection_box`)."""
        low, high = (jnp.broadcast_to(b, jnp.shape(theta)) for b in self.box())
        return optax.projections.projection_box(theta, low, high)

    def columns(self, theta) -> dict[str, float]:
        """{name: value in natural units} of θ, for a history row."""
        params = self.to_params(np.asarray(theta), np)
        values = np.concatenate([np.ravel(x) for x in jax.tree.leaves(params)])
        return {name: float(v) for name, v in zip(self.names(), values, strict=True)}

    def from_columns(self, row: dict) -> np.ndarray:
        """θ of a history row written by `columns`."""
        values = np.array([row[name] for name in self.names()], dtype=float)
        out, offset = [], 0
        for domain, shape in zip(self.domains, self.shapes, strict=True):
            count = int(np.prod(shape))
            out.append(domain.forward(values[offset : offset + count], np))
            offset += count
        return np.concatenate(out)

    def outside_box(self, params) -> list[tuple[str, float, float, float]]:
        """(entry name, value, low, high) of each entry of params outside its bounds, in
        natural units (`names()` order); [] when all are inside."""
        leaves = self.treedef.flatten_up_to(params)
        out = []
        for domain, leaf in zip(self.domains, leaves, strict=True):
            out += [(domain.low, domain.high, float(v)) for v in np.ravel(np.asarray(leaf))]
        return [
            (name, value, low, high)
            for name, (low, high, value) in zip(self.names(), out, strict=True)
            if not low <= value <= high
        ]

    def check(self, params, what: str = "params") -> None:
        """Raise ValueError naming the leaf if params does not fit: structure, shapes, domain.

        Leaves that are tracers are checked for shape only.
        """
        try:
            leaves = self.treedef.flatten_up_to(params)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{what} must have the structure of {self.default!r}: {exc}") from None
        for name, domain, shape, leaf in zip(
            self.leaf_names, self.domains, self.shapes, leaves, strict=True
        ):
            label = f"{what}.{name}" if name else what
            if np.shape(leaf) != shape:
                raise ValueError(f"{label} must have shape {shape}, got {np.shape(leaf)}")
            if isinstance(leaf, jax.core.Tracer):
                continue
            value = np.asarray(leaf)
            if not domain.admits(value):
                raise ValueError(f"{label} must be {domain.requirement}, got {value}")

    def to_dict(self, params) -> dict:
        """Plain-float dict by leaf path: a number for a scalar leaf, a list for an array."""
        leaves = self.treedef.flatten_up_to(params)
        return {
            name: np.asarray(x).tolist() for name, x in zip(self.leaf_names, leaves, strict=True)
        }

    def from_dict(self, data: dict):
        """Inverse of `to_dict`; a missing or extra key, or a wrong shape, raises ValueError."""
        missing = set(self.leaf_names) - set(data)
        extra = set(data) - set(self.leaf_names)
        if missing or extra:
            raise ValueError(
                f"parameters need exactly the keys {list(self.leaf_names)}; "
                f"missing {sorted(missing)}, unexpected {sorted(extra)}"
            )
        dtype = jnp.result_type(float)
        leaves = [jnp.asarray(data[name], dtype) for name in self.leaf_names]
        params = self.treedef.unflatten(leaves)
        self.check(params)
        return params

    def save(self, params, path: str | os.PathLike) -> None:
        """Write params as JSON (`to_dict`)."""
        Path(path).write_text(json.dumps(self.to_dict(params), indent=2) + "\n")

    def load(self, path: str | os.PathLike):
        """Read params written by `save` (or by hand in the same format); see `load_json`."""
        return load_json(path, self.from_dict)


def load_json(path: str | os.PathLike, parse):
    """parse(the JSON object in the file at path).

    A file that is not JSON, or that parse refuses (ValueError, TypeError,
    AttributeError), raises ValueError naming the file; a missing file raises
    FileNotFoundError.
    """
    text = Path(path).read_text()
    try:
        return parse(json.loads(text))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON: {exc}") from None
    except (ValueError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
