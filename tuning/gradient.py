"""Gradient tuner: optax Adam on the log-gains, robust to cliffs in the loss."""

import jax
import jax.numpy as jnp
import optax

from tuning.objective import Horizon, batch_loss
from tuning.params import Bounds, project
from tuning.tuner import Method, StepInfo
from wmrjax import CostConfig
from wmrjax.devices import replicate


def make_optimizer(learning_rate: float, clip_norm: float, max_bad_steps: int):
    """clip_by_global_norm → adam, skipped wholesale when the gradient is not finite."""
    return optax.apply_if_finite(
        optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(learning_rate)),
        max_consecutive_errors=max_bad_steps,
    )


def loss_and_grad(cost: CostConfig, horizon: Horizon, grad_mode: str):
    """theta, scenarios -> ((mean loss, Costs), gradient), by reverse or forward mode.

    Forward mode pushes eight tangents through the rollout: memory independent of
    the horizon, and the same gradient as reverse mode.
    """

    def loss(theta, scenarios):
        return batch_loss(theta, scenarios, cost, horizon)

    if grad_mode == "rev":
        return jax.value_and_grad(loss, has_aux=True)
    if grad_mode == "fwd":

        def forward(theta, scenarios):
            def with_aux(th):
                value, costs = loss(th, scenarios)
                return value, (value, costs)

            grad, aux = jax.jacfwd(with_aux, has_aux=True)(theta)
            return aux, grad

        return forward
    raise ValueError(f"grad_mode must be 'rev' or 'fwd', got {grad_mode!r}")


def gradient_method(
    cost: CostConfig,
    horizon: Horizon,
    *,
    learning_rate: float,
    clip_norm: float,
    bounds: Bounds | None,
    grad_mode: str = "rev",
    max_bad_steps: int = 1000,
) -> Method:
    """The default tuner as a `Method`; its state is (theta, optimizer state)."""
    optimizer = make_optimizer(learning_rate, clip_norm, max_bad_steps)
    value_and_grad = loss_and_grad(cost, horizon, grad_mode)

    @jax.jit
    def update(theta, opt_state, scenarios):
        (loss, costs), grad = value_and_grad(theta, scenarios)
        updates, opt_state = optimizer.update(grad, opt_state, theta)
        theta = project(optax.apply_updates(theta, updates), bounds)
        return theta, opt_state, loss, jnp.linalg.norm(grad), jnp.sum(costs.diverged)

    def step(state, scenarios):
        theta, opt_state = state
        theta, opt_state, loss, grad_norm, n_div = update(theta, opt_state, scenarios)
        info = StepInfo(
            loss=float(loss),
            grad_norm=float(grad_norm),
            skipped=int(opt_state.total_notfinite),
            diverged=int(n_div),
            rollouts=int(jax.tree.leaves(scenarios)[0].shape[0]),
        )
        return (theta, opt_state), info

    return Method(
        name="gradient",
        init=lambda theta: replicate((theta, optimizer.init(theta))),
        step=step,
        params=lambda state: state[0],
    )
