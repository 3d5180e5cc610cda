"""--method optuna (`tuning.bayesian`): the trials it scores and counts, the study it keeps in
its SQLite file, resuming it, and what it needs."""

import importlib.util
import json

import jax
import numpy as np
import pytest
from helpers import count_rollouts, flat

import wmrjax as w
from tuning import bayesian, optimize
from tuning.bayesian import STUDY_NAME, optuna_method, storage_url
from tuning.config import TuneConfig
from tuning.harness import run
from tuning.objective import Batch, Floors, Objective, Weights, batch_costs
from tuning.preflight import check_optuna

optuna = pytest.importorskip("optuna")

TRIALS, STEPS, BATCH = 3, 4, 2


def _objective():
    space, settings = w.gain_space(), w.Settings(dt=1e-3, t_final=0.3)
    return Objective(w.Robust(), settings, Weights(), Floors(), space)


def _batch(objective):
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), BATCH)
    settings = objective.settings
    return Batch(scenarios, batch_costs(w.Gains.paper(), scenarios, w.Robust(), settings))


def _run(method, objective, out_dir, steps=STEPS, resume=False):
    batch = _batch(objective)
    return run(
        method,
        objective.space.to_vector(w.Gains.paper()),
        space=objective.space,
        iterations=steps,
        train_batch=lambda it: batch,
        evaluate=lambda theta: {"heldout_loss": float(np.sum(np.square(theta)))},
        eval_every=2,
        checkpoint_every=1,
        out_dir=out_dir,
        resume=resume,
        log=lambda line: None,
    )


def _method(objective, out_dir, sampler="tpe"):
    space = objective.space
    return optuna_method(
        objective, sampler=sampler, trials=TRIALS, box=space.box(), seed=0, out=out_dir
    )


def test_optuna_scores_counts_and_keeps_its_trials_and_returns_the_best(tmp_path, monkeypatch):
    ran = count_rollouts(monkeypatch)  # scenario-rollouts, as the compiled program runs them
    objective = _objective()
    result = _run(_method(objective, tmp_path), objective, tmp_path)
    counts = [row["rollouts"] for row in result.history]
    assert counts == [s * TRIALS * BATCH for s in range(STEPS + 1)]
    assert sum(ran) == counts[-1]  # as many as it ran

    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_url(tmp_path))
    assert len(study.trials) == STEPS * TRIALS
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    space = objective.space
    theta0 = np.asarray(space.to_vector(w.Gains.paper()))
    first = np.array([study.trials[0].params[n] for n in space.names()])
    np.testing.assert_allclose(first, theta0, rtol=1e-15)  # it starts where the others do
    low, high = space.box()
    for trial in study.trials:
        values = np.array([trial.params[n] for n in space.names()])
        assert np.all(values >= low) and np.all(values <= high)
    best = np.array([study.best_trial.params[n] for n in space.names()])
    np.testing.assert_array_equal(np.asarray(result.theta), best)
    losses = [row["loss"] for row in result.history[1:]]
    assert min(losses) == study.best_value  # each row: the best of its step's trials


def test_optuna_resumes_its_study_and_fails_what_a_stop_left_running(tmp_path):
    objective = _objective()
    _run(_method(objective, tmp_path), objective, tmp_path, steps=2)  # checkpointed at 2
    # then, as if a third step had told its trials and a fourth had asked one, and stopped
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_url(tmp_path))
    for _ in range(TRIALS):
        study.tell(study.ask(), 50.0)
    stale = study.ask()
    resumed = _run(_method(objective, tmp_path), objective, tmp_path, steps=STEPS, resume=True)
    assert [row["iteration"] for row in resumed.history] == list(range(STEPS + 1))
    assert resumed.history[-1]["rollouts"] == STEPS * TRIALS * BATCH  # the history's own
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_url(tmp_path))
    states = [t.state for t in study.trials]
    told_after_the_checkpoint = TRIALS  # kept in the study, for the sampler
    assert states.count(optuna.trial.TrialState.COMPLETE) == (
        STEPS * TRIALS + told_after_the_checkpoint
    )
    assert study.trials[stale.number].state == optuna.trial.TrialState.FAIL


@pytest.mark.parametrize("sampler", ["cmaes", "gp"])
def test_optunas_other_samplers_tune(tmp_path, sampler):
    """Past their start: the GP's 10 random trials, CMA-ES's first trial and a generation
    of its 4 + 3 ln 8 = 10, so that the model and the update run."""
    needs = {"cmaes": "cmaes", "gp": "torch"}[sampler]
    pytest.importorskip(needs)
    objective, steps = _objective(), 4  # 12 trials
    result = _run(_method(objective, tmp_path, sampler), objective, tmp_path, steps=steps)
    assert result.history[-1]["rollouts"] == steps * TRIALS * BATCH
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_url(tmp_path))
    assert len(study.trials) == steps * TRIALS
    if sampler == "cmaes":  # the trials after its first generation come from CMA-ES
        attrs = study.trials[-1].system_attrs
        assert any("generation" in key for key in attrs), attrs


def test_a_sampler_whose_package_is_missing_is_refused_up_front(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        bayesian.importlib.util, "find_spec", lambda name: None if name == "torch" else real(name)
    )
    config = TuneConfig.of(method="optuna", optuna_sampler="gp")
    with pytest.raises(
        ValueError, match=r"needs torch: python -m pip install -e '\.\[optuna-gp\]'"
    ):
        check_optuna(config, w.gain_space())
    check_optuna(config.replace(optuna_sampler="tpe"), w.gain_space())  # TPE needs no torch


def test_optuna_needs_a_box_for_every_parameter():
    with pytest.raises(SystemExit):
        optimize.parse_args(["--method", "optuna", "--no-bounds"])
    with pytest.raises(ValueError, match="--method optuna samples the parameters' box"):
        TuneConfig.of(method="optuna", bounds=False).checked()
    space = w.ParamSpace({"k": np.array(1.0)}, {"k": w.Real()})
    with pytest.raises(ValueError, match=r"\['k'\] have an infinite bound"):
        check_optuna(TuneConfig.of(method="optuna"), space)


TINY = [
    *("--method", "optuna", "--batch-size", "2", "--pool-size", "2", "--heldout-size", "1"),
    *("--family-size", "0"),  # the families' report: tests/test_tuning.py
    *("--t-final", "1.0", "--error-start", "0.5", "--eval-every", "1", "--no-plots"),
]


def test_the_command_line_warns_when_optuna_returns_the_initial_gains_and_resumes(tmp_path):
    out = tmp_path / "run"
    argv = [*TINY, "--optuna-steps", "1", "--optuna-trials", "1", "--out", str(out)]
    result = optimize.main(argv)  # one trial: the initial gains, so nothing beat them
    assert result["unchanged"] and optimize.exit_status(result) == 3
    assert any("returns the initial gains unchanged" in line for line in result["warnings"])
    np.testing.assert_allclose(flat(w.Gains.load(out / "gains.json")), flat(w.Gains.paper()))
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**config, "optuna_steps": 3}))
    again = optimize.main(["--resume", "--out", str(out)])
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage_url(out))
    assert len(study.trials) == 3 and again["methods"]["optuna"]["rollouts"] == 3 * 1 * 2
