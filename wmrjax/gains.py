"""Controller gains: the parameters that the tuner fits."""

import json
import os
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array


class Gains(NamedTuple):
    """Gains of the two-loop controller (the FL baseline uses lam and k only).

    Units are those of the robust controller; FL's k is then in 1/s.
    """

    lam: Array  # (2,) Λ diagonal, 1/s: outer-loop error decay rates
    k: Array  # (2,) K diagonal, N·m·s/rad: inner-loop damping of s = v - v_c
    h: Array  # () H, 1/s: adaptation rate of the kinematic robust gain Γ̂ (m/s)
    psi: Array  # () Ψ, N·m·s/rad per s: adaptation rate of the dynamic robust gain Ŷ (N·m)
    varsigma: Array  # () ς, m: boundary layer of the kinematic robust term
    kappa: Array  # () κ, rad/s: boundary layer of the dynamic robust term

    @classmethod
    def paper(cls) -> "Gains":
        """Λ = K = diag(2, 2) from Section 4; H, Ψ, ς, κ are this project's choice.

        The paper gives no H, Ψ, ς, κ. With H = Ψ = 5, ς = 0.05 m, κ = 2 rad/s the
        robust controller on `paper_scenario()` keeps ‖e‖ ≈ 0.05 m after 10 s, and
        1 ms RK4 is converged (ς = 0.1 m leaves 0.094 m, too close to 0.1 m; κ = 1
        makes Ŷ/κ stiff enough for RK4 at 1 ms to inflate ∫‖τ‖²dt threefold).
        """
        return cls.create(lam=(2.0, 2.0), k=(2.0, 2.0), h=5.0, psi=5.0, varsigma=0.05, kappa=2.0)

    @classmethod
    def create(cls, *, lam, k, h, psi, varsigma, kappa) -> "Gains":
        """Gains as float arrays of the default dtype from plain numbers."""

        def arr(x):
            return jnp.asarray(x, dtype=jnp.result_type(float))

        return cls(arr(lam), arr(k), arr(h), arr(psi), arr(varsigma), arr(kappa))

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
        """Read gains written by `save` (or by hand in the same format)."""
        with open(path) as f:
            return cls.from_dict(json.load(f))
