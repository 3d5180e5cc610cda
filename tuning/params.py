"""The tuned parameter vector: logs of the eight gain entries, with box bounds.

Fitting logs keeps every gain positive; the bounds (in natural units) keep the
search inside a region where 1 ms RK4 and the divergence limits make sense.
"""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from wmrjax import Gains

NAMES = ("lam1", "lam2", "k1", "k2", "h", "psi", "varsigma", "kappa")


class Bounds(NamedTuple):
    """Box bounds (low, high) in natural units, one pair per gain field."""

    lam: tuple[float, float] = (0.1, 20.0)  # 1/s
    k: tuple[float, float] = (0.05, 50.0)  # N·m·s/rad
    h: tuple[float, float] = (0.01, 100.0)  # 1/s
    psi: tuple[float, float] = (0.01, 200.0)  # N·m·s/rad per s
    varsigma: tuple[float, float] = (0.005, 1.0)  # m
    kappa: tuple[float, float] = (0.05, 20.0)  # rad/s

    def log_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the log-parameter vector, each (8,)."""
        pairs = [self.lam, self.lam, self.k, self.k, self.h, self.psi, self.varsigma, self.kappa]
        low, high = np.log(np.array(pairs)).T
        return low, high


def to_vector(gains: Gains) -> Array:
    """Gains -> log-parameter vector (8,), ordered as NAMES."""
    return jnp.log(jnp.concatenate([jnp.ravel(x) for x in gains]))


def to_gains(theta: Array) -> Gains:
    """Log-parameter vector (8,) -> Gains."""
    g = jnp.exp(theta)
    return Gains(lam=g[0:2], k=g[2:4], h=g[4], psi=g[5], varsigma=g[6], kappa=g[7])


def project(theta: Array, bounds: Bounds | None) -> Array:
    """Clip the log-parameters into the box (identity without bounds)."""
    if bounds is None:
        return theta
    low, high = bounds.log_arrays()
    return jnp.clip(theta, low, high)
