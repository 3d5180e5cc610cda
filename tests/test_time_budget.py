"""--time-budget: every tuner stops once its tuning time (elapsed less the held-out
evaluations) passes it, evaluated and checkpointed where it stopped (`tuning.harness`)."""

import pickle
import time

import numpy as np
import pytest

import wmrjax as w
from tuning import optimize
from tuning.harness import CHECKPOINT, run
from tuning.tuner import Method, StepInfo


def _sleeper(seconds: float) -> Method:
    """A method whose every step takes `seconds` and counts one rollout."""

    def step(state, batch):
        time.sleep(seconds)
        return state + 1, StepInfo(0.0, float("nan"), 0, 0, 1)

    return Method("sleeper", lambda theta0: 0, step, lambda state: np.zeros(1) + state)


def _sleep_run(tmp_path, *, budget, resume=False):
    evaluations = []

    def evaluate(theta):
        evaluations.append(float(theta[0]))
        time.sleep(0.05)  # held-out time: not the tuner's
        return {"heldout_loss": 1.0 / (1.0 + float(theta[0]))}

    result = run(
        _sleeper(0.02),
        np.zeros(1),
        space=w.ParamSpace({"x": np.zeros(1)}, {"x": w.Real()}),
        iterations=1000,
        train_batch=lambda it: None,
        evaluate=evaluate,
        eval_every=3,
        checkpoint_every=100,
        out_dir=tmp_path,
        resume=resume,
        time_budget=budget,
        log=lambda line: None,
    )
    return result, evaluations


def test_the_time_budget_stops_a_tuner_and_evaluates_where_it_stopped(tmp_path):
    result, evaluations = _sleep_run(tmp_path, budget=0.2)
    last, before = result.history[-1], result.history[-2]
    assert last["iteration"] <= 10  # at least 0.02 s a step: 0.2 s of tuning within 10 steps
    assert last["elapsed_s"] - last["eval_s"] >= 0.2 > before["elapsed_s"] - before["eval_s"]
    assert last["eval_s"] >= 0.05 * (len(evaluations) - 1)  # every evaluation counted apart
    assert "heldout_loss" in last and result.archive[-1].iteration == last["iteration"]
    with open(tmp_path / CHECKPOINT.format("sleeper"), "rb") as f:
        assert pickle.load(f)["iteration"] == last["iteration"]  # checkpointed where it stopped
    again, _ = _sleep_run(tmp_path, budget=0.2, resume=True)
    rows = [(r["iteration"], r["elapsed_s"]) for r in again.history]  # NaN != NaN: not ==
    assert rows == [(r["iteration"], r["elapsed_s"]) for r in result.history]  # nothing more


def test_time_budget_is_a_setting_of_the_command_line():
    config = optimize.parse_args(["--time-budget", "12.5"])
    assert config.time_budget == 12.5 and config.to_dict()["time_budget"] == 12.5
    with pytest.raises(SystemExit):
        optimize.parse_args(["--time-budget", "0"])
