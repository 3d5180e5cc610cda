"""A controller with many parameters: the paper's robust law with its gains scheduled on time.

Λ, K, H and Ψ each take a value at every knot of `ScheduledRobust.knots` (s) and are
interpolated linearly between them (held after the last), ς and κ stay single: with
the default five knots, 5 × (2 + 2 + 1 + 1) + 2 = 32 parameters. Every knot starts at
`wmrjax.Gains.paper()`, where the law is the robust controller's exactly, so a tuner
can only gain by making the gains of the approach differ from those of tracking under
slip. The controller keeps its own clock in its state (dt/dt = 1), beside the robust
law's adaptive gains. The law's v̇_c leaves out the gains' own rate of change, a
small model error of the inner loop's feedforward while a gain changes.

It is the many-parameter problem of `python -m experiments.tuners`, and any tuner
takes it:

    python -m tuning.optimize --controller docs/examples/scheduled_gains.py:ScheduledRobust \\
        --grad-mode rev
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w
from wmrjax.control.gains import BOUNDS


class ScheduledGains(NamedTuple):
    """The parameters of `ScheduledRobust`, one row per knot (units of `wmrjax.Gains`).

    Attributes:
        lam: (knots, 2) Λ's diagonal at each knot, 1/s.
        k: (knots, 2) K's diagonal, N·m·s/rad.
        h: (knots,) H, 1/s.
        psi: (knots,) Ψ, N·m·s/rad per s.
        varsigma: () ς, m.
        kappa: () κ, rad/s.
    """

    lam: jax.Array
    k: jax.Array
    h: jax.Array
    psi: jax.Array
    varsigma: jax.Array
    kappa: jax.Array


@dataclasses.dataclass(frozen=True, kw_only=True)
class ScheduledRobust(w.Controller):
    """`wmrjax.Robust` with Λ, K, H, Ψ interpolated in time between knots.

    Attributes:
        knots: s, increasing, the first at 0: the times where the gains are set.
        robust: the robust law that each instant's gains drive.
    """

    knots: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 20.0)
    robust: w.Robust = w.Robust()

    def __post_init__(self):
        knots = np.asarray(self.knots, dtype=float)
        if knots.ndim != 1 or knots.size < 2 or knots[0] != 0 or np.any(np.diff(knots) <= 0):
            raise ValueError(f"knots must increase from 0, at least two, got {self.knots}")

    def space(self) -> w.ParamSpace:
        paper, n = w.Gains.paper(), len(self.knots)
        default = ScheduledGains(
            lam=jnp.tile(paper.lam, (n, 1)),
            k=jnp.tile(paper.k, (n, 1)),
            h=jnp.full(n, paper.h),
            psi=jnp.full(n, paper.psi),
            varsigma=paper.varsigma,
            kappa=paper.kappa,
        )
        return w.ParamSpace(default, ScheduledGains(*BOUNDS))

    def weights(self, t) -> jax.Array:
        """(knots,) each knot's weight at time t (s): linear between the two knots around
        t, held past the last; they sum to 1."""
        knots = jnp.asarray(self.knots, dtype=jnp.result_type(t))
        t = jnp.clip(t, knots[0], knots[-1])
        one = jnp.ones(1, knots.dtype)
        up = jnp.concatenate([one, jnp.clip((t - knots[:-1]) / jnp.diff(knots), 0, 1)])
        down = jnp.concatenate([jnp.clip((knots[1:] - t) / jnp.diff(knots), 0, 1), one])
        return jnp.minimum(up, down)

    def gains_at(self, params: ScheduledGains, t) -> w.Gains:
        """The `wmrjax.Gains` at time t (s)."""
        weights = self.weights(t)
        return w.Gains(
            lam=weights @ params.lam,
            k=weights @ params.k,
            h=weights @ params.h,
            psi=weights @ params.psi,
            varsigma=params.varsigma,
            kappa=params.kappa,
        )

    def init_state(self, params: ScheduledGains, model: w.RobotParams):
        clock = jnp.zeros((), jnp.result_type(model.r))
        return clock, self.robust.init_state(self.gains_at(params, clock), model)

    def __call__(self, target, pose, wheel_speed, state, params, model) -> w.ControlOutput:
        clock, adaptive = state
        gains = self.gains_at(params, clock)
        out = self.robust(target, pose, wheel_speed, adaptive, gains, model)
        return out._replace(state_rate=(jnp.ones_like(clock), out.state_rate))

    def inner_gain(self, params, state, model):
        clock, adaptive = state
        return self.robust.inner_gain(self.gains_at(params, clock), adaptive, model)

    @property
    def singular(self) -> bool:
        return self.robust.singular
