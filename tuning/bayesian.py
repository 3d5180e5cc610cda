"""Bayesian optimisation and Optuna's other samplers as a tuner (--method optuna).

Optuna (an optional extra: `pip install -e '.[optuna]'`) samples the same coordinates
as the other tuners (`ParamSpace.to_vector`: the logs of positive parameters) within
the same box (`ParamSpace.box`), one float distribution per entry, named as
history.csv's columns (whose values are in natural units: the study's "lam1" of 0.69
is Λ₁ = 2). Its first trial is the initial parameters. Each iteration asks
the sampler for `trials` trials, scores them in one batched call on the iteration's
training batch (the objective, batch and rollouts of CMA-ES), and tells it the
losses. The study lives in an SQLite file (`STUDY_FILE` in the run's --out), so that
`optuna.load_study(study_name=STUDY_NAME, storage=storage_url(out))` opens it and
optuna-dashboard shows it; a --resume goes on with it.
"""

import functools
import importlib.util
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tuning.objective import Objective, candidates_loss
from tuning.tuner import Method, StepInfo

STUDY_FILE = "optuna_study.db"
STUDY_NAME = "wmrjax"
NEEDS = {  # sampler -> the modules it imports, and the extra that installs them
    "tpe": (("optuna",), "optuna"),
    "cmaes": (("optuna", "cmaes"), "optuna"),
    "gp": (("optuna", "torch"), "optuna-gp"),
}


def missing(sampler: str) -> str | None:
    """Why `sampler` cannot run here (a module it needs is not installed), or None."""
    modules, extra = NEEDS[sampler]
    absent = [m for m in modules if importlib.util.find_spec(m) is None]
    if not absent:
        return None
    return (
        f"--method optuna --sampler {sampler} needs {', '.join(absent)}: "
        f"python -m pip install -e '.[{extra}]'"
    )


def storage_url(out: Path) -> str:
    """The SQLite URL of the study of the run in `out`."""
    return f"sqlite:///{Path(out).resolve() / STUDY_FILE}"


class OptunaState(NamedTuple):
    """What a checkpoint keeps (the study itself is in its SQLite file, `storage_url`).

    Attributes:
        theta: (size,) the best trial's coordinates so far (the parameters returned now).
        loss: its training loss, on its own iteration's batch.
    """

    theta: np.ndarray
    loss: float


def optuna_method(
    objective: Objective,
    *,
    sampler: str,
    trials: int,
    box: tuple,
    seed: int,
    out: Path,
) -> Method:
    """An Optuna sampler as a `Method` ("optuna").

    sampler: "tpe", "cmaes" (Optuna's defaults: the mean at the box's centre, σ a sixth of
    its narrowest side; its x0 and sigma0 are deprecated) or "gp";
    trials: trials per iteration; box: (low, high) of θ (`ParamSpace.box`), finite
    (`tuning.preflight.check_optuna` says so before a run); seed: the sampler's; out:
    the run's directory, which holds the study.
    """
    import optuna

    low, high = (np.asarray(b, dtype=float) for b in box)
    names = objective.space.names()
    distributions = {
        name: optuna.distributions.FloatDistribution(float(lo), float(hi))
        for name, lo, hi in zip(names, low, high, strict=True)
    }
    population_loss = candidates_loss(objective)

    @functools.cache  # the study, loaded once per process
    def study_of():
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = optuna.create_study(
            study_name=STUDY_NAME,
            storage=storage_url(out),
            sampler=_sampler(optuna, sampler, seed),
            direction="minimize",
            load_if_exists=True,
        )
        _fail_interrupted(optuna, study)
        return study

    def init(theta0):
        theta0 = np.asarray(theta0, dtype=float)
        study_of().enqueue_trial(_as_trial(names, theta0, low, high))
        return OptunaState(theta0, math.inf)

    def step(state: OptunaState, batch):
        study = study_of()
        asked = [study.ask(distributions) for _ in range(trials)]
        thetas = np.array([[trial.params[n] for n in names] for trial in asked])
        losses, n_div = population_loss(jnp.asarray(thetas), batch)
        losses, n_div = np.asarray(losses), np.asarray(n_div)
        for trial, loss, diverged in zip(asked, losses, n_div, strict=True):
            trial.set_user_attr("diverged", int(diverged))
            if np.isfinite(loss):
                study.tell(trial, float(loss))
            else:  # ignored by the sampler (should not happen: divergence is penalised)
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
        finite = np.where(np.isfinite(losses), losses, np.inf)
        i = int(np.argmin(finite))
        if finite[i] < state.loss:
            state = state._replace(theta=thetas[i], loss=float(finite[i]))
        info = StepInfo(
            loss=float(finite[i]),
            grad_norm=float("nan"),
            skipped=0,
            diverged=int(n_div[i]),
            rollouts=trials * int(jax.tree.leaves(batch.scenarios)[0].shape[0]),
        )
        return state, info

    return Method(name="optuna", init=init, step=step, params=lambda s: jnp.asarray(s.theta))


def _as_trial(names, theta, low, high) -> dict[str, float]:
    """θ as a trial's parameters, clipped into the box (Optuna refuses a value outside)."""
    theta = np.clip(np.asarray(theta, dtype=float), low, high)
    return {name: float(v) for name, v in zip(names, theta, strict=True)}


def _sampler(optuna, name: str, seed: int):
    if name == "tpe":  # the constant liar: parallel trials are not drawn on top of each other
        return optuna.samplers.TPESampler(seed=seed, constant_liar=True)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed)
    return optuna.samplers.GPSampler(seed=seed)


def _fail_interrupted(optuna, study) -> None:
    """Mark FAIL the trials that a stopped run left running, so that a resumed study
    neither waits on them nor counts them."""
    for trial in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
