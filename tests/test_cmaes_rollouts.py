"""CMA-ES's rollout accounting: each generation counts the scenario-rollouts that its
population's loss runs (population × training batch), and no others."""

import jax
import numpy as np
from helpers import count_rollouts

import wmrjax as w
from tuning.cmaes import cmaes_method
from tuning.harness import run
from tuning.objective import Batch, Floors, Objective, Weights, batch_costs

POPULATION, GENERATIONS, BATCH = 4, 3, 2


def test_cmaes_counts_the_rollouts_it_runs(tmp_path, monkeypatch):
    ran = count_rollouts(monkeypatch)  # scenario-rollouts, as the compiled program runs them
    space, settings = w.gain_space(), w.Settings(dt=1e-3, t_final=0.5)
    objective = Objective(w.Robust(), settings, Weights(), Floors(), space)
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), BATCH)
    batch = Batch(scenarios, batch_costs(w.Gains.paper(), scenarios, w.Robust(), settings))
    method = cmaes_method(objective, sigma0=0.1, popsize=POPULATION, box=space.box(), seed=0)
    history = run(
        method,
        space.to_vector(w.Gains.paper()),
        space=space,
        iterations=GENERATIONS,
        train_batch=lambda it: batch,
        evaluate=lambda theta: {"heldout_loss": float(np.sum(np.square(theta)))},
        eval_every=1,
        checkpoint_every=0,
        out_dir=tmp_path,
        log=lambda line: None,
    ).history
    counts = [row["rollouts"] for row in history]
    assert counts == [g * POPULATION * BATCH for g in range(GENERATIONS + 1)]
    assert sum(ran) == counts[-1] == GENERATIONS * POPULATION * BATCH  # as many as it ran
