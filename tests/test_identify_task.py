"""The logged task: an identified scenario tunes for the target and start the log holds, with
the identified robot as the controller's model, and the exported gains name that model."""

import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import read_json

from tuning.after_run import after_run, controller_model
from tuning.config import TuneConfig
from tuning.identify import main as identify_main
from wmrjax import Gains, Robust, figure_eight, paper_scenario, simulate, stack_scenarios
from wmrjax.control.gains import gain_space
from wmrjax.identification.leaves import guess_scenario
from wmrjax.identification.spread import load_identified
from wmrjax.identification.task import (
    TARGET_TOLERANCE,
    TARGET_VELOCITY_TOLERANCE,
    fit_axis,
    fit_target,
    logged_task,
)
from wmrjax.io.csv_log import read_csv, write_csv
from wmrjax.io.export import load_exported
from wmrjax.io.robot_log import RobotLog
from wmrjax.io.scenario_file import scenario_to_dict
from wmrjax.io.simulated_log import log_from_trajectory
from wmrjax.model.scenario import target_at

START = (1.0, 2.0, 0.3)  # x m, y m, θ rad: the logged run's, not the paper's (0, 0, 0)


def _truth():
    """A figure eight around (4, 2.5), the robot 1.3× as heavy starting at `START`."""
    eight = figure_eight(paper_scenario(), center=(4.0, 2.5))
    return eight._replace(pose0=jnp.asarray(START), robot=eight.robot.scaled_inertia(1.3))


@pytest.fixture(scope="module")
def log():
    """6 s of the figure eight logged at 100 Hz from a clock at 1234.5 s, the robot at rest
    at `START` (the target as a controller logs it: exactly)."""
    t = 1234.5 + np.arange(0, 6, 0.01)
    return _synthetic(t, _positions(_truth().target, t - t[0]))


def _positions(target, t):
    return np.asarray(jax.vmap(lambda s: target_at(target, s)[0])(jnp.asarray(t)))


def _velocities(target, t):
    return np.asarray(jax.vmap(lambda s: target_at(target, s)[1])(jnp.asarray(t)))


def _synthetic(t, target) -> RobotLog:
    """A log of a robot at rest at `START` and these target points (N, 2) m."""
    n = len(t)
    pose = np.tile(START, (n, 1))
    return RobotLog.of(t, pose, np.zeros((n, 2)), np.zeros((n, 2)), target)


def test_a_logged_figure_eight_comes_back_as_the_scenarios_target_and_start(log):
    scenario, report = logged_task(guess_scenario(), log)
    t = log.t - log.t[0]
    assert np.abs(_positions(scenario.target, t) - log.target).max() < 1e-3
    truth = _truth().target
    for name in ("p0", "amp", "freq"):  # the figure eight itself, not only near it
        np.testing.assert_allclose(getattr(scenario.target, name), getattr(truth, name), 1e-6)
    np.testing.assert_array_equal(scenario.pose0, START)
    assert report.target == "log" and report.target_rms < 1e-6
    assert report.warnings == () and not report.moving_at_start


def test_the_target_fit_is_global_in_frequency():
    rng = np.random.default_rng(3)
    t = 50.0 + np.arange(0, 6, 0.02)  # a clock that does not start at 0
    s = t - t[0]
    x = 1 + 0.2 * s + 0.7 * np.sin(2.7 * s + 1.1) + 1e-3 * rng.standard_normal(s.size)
    fit = fit_axis(s, x)
    assert fit.freq == pytest.approx(2.7, abs=1e-3) and fit.amp == pytest.approx(0.7, abs=2e-3)
    assert fit.phase == pytest.approx(1.1, abs=5e-3) and fit.vel == pytest.approx(0.2, abs=2e-3)
    assert fit.rms == pytest.approx(1e-3, rel=0.15)  # the noise: nothing left to explain


def test_a_logged_target_velocity_is_fitted_with_the_positions(log, tmp_path):
    t = log.t - log.t[0]
    truth = _truth().target
    rng = np.random.default_rng(4)
    noisy = log.target + 0.005 * rng.standard_normal(log.target.shape)  # 5 mm
    with_velocity = log._replace(target=noisy, target_velocity=_velocities(truth, t))
    write_csv(with_velocity, tmp_path / "log.csv")
    read = read_csv(tmp_path / "log.csv")
    np.testing.assert_array_equal(read.target_velocity, with_velocity.target_velocity)
    scenario, report = logged_task(guess_scenario(), read)
    assert report.target_velocity_rms < 1e-3 and report.warnings == ()
    assert report.to_dict()["target_velocity_fit_rms_m_s"] == report.target_velocity_rms
    assert any("logged velocity is fitted too" in note for note in report.notes)
    alone = fit_target(read._replace(target_velocity=None))  # the positions alone
    assert alone.velocity_rms is None
    for name in ("freq", "amp"):  # 0.3 of a cycle along x: the velocity pins it
        error = np.abs(getattr(scenario.target, name) / getattr(truth, name) - 1)
        error_alone = np.abs(getattr(alone.target, name) / getattr(truth, name) - 1)
        assert np.all(error < 0.02) and np.all(error < error_alone / 2), (name, error, error_alone)


def test_a_target_velocity_that_is_not_the_positions_derivative_warns(log):
    doubled = 2.0 * _velocities(_truth().target, log.t - log.t[0])  # e.g. logged in m/2s
    _, report = logged_task(guess_scenario(), log._replace(target_velocity=doubled))
    assert report.target_velocity_rms > TARGET_VELOCITY_TOLERANCE
    said = f"the fit's velocity RMS is {report.target_velocity_rms:.3g} m/s"
    assert any(said in warning for warning in report.warnings), report.warnings


def test_a_target_velocity_needs_its_target_and_both_columns(log, tmp_path):
    with pytest.raises(ValueError, match="target_velocity needs log.target"):
        log._replace(target=None, target_velocity=np.zeros_like(log.target)).check()
    path = tmp_path / "log.csv"
    write_csv(log._replace(target_velocity=np.zeros_like(log.target)), path)
    header, *rows = path.read_text().splitlines()
    columns = header.split(",")
    for dropped, message in (
        ("target_vy", "target.s velocity needs both"),
        ("target_x", "a target"),
    ):
        keep = [i for i, name in enumerate(columns) if name != dropped]
        lines = [",".join(line.split(",")[i] for i in keep) for line in [header, *rows]]
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(ValueError, match=message):
            read_csv(path)
    keep = [i for i, name in enumerate(columns) if not name.startswith("target_") or "v" in name]
    lines = [",".join(line.split(",")[i] for i in keep) for line in [header, *rows]]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="need the target's target_x, target_y"):
        read_csv(path)


def test_a_line_is_a_line():
    t = np.arange(0, 4, 0.01)
    found = fit_target(_synthetic(t, np.stack([4 + 0.5 * t, -0.5 + 0.25 * t], axis=1)))
    np.testing.assert_allclose(found.target.vel, [0.5, 0.25], atol=1e-9)
    assert not np.any(found.target.amp) and not np.any(found.target.freq)  # no sinusoid
    np.testing.assert_allclose(_positions(found.target, t)[-1], [6.0 - 0.005, 0.4975], atol=1e-9)


def test_a_log_without_a_target_keeps_the_bases_task_and_says_so(log):
    base = guess_scenario()
    scenario, report = logged_task(base, log._replace(target=None))
    for got, want in zip(scenario.target, base.target, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(scenario.pose0, base.pose0)
    assert "the task is the base's: the log holds no target" in report.notes
    task = report.to_dict()
    assert task["target"] == "base" and task["target_fit_rms_m"] is None
    assert task["pose0_source"] == "base" and task["pose0"] == [0.0, 0.0, 0.0]


def test_a_target_of_another_form_warns_with_its_rms():
    t = np.arange(0, 8, 0.01)
    corner = np.stack([4 + np.abs((t % 4) - 2), t], axis=1)  # out and back along x: corners
    scenario, report = logged_task(guess_scenario(), _synthetic(t, corner))
    miss = _positions(scenario.target, t) - corner
    rms = float(np.sqrt(np.mean(miss**2)))  # over both axes, as the report's
    assert report.target_rms == pytest.approx(rms, rel=1e-9) and rms > TARGET_TOLERANCE
    (warning,) = report.warnings
    assert f"its fit's RMS is {rms:.3g} m" in warning
    assert "the scenario's target is the nearest of its form" in warning


def test_a_robot_moving_at_its_first_sample_is_named():
    t = np.arange(0, 4, 0.01)
    log = _synthetic(t, np.stack([4 + 0.5 * t, 0.25 * t], axis=1))
    speed = log.wheel_speed.copy()
    speed[0] = [10.0, 8.0]  # rad/s: 0.5 and 0.4 m/s at the rims
    _, report = logged_task(guess_scenario(), log._replace(wheel_speed=speed))
    assert report.moving_at_start
    assert report.warnings == (
        "the log's robot was moving at its first sample (wheel rim speeds 0.5, 0.4 m/s): "
        "the simulator starts it at rest at pose0",
    )


def test_the_estimate_follows_the_identified_robot_and_the_flag_keeps_the_bases(log):
    identified = guess_scenario()
    identified = identified._replace(robot=identified.robot.scaled_inertia(1.3))
    scenario, report = logged_task(identified, log)
    assert report.estimate == "identified"
    for got, want in zip(scenario.estimate, identified.robot, strict=True):
        np.testing.assert_array_equal(got, want)  # masses, inertias and geometry
    kept, report = logged_task(identified, log, keep_estimate=True)
    assert report.estimate == "base"
    assert float(kept.estimate.m_g) == pytest.approx(8.0)  # the base's, 0.8 × nominal


def _identified_json(path, log, keep_estimate=False):
    """The identified.json tuning.identify writes for `log` (without a fit: the base 1.3×)."""
    base = guess_scenario()
    base = base._replace(robot=base.robot.scaled_inertia(1.3))
    scenario, report = logged_task(base, log, keep_estimate)
    data = {"scenario": scenario_to_dict(scenario), "task": report.to_dict(), "log": "run.csv"}
    path.write_text(json.dumps(data))
    return path


@pytest.fixture(scope="module")
def identified(log, tmp_path_factory):
    """identified.json of the log, the estimate identified and kept (in id/ and kept/)."""
    root = tmp_path_factory.mktemp("task")
    for name, keep in (("id", False), ("kept", True)):
        (root / name).mkdir()
        _identified_json(root / name / "identified.json", log, keep)
    return root


@pytest.mark.slow
def test_the_command_line_writes_the_logged_task(tmp_path):
    trajectory = simulate(Gains.paper(), _truth(), dt=1e-3, t_final=5.0)
    log = log_from_trajectory(trajectory, seed=0)  # the target logged exactly
    write_csv(log, tmp_path / "run.csv")
    argv = [str(tmp_path / "run.csv"), "--no-plots", "--quiet", "--max-evaluations", "1"]
    assert identify_main([*argv, "--out", str(tmp_path / "id")]) == 4  # one step: failed
    assert identify_main([*argv, "--out", str(tmp_path / "kept"), "--keep-base-estimate"]) == 4
    found = read_json(tmp_path / "id" / "identified.json")
    task = found["task"]
    assert task["target"] == "log" and task["target_fit_rms_m"] < 1e-6
    assert task["pose0"] == log.pose[0].tolist() == found["scenario"]["pose0"]
    assert np.abs(np.array(task["pose0"]) - START).max() < 0.05  # 1 cm, 0.01 rad noise
    assert task["estimate"] == "identified"
    assert found["scenario"]["estimate"] == found["scenario"]["robot"]
    kept = read_json(tmp_path / "kept" / "identified.json")
    assert kept["task"]["estimate"] == "base"
    assert kept["scenario"]["estimate"]["m_g"] == pytest.approx(8.0)
    assert kept["scenario"]["target"] == found["scenario"]["target"]
    scenario = load_identified(tmp_path / "id" / "identified.json", accept_failed=True)[0]
    t = log.t - log.t[0]
    assert np.abs(_positions(scenario.target, t) - log.target).max() < 1e-3


def _exported(identified, scenario_file, tmp_path):
    """after_run's --export of Gains.paper() as tuned for scenario_file (None: the default)."""
    settings = dict(export="yaml,ros2", plots=False, out=str(tmp_path))
    if scenario_file is not None:
        settings |= dict(scenario=str(scenario_file), accept_failed_identification=True)
    config = TuneConfig.of(**settings).checked()
    scenario = paper_scenario() if scenario_file is None else None
    if scenario is None:
        scenario = load_identified(scenario_file, accept_failed=True)[0]
    heldout = stack_scenarios([scenario])
    objective = SimpleNamespace(space=gain_space())
    returned = {"gradient": Gains.paper()}
    steps = after_run(config, tmp_path, Robust(), objective, heldout, None, returned, {}, {})
    assert steps == [("--export yaml,ros2", None)]
    return config, heldout


def test_an_exported_file_names_the_model_it_was_tuned_with(identified, tmp_path):
    path = identified / "id" / "identified.json"
    config, heldout = _exported(identified, path, tmp_path)
    m_g = read_json(path)["scenario"]["estimate"]["m_g"]
    for name in ("gains.yaml", "gains_ros2.yaml"):
        text = (tmp_path / name).read_text()
        assert (
            "# tuned with the controller model (scenario.estimate): the robot identified "
            f"from run.csv ({path})"
        ) in text
        assert f"m_g {m_g:.6g} kg" in text
        assert Gains.from_dict(load_exported(tmp_path / name)).to_dict() == Gains.paper().to_dict()
    model = controller_model(config, heldout)
    assert model["estimate"]["m_g"] == m_g
    json.dumps(model)  # result.json's "controller_model"


def test_the_default_and_the_kept_model_are_named(identified, tmp_path):
    _exported(identified, None, tmp_path / "default")
    text = (tmp_path / "default" / "gains.yaml").read_text()
    assert "the default: drawn per scenario, each mass and inertia 0.5-1.2 x the" in text
    _exported(identified, identified / "kept" / "identified.json", tmp_path / "kept")
    text = (tmp_path / "kept" / "gains.yaml").read_text()
    assert "the base's, kept by tuning.identify --keep-base-estimate" in text
    assert "m_g 8 kg, i_g 4 kg·m²" in text  # the base's: 0.8 × nominal
