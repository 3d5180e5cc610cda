"""The verdict of an identification: each cause on its own, the files that carry it, and
logs that the model cannot explain."""

import json
from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from wmrjax import Gains, figure_eight, paper_scenario, simulate, with_knots
from wmrjax.identification.identify import identify
from wmrjax.identification.leaves import guess_scenario
from wmrjax.identification.prediction import Prediction
from wmrjax.identification.spread import load_identified
from wmrjax.identification.verdict import verdict
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.scenario_file import scenario_to_dict
from wmrjax.io.simulated_log import LogNoise, log_from_trajectory


def judged(**changes):
    """The verdict of a two-entry fit that explains its log, with `changes`."""
    fit = dict(
        names=("robot.m_g", "slip.amp1"),
        estimate=np.array([13.0, 2.0]),
        identifiable=np.array([True, True]),
        at_bound=np.array([False, False]),
        residual_rms_sigma=np.ones(5),
        base_residual_rms_sigma=np.full(5, 20.0),
        prediction=Prediction(2.0, 1.5, 0.03),
        converged=True,
        evaluations=8,
    )
    return verdict(SimpleNamespace(**(fit | changes)))


def test_a_fit_that_explains_its_log_passes():
    assert judged() == (False, (), "", ())
    # exactly 1.5 noise levels, exactly half the base's prediction error: still explained
    assert not judged(residual_rms_sigma=np.full(5, 1.5)).failed
    assert not judged(prediction=Prediction(2.0, 1.0, 0.5)).failed


@pytest.mark.parametrize(
    "changes, cause, advice",
    [
        (
            dict(residual_rms_sigma=np.array([1.0, 1.0, 1.6, 1.0, 1.0])),
            "residual RMS above 1.5 noise levels: theta 1.6",
            "--knots",
        ),
        (
            dict(residual_rms_sigma=np.array([1.0, np.nan, 1.0, 1.0, 1.0])),
            "residual RMS above 1.5 noise levels: y nan",
            "--wheel-speed-noise",
        ),
        (
            dict(prediction=Prediction(2.0, 1.0, 0.51)),
            "2 s prediction error 0.51 m, not at most 0.5 of the base's 1 m",
            "--base nearer the robot",
        ),
        (
            dict(estimate=np.array([995.0, 2.0]), at_bound=np.array([True, False])),
            "on the box: robot.m_g = 995",
            "1/100 to 100 times",
        ),
        (
            dict(converged=False),
            "evaluation limit before converging (8 evaluations",
            "--max-evaluations",
        ),
    ],
)
def test_each_cause_fails_the_fit_and_says_what_to_try(changes, cause, advice):
    result = judged(**changes)
    assert result.failed and len(result.causes) == 1 and cause in result.causes[0], result
    assert advice in result.advice


def test_a_base_that_already_explains_the_log_needs_no_better_prediction():
    no_better = Prediction(2.0, 0.05, 0.05)
    assert judged(prediction=no_better).failed
    assert not judged(prediction=no_better, base_residual_rms_sigma=np.full(5, 1.2)).failed


def test_an_entry_on_its_box_counts_only_where_identifiable():
    on_box = dict(at_bound=np.array([False, True]), estimate=np.array([13.0, 10.0]))
    assert judged(**on_box).failed
    assert not judged(**on_box, identifiable=np.array([True, False])).failed


def test_every_cause_is_named_and_a_missing_prediction_is_a_note():
    result = judged(
        residual_rms_sigma=np.full(5, 3.0),
        at_bound=np.array([True, False]),
        converged=False,
        prediction=None,
    )
    assert result.failed and len(result.causes) == 3
    assert [part.split(":")[0] for part in result.advice.split("; ")] == [
        "residuals",
        "box",
        "solver",
    ]
    assert result.notes == (
        "no 2 s prediction: the log holds no 2 s segment whose torques it resolves; "
        "judged on the rest",
    )
    assert not judged(prediction=None).failed


def _identified(tmp_path, failed: bool):
    data = {
        "scenario": scenario_to_dict(paper_scenario()),
        "spread": {"robot.m_g": {"kind": "Positive", "stderr": 0.5}},
        "verdict": {
            "failed": failed,
            "causes": ["residual RMS above 1.5 noise levels: x 3.2"] if failed else [],
            "advice": "",
            "notes": [],
        },
    }
    path = tmp_path / ("failed.json" if failed else "passed.json")
    path.write_text(json.dumps(data))
    return path


def test_load_identified_refuses_a_failed_identification_unless_accepted(tmp_path):
    failed = _identified(tmp_path, failed=True)
    with pytest.raises(
        ValueError,
        match=r"failed.json is a failed identification \(residual RMS above 1.5 noise levels: "
        r"x 3.2\).*--accept-failed-identification",
    ):
        load_identified(failed)
    scenario, spread = load_identified(failed, accept_failed=True)
    assert float(scenario.robot.m_g) == 10.0 and spread["robot.m_g"]["stderr"] == 0.5
    _, spread = load_identified(_identified(tmp_path, failed=False))
    assert spread["robot.m_g"]["kind"] == "Positive"


def _log(truth, t_final=6.0, noise=LogNoise(), plant="paper"):
    trajectory = simulate(Gains.paper(), truth, plant=plant, dt=1e-3, t_final=t_final)
    return log_from_trajectory(trajectory, noise=noise, seed=0)


def _heavy():
    paper = figure_eight(paper_scenario())
    return paper._replace(robot=paper.robot.scaled_inertia(1.3))


def test_a_base_that_is_the_truth_needs_no_better_prediction():
    base = figure_eight(guess_scenario())
    fit = identify(_log(base), base)
    p = fit.prediction
    assert p.identified_m > 0.5 * p.base_m  # no better than the base: the waiver is needed
    assert np.all(fit.base_residual_rms_sigma <= 1.5) and np.all(fit.residual_rms_sigma <= 1.5)
    # no prediction cause: the waiver holds; 6 s pin the dynamics only to a few per cent,
    # which the precision check (relative standard errors within 2.5 %) may fail alone
    causes = verdict(fit).causes
    assert all(cause.startswith("the log does not pin the robot to 5 %") for cause in causes)


def test_a_log_too_short_for_a_prediction_is_judged_on_the_rest():
    log = _log(_heavy(), t_final=4.5)
    late = log.t >= 3.0  # 1.5 s after the transient: no 2 s segment
    short = RobotLog(*(None if x is None else x[late] for x in log))
    costs = []
    fit = identify(
        short, figure_eight(guess_scenario()), ("robot.m_g",), on_evaluation=costs.append
    )
    assert fit.prediction is None and fit.to_dict()["prediction"] is None
    result = verdict(fit)
    assert result.notes and "no 2 s prediction" in result.notes[0]
    assert result.failed  # a model without the slips cannot explain them
    assert len(costs) == fit.evaluations and costs[-1] < costs[0]
    assert fit.to_dict()["verdict"] == result._asdict()


@pytest.mark.slow
def test_a_log_with_five_times_the_noise_it_is_told_fails():
    log = _log(_heavy(), noise=LogNoise(pose_m=0.05))
    fit = identify(log, figure_eight(guess_scenario()), noise=LogNoise())  # told 1 cm
    result = verdict(fit)
    assert result.failed and result.causes[0].startswith(
        "residual RMS above 1.5 noise levels: x 4."
    )
    assert "--pose-noise" in result.advice
    read = identify(log, figure_eight(guess_scenario()))  # the levels read off the log
    assert abs(read.noise.pose_m / 0.05 - 1) < 0.15, read.noise
    assert not any(c.startswith("residual") for c in verdict(read).causes), verdict(read)


@pytest.mark.slow
def test_step_slips_that_the_sinusoids_cannot_hold_fail():
    paper = _heavy()
    zero = jnp.zeros(3)
    steps = np.zeros((17, 3))
    steps[5::2] = [1.5, -1.5, 0.5]  # a step every 0.5 s after 2 s
    truth = with_knots(
        paper._replace(slip=paper.slip._replace(amp=zero, bias=zero)), 17, 0.5, steps
    )
    fit = identify(_log(truth, t_final=8.0), figure_eight(guess_scenario()))
    result = verdict(fit)
    assert result.failed and result.causes[0].startswith("residual RMS above 1.5"), result
    assert "--knots" in result.advice


@pytest.mark.slow
def test_a_lagrangian_robot_identified_with_the_paper_plant_fails():
    fit = identify(_log(_heavy(), t_final=10.0, plant="lagrangian"), figure_eight(guess_scenario()))
    result = verdict(fit)
    # the residuals pass here (1.1 noise levels at most): m_G on its box tells (and the
    # loose standard errors of the dynamics it leaves)
    assert result.failed and "on the box: robot.m_g = 0.1" in result.causes, result
    assert not any(c.startswith("residual") for c in result.causes), result
    assert "--plant" in result.advice


def test_the_experiment_refuses_a_used_out(tmp_path, capsys):
    from experiments.identification import main

    (tmp_path / "notes.txt").write_text("kept")
    with pytest.raises(SystemExit) as exit_:
        main(["--seeds", "1", "--out", str(tmp_path)])
    assert exit_.value.code == 2 and "is not empty" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.slow
def test_the_experiment_reports_each_verdict(tmp_path, capsys):
    from experiments.identification import main

    (tmp_path / "identification.json").write_text("an earlier run's")
    (tmp_path / "notes.txt").write_text("kept")
    result = main(["--seeds", "1", "--out", str(tmp_path), "--overwrite"])  # 20 s: within 5 %
    assert [v["failed"] for v in result["verdicts"]] == [False]
    assert "verdict passed" in capsys.readouterr().out
    assert json.loads((tmp_path / "identification.json").read_text())["verdicts"][0]["causes"] == []
    assert (tmp_path / "notes.txt").read_text() == "kept"


def test_an_entry_a_hair_inside_its_box_is_on_it():
    """The solver's active set misses m_G = 0.100006 kg on a box from 0.1 kg (search
    coordinates: its log); within BOX_TOLERANCE of the box width counts as on it."""
    from wmrjax.identification.identify import _near_bound

    low, high = np.array([np.log(0.1), -np.inf, -np.inf]), np.array([np.log(100.0), np.inf, 5.0])
    theta = np.array([np.log(0.100006), 0.0, 5.0])
    assert _near_bound(theta, low, high).tolist() == [True, False, True]
    assert not _near_bound(np.array([np.log(0.2), 0.0, 4.0]), low, high).any()
