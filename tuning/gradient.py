"""Gradient tuner: optax Adam on the parameter space's coordinates (log-gains), robust to
cliffs in the loss."""

import jax
import jax.numpy as jnp
import optax

from tuning.objective import Objective, batch_loss
from tuning.tuner import Method, StepInfo
from wmrjax.devices import replicate


def make_optimizer(
    learning_rate: float, clip_norm: float, max_bad_steps: int, decay_steps: int, lr_final: float
):
    """clip_by_global_norm → adam, skipped wholesale when the gradient is not finite.

    The learning rate falls from `learning_rate` to `lr_final` × it along a cosine
    over `decay_steps` updates, and stays there (lr_final = 1: constant).
    """
    schedule = optax.cosine_decay_schedule(learning_rate, decay_steps, alpha=lr_final)
    return optax.apply_if_finite(
        optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(schedule)),
        max_consecutive_errors=max_bad_steps,
    )


def loss_and_grad(objective: Objective, grad_mode: str):
    """theta, batch -> ((loss, (Terms, Costs)), gradient), by reverse or forward mode.

    batch: a `tuning.objective.Batch` (scenarios and their reference costs).

    Forward mode pushes one tangent per parameter (eight for the gains) through the
    rollout: memory independent of the horizon, and the same gradient as reverse mode.
    """

    def loss(theta, batch):
        return batch_loss(theta, batch.scenarios, batch.reference, objective)

    if grad_mode == "rev":
        return jax.value_and_grad(loss, has_aux=True)
    if grad_mode == "fwd":

        def forward(theta, batch):
            def with_aux(th):
                value, aux = loss(th, batch)
                return value, (value, aux)

            grad, aux = jax.jacfwd(with_aux, has_aux=True)(theta)
            return aux, grad

        return forward
    raise ValueError(f"grad_mode must be 'rev' or 'fwd', got {grad_mode!r}")


def gradient_method(
    objective: Objective,
    *,
    learning_rate: float,
    clip_norm: float,
    box: tuple | None,
    decay_steps: int,
    lr_final: float = 1.0,
    grad_mode: str = "rev",
    max_bad_steps: int = 1000,
    average_from: int | None = None,
) -> Method:
    """The default tuner as a `Method`; its state is (theta, optimizer state, steps
    taken, average of the iterates, how many it holds).

    box: (low, high) of θ that each update is clipped into (`ParamSpace.box`); None: none.

    average_from: the returned gains are the mean of the log-gains after each
    update from this one on (Polyak-Ruppert averaging: the iterates of a noisy
    gradient scatter around the minimiser, and their mean is closer to it, and
    less sensitive to where one unlucky batch left the last one); None: the
    last iterate.
    """
    optimizer = make_optimizer(learning_rate, clip_norm, max_bad_steps, decay_steps, lr_final)
    value_and_grad = loss_and_grad(objective, grad_mode)

    @jax.jit
    def update(theta, opt_state, batch):
        (loss, (_, costs)), grad = value_and_grad(theta, batch)
        updates, opt_state = optimizer.update(grad, opt_state, theta)
        theta = optax.apply_updates(theta, updates)
        theta = theta if box is None else jnp.clip(theta, *box)
        return theta, opt_state, loss, jnp.linalg.norm(grad), jnp.sum(costs.diverged)

    def step(state, batch):
        if len(state) == 2:  # a checkpoint from before the averaging: the last iterate
            state = (*state, 0, state[0], 0)
        theta, opt_state, steps, mean, n_mean = state
        theta, opt_state, loss, grad_norm, n_div = update(theta, opt_state, batch)
        steps += 1
        if average_from is not None and steps >= average_from:
            n_mean += 1
            mean = theta if n_mean == 1 else mean + (theta - mean) / n_mean
        info = StepInfo(
            loss=float(loss),
            grad_norm=float(grad_norm),
            skipped=int(opt_state.total_notfinite),
            diverged=int(n_div),
            rollouts=int(jax.tree.leaves(batch.scenarios)[0].shape[0]),
        )
        return (theta, opt_state, steps, mean, n_mean), info

    return Method(
        name="gradient",
        init=lambda theta: (*replicate((theta, optimizer.init(theta))), 0, theta, 0),
        step=step,
        params=lambda state: state[3] if state[4] else state[0],
    )
