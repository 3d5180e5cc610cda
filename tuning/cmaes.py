"""Black-box baseline: CMA-ES (package `cma`) on the same coordinates and objective."""

import cma
import jax
import jax.numpy as jnp
import numpy as np

from tuning.objective import Objective, candidates_loss
from tuning.tuner import Method, StepInfo


def cmaes_method(
    objective: Objective,
    *,
    sigma0: float,
    popsize: int | None,
    box: tuple | None,
    seed: int,
) -> Method:
    """CMA-ES as a `Method`: each population is scored in one call vmapped over θ.

    box: (low, high) of θ (`ParamSpace.box`), cma's bounds; None: unbounded.
    """
    population_loss = candidates_loss(objective)

    def init(theta0):
        options = {"seed": seed + 1, "verbose": -9}  # cma treats seed 0 as "random"
        if popsize:
            options["popsize"] = popsize
        if box is not None:
            options["bounds"] = [list(box[0]), list(box[1])]
        return cma.CMAEvolutionStrategy(np.asarray(theta0, dtype=float), sigma0, options)

    def step(es, batch):
        candidates = np.asarray(es.ask())
        losses, n_div = population_loss(jnp.asarray(candidates), batch)
        losses = np.asarray(losses)
        # a non-finite loss (should not happen: divergence is penalised) ranks last
        finite = np.where(np.isfinite(losses), losses, np.inf)
        es.tell(list(candidates), list(np.nan_to_num(finite, posinf=1e300)))
        info = StepInfo(
            loss=float(finite.min()),
            grad_norm=float("nan"),
            skipped=0,
            diverged=int(n_div[np.argmin(finite)]),
            rollouts=len(candidates) * int(jax.tree.leaves(batch.scenarios)[0].shape[0]),
        )
        return es, info

    return Method(
        name="cmaes",
        init=init,
        step=step,
        params=lambda es: jnp.asarray(es.result.xfavorite),
    )
