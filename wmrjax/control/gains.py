"""Controller gains: the parameters that the tuner fits."""

import json
import os
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax._infra.validation import check_batch_shape, concrete, reject_sequences
from wmrjax.params.space import ParamSpace, Positive, load_json

SHAPES = {"lam": (2,), "k": (2,), "h": (), "psi": (), "varsigma": (), "kappa": ()}


class Gains(NamedTuple):
    """Gains of the two-loop controller (the FL baseline uses lam and k only).

    Build them from plain numbers with `Gains.create` (or `Gains.paper()`);
    every field is an array. Units are those of the robust controller; FL's k
    is then in 1/s.

    Attributes:
        lam: (2,) Λ diagonal, 1/s: outer-loop error decay rates.
        k: (2,) K diagonal, N·m·s/rad: inner-loop damping of s = v - v_c.
        h: () H, 1/s: adaptation rate of the kinematic robust gain Γ̂ (m/s).
        psi: () Ψ, N·m·s/rad per s: adaptation rate of the dynamic robust gain Ŷ (N·m).
        varsigma: () ς, m: boundary layer of the kinematic robust term.
        kappa: () κ, rad/s: boundary layer of the dynamic robust term.
    """

    lam: Array
    k: Array
    h: Array
    psi: Array
    varsigma: Array
    kappa: Array

    @classmethod
    def paper(cls) -> "Gains":
        """Λ = K = diag(2, 2) from Section 4; H, Ψ, ς, κ are this project's choice.

        The paper gives no H, Ψ, ς, κ. H = Ψ = 5, ς = 0.05 m, κ = 2 rad/s are chosen
        on `paper_scenario()` for the settled error and for an inner loop that 1 ms
        RK4 integrates (the runs behind them: docs/model.md, "Modelling choices in
        brief").
        """
        return cls.create(lam=(2.0, 2.0), k=(2.0, 2.0), h=5.0, psi=5.0, varsigma=0.05, kappa=2.0)

    @classmethod
    def create(cls, *, lam, k, h, psi, varsigma, kappa) -> "Gains":
        """Gains as float arrays of the default dtype from plain numbers.

        lam and k take two numbers (the diagonals), the others one; a wrong
        shape raises ValueError naming the field.
        """
        values = dict(lam=lam, k=k, h=h, psi=psi, varsigma=varsigma, kappa=kappa)
        for name, value in values.items():
            if np.shape(value) != SHAPES[name]:
                example = "[2.0, 2.0]" if SHAPES[name] else "5.0"
                raise ValueError(
                    f"gains.{name} must have shape {SHAPES[name]}, got {np.shape(value)} "
                    f"({value!r}); for example {name}={example}"
                )
        return cls(**{n: jnp.asarray(v, dtype=jnp.result_type(float)) for n, v in values.items()})

    def to_dict(self) -> dict:
        """Plain-float dict: {"lam": [Λ1, Λ2], "k": [K1, K2], "h": H, ...}."""
        return {
            name: [float(x) for x in jnp.ravel(value)] if jnp.ndim(value) else float(value)
            for name, value in zip(self._fields, self, strict=True)
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Gains":
        """Inverse of `to_dict`; a missing or extra key raises ValueError."""
        missing = set(cls._fields) - set(data)
        extra = set(data) - set(cls._fields)
        if missing or extra:
            raise ValueError(
                f"gains need exactly the keys {list(cls._fields)}; "
                f"missing {sorted(missing)}, unexpected {sorted(extra)}"
            )
        return cls.create(**{name: data[name] for name in cls._fields})

    def save(self, path: str | os.PathLike) -> None:
        """Write the gains as JSON (plain floats)."""
        with open(path, "w") as f:
            json.dump(self.to_dict(), f, indent=2)
            f.write("\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Gains":
        """Read gains written by `save` (or by hand in the same format).

        A file that is not JSON, or holds the wrong keys or shapes, raises
        ValueError naming the file; a missing file raises FileNotFoundError.
        """
        return load_json(path, cls.from_dict)


# the box the tuner searches, in natural units: where 1 ms RK4 and the divergence limits make sense
BOUNDS = Gains(
    lam=Positive(0.1, 20.0),  # 1/s
    k=Positive(0.05, 50.0),  # N·m·s/rad
    h=Positive(0.01, 100.0),  # 1/s
    psi=Positive(0.01, 200.0),  # N·m·s/rad per s
    varsigma=Positive(0.005, 1.0),  # m
    kappa=Positive(0.05, 20.0),  # rad/s
)


def gain_space(default: Gains | None = None) -> ParamSpace:
    """The space of `Gains`: every entry positive, searched as its log, within `BOUNDS`.

    default: the default gains (`Gains.paper()` if None).
    """
    return ParamSpace(Gains.paper() if default is None else default, BOUNDS)


def check_gains(gains: Gains, batch_ndim: int = 0) -> None:
    """Every gain must have its shape, be finite and be strictly positive."""
    if not isinstance(gains, Gains):
        raise ValueError(f"gains must be a wmrjax.Gains, got {type(gains).__name__}")
    reject_sequences(
        gains,
        "gains",
        "build them with Gains.create(lam=[2.0, 2.0], k=..., ...), which converts plain numbers",
    )
    batch_shape = None
    for name, leaf in zip(gains._fields, gains, strict=True):
        batch_shape = check_batch_shape(
            name, np.shape(leaf), SHAPES[name], batch_ndim, batch_shape, "gains"
        )
        value = concrete(leaf)
        if value is not None and not (np.all(np.isfinite(value)) and np.all(value > 0)):
            raise ValueError(f"gains.{name} must be finite and > 0, got {value}")
