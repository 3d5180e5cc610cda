"""Gradient tuner: optax Adam on the parameter space's coordinates (log-gains), robust to
cliffs in the loss, with the gradient by reverse or forward mode (`GradMode`), or by the
rule that picks one of them from the parameter count (`AutoMode`, the default)."""

import abc
import dataclasses

import jax
import jax.numpy as jnp
import optax
from jax import Array

from tuning.adversary import Adversary, attack, robust_loss
from tuning.objective import Objective, batch_loss
from tuning.tuner import Method, StepInfo
from wmrjax._infra.devices import replicate
from wmrjax._infra.named import Named

# the most parameters for which forward mode tunes faster, its compile included; reverse
# mode above (docs/performance.md, "2026-12-25: a lean Numba model, and the gradient mode
# by rule")
FORWARD_MODE_MAX_PARAMS = 8


class GradMode(Named, option="grad_mode"):
    """How the tuner differentiates its loss; subclass it as a `@dataclass(frozen=True)`.
    `GradMode.of(name)` makes a named one ("auto", "rev", "fwd": `--grad-mode`)."""

    @abc.abstractmethod
    def value_and_grad(self, loss):
        """(theta, batch) -> ((value, aux), gradient) for loss: (theta, batch) -> (value, aux)."""

    def for_size(self, n_params: int) -> "GradMode":
        """The mode that differentiates a loss of `n_params` parameters: this one."""
        return self


@dataclasses.dataclass(frozen=True)
class ReverseMode(GradMode, name="rev"):
    """Reverse mode, `jax.value_and_grad`: one backward pass, memory growing with the horizon."""

    def value_and_grad(self, loss):
        return jax.value_and_grad(loss, has_aux=True)


@dataclasses.dataclass(frozen=True)
class ForwardMode(GradMode, name="fwd"):
    """Forward mode, `jax.jacfwd`: one tangent per parameter (eight for the gains) through
    the rollout; memory independent of the horizon, and the same gradient as reverse mode."""

    def value_and_grad(self, loss):
        def forward(theta, batch):
            def with_aux(th):
                value, aux = loss(th, batch)
                return value, (value, aux)

            grad, aux = jax.jacfwd(with_aux, has_aux=True)(theta)
            return aux, grad

        return forward


@dataclasses.dataclass(frozen=True)
class AutoMode(GradMode, name="auto"):
    """Forward mode for at most `FORWARD_MODE_MAX_PARAMS` parameters, reverse mode for more:
    the mode whose compile and default run of steps take less time, as measured on 2 CPU
    cores (docs/performance.md, "2026-12-25: a lean Numba model, and the gradient mode by
    rule"; `python -m experiments.benchmark` measures it anew)."""

    def for_size(self, n_params: int) -> GradMode:
        return ForwardMode() if n_params <= FORWARD_MODE_MAX_PARAMS else ReverseMode()

    def value_and_grad(self, loss):
        def by_size(theta, batch):
            n_params = sum(leaf.size for leaf in jax.tree.leaves(theta))
            return self.for_size(n_params).value_and_grad(loss)(theta, batch)

        return by_size


def grad_mode_line(grad_mode: GradMode | str, n_params: int) -> str:
    """What the log says of the gradient: the mode used for `n_params` parameters, and why."""
    grad_mode = GradMode.of(grad_mode)
    used = grad_mode.for_size(n_params)
    kinds = ((ForwardMode, "forward mode"), (ReverseMode, "reverse mode"))
    kind = next((name for cls, name in kinds if isinstance(used, cls)), repr(used))
    if isinstance(grad_mode, AutoMode):
        why = (
            f"--grad-mode auto: forward mode up to {FORWARD_MODE_MAX_PARAMS} parameters, "
            f"reverse above; {n_params} here"
        )
    else:
        why = f"--grad-mode {grad_mode.shorthand() or repr(grad_mode)}"
    return f"gradient: {kind} ({why})"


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


def loss_and_grad(objective: Objective, grad_mode: GradMode | str, loss=None):
    """theta, batch -> ((loss, (Terms, Costs)), gradient), by `grad_mode` (or its name).

    batch: a `tuning.objective.Batch` (scenarios and their reference costs); loss:
    (theta, batch) -> (value, aux), default `batch_loss` of the objective.
    """
    if loss is None:

        def loss(theta, batch):
            return batch_loss(theta, batch.scenarios, batch.reference, objective)

    return GradMode.of(grad_mode).value_and_grad(loss)


def gradient_method(
    objective: Objective,
    *,
    learning_rate: float,
    clip_norm: float,
    box: tuple | None,
    decay_steps: int,
    lr_final: float = 1.0,
    grad_mode: GradMode | str = AutoMode(),
    max_bad_steps: int = 1000,
    average_from: int | None = None,
    adversary: Adversary | None = None,
    points0: Array | None = None,
) -> Method:
    """The default tuner as a `Method`; its state is (theta, optimizer state, steps
    taken, average of the iterates, how many it holds[, adversarial points]).

    box: (low, high) of θ that each update is clipped into (`ParamSpace.box`); None: none.

    grad_mode: how the gradient is taken, a `GradMode` or its name.

    average_from: the returned gains are the mean of the log-gains after each
    update from this one on (Polyak-Ruppert averaging: the iterates of a noisy
    gradient scatter around the minimiser, and their mean is closer to it, and
    less sensitive to where one unlucky batch left the last one); None: the
    last iterate.

    adversary: robust tuning (`tuning.adversary`): each step attacks the batch first,
    from the points (pool size, its space's size) where the last visit of each pool
    scenario left them, points0 at the start; batches then need their `index`.
    """
    optimizer = make_optimizer(learning_rate, clip_norm, max_bad_steps, decay_steps, lr_final)
    # a bad name fails here, not in the first step
    grad_mode = GradMode.of(grad_mode).for_size(objective.space.size)

    @jax.jit
    def update(theta, opt_state, batch, points):
        if adversary is None:
            value_and_grad = loss_and_grad(objective, grad_mode)
        else:
            moved = attack(theta, batch, points[batch.index], objective, adversary)
            points = points.at[batch.index].set(moved)

            def mixed(th, b):
                return robust_loss(th, b, moved, objective, adversary)

            value_and_grad = loss_and_grad(objective, grad_mode, mixed)
        (loss, (_, costs)), grad = value_and_grad(theta, batch)
        updates, opt_state = optimizer.update(grad, opt_state, theta)
        theta = optax.apply_updates(theta, updates)
        theta = theta if box is None else jnp.clip(theta, *box)
        return theta, opt_state, points, loss, jnp.linalg.norm(grad), jnp.sum(costs.diverged)

    def step(state, batch):
        if len(state) == 2:  # a checkpoint from before the averaging: the last iterate
            state = (*state, 0, state[0], 0)
        theta, opt_state, steps, mean, n_mean, *points = state
        points = points[0] if points else None
        theta, opt_state, points, loss, grad_norm, n_div = update(theta, opt_state, batch, points)
        steps += 1
        if average_from is not None and steps >= average_from:
            n_mean += 1
            mean = theta if n_mean == 1 else mean + (theta - mean) / n_mean
        info = StepInfo(
            loss=float(loss),
            grad_norm=float(grad_norm),
            skipped=int(opt_state.total_notfinite),
            diverged=int(n_div),
            rollouts=int(jax.tree.leaves(batch.scenarios)[0].shape[0]) * rollouts_per_scenario,
        )
        state = (theta, opt_state, steps, mean, n_mean)
        return (state if points is None else (*state, points)), info

    # the rollouts of a step per scenario: value and gradient, plus the attack's steps and
    # the attacked value and gradient
    rollouts_per_scenario = 1 if adversary is None else 2 + adversary.steps

    def init(theta):
        state = (*replicate((theta, optimizer.init(theta))), 0, theta, 0)
        return state if adversary is None else (*state, replicate(points0))

    return Method(
        name="gradient",
        init=init,
        step=step,
        params=lambda state: state[3] if state[4] else state[0],
    )
