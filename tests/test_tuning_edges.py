"""The tuner's edges (issue 33): settings checked before the first rollout, an --out that
never mixes two runs, what config.json records, and the exit statuses."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

import wmrjax as w
from tuning import optimize
from tuning.cli import EXIT_HELP, OutputDirError, output_dir
from tuning.config import OBJECT, TuneConfig, from_dict
from tuning.preflight import box_warnings, preflight, recorded
from tuning.report import format_scenarios
from tuning.run import RUN_FILES

PID = (
    str(Path(__file__).parents[1] / "docs" / "examples" / "pid_feedforward.py") + ":PIDFeedforward"
)
TINY = ["--batch-size", "2", "--pool-size", "2", "--heldout-size", "1", "--t-final", "1.0"]
TINY += ["--error-start", "0.5", "--eval-every", "1", "--no-compile-cache", "--iterations", "2"]


@dataclasses.dataclass(frozen=True)
class MatrixGain(w.Controller):
    """A controller whose parameter is a (2, 2) matrix, which no ROS 2 parameter holds."""

    def space(self) -> w.ParamSpace:
        return w.ParamSpace({"kp": jnp.eye(2)}, {"kp": w.Real(-10.0, 10.0)})

    def __call__(self, target, pose, wheel_speed, state, params, model):
        zero = jnp.zeros(2, pose.dtype)
        return w.ControlOutput(params["kp"] @ zero, state, zero, zero)


def _usage_error(capsys, argv, controller=None) -> str:
    with pytest.raises(SystemExit) as exit_:
        optimize.main(argv, controller=controller)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def test_a_bad_ros_node_is_refused_before_anything_runs_or_is_written(tmp_path, capsys):
    out = tmp_path / "run"
    err = _usage_error(
        capsys, [*TINY, "--export", "ros2", "--ros-node", "my-node", "--out", str(out)]
    )
    assert "'my-node' is not a ROS 2 node name" in err
    assert not out.exists()


def test_parameters_no_ros2_file_can_hold_are_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    err = _usage_error(capsys, [*TINY, "--export", "ros2", "--out", str(out)], MatrixGain())
    assert "--export ros2: kp: a ROS 2 parameter is a number or a non-empty flat list" in err
    assert not out.exists()


def test_a_setting_the_controller_has_no_field_for_is_a_usage_error(tmp_path, capsys):
    for flag, value in (("--adaptation", "conditional"), ("--kinematic-law", "point")):
        argv = [*TINY, "--controller", PID, "--torque-limit", "20", flag, value]
        err = _usage_error(capsys, [*argv, "--out", str(tmp_path / "run")])
        assert f"{flag} {value}: the controller PIDFeedforward has no field" in err
        assert not (tmp_path / "run").exists()


def test_a_setting_that_contradicts_the_controller_given_is_refused():
    config = TuneConfig(kinematic_law="paper")
    with pytest.raises(ValueError, match="the controller given has kinematic_law='point'"):
        preflight(config, w.Robust(kinematic_law="point"), w.Gains.paper())


def test_a_default_parameter_outside_its_box_is_named_with_both_values():
    controller = optimize._controller(optimize.build_parser(), TuneConfig(controller=PID))
    params = controller.default_params()._replace(kd=jnp.asarray(500.0))
    (line,) = box_warnings(controller.space(), params)
    assert line.startswith("the initial kd = 500 lies outside its box [0.1, 100]")
    assert "starts from 100" in line
    assert box_warnings(controller.space(), controller.default_params()) == []


def test_a_non_empty_out_is_refused_and_overwrite_removes_only_a_runs_files(tmp_path, capsys):
    (tmp_path / "gains_ros2.yaml").write_text("old: run\n")
    (tmp_path / "notes.txt").write_text("mine\n")
    err = _usage_error(capsys, [*TINY, "--out", str(tmp_path)])
    assert "is not empty (it holds gains_ros2.yaml, notes.txt)" in err and "--overwrite" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gains_ros2.yaml", "notes.txt"]
    output_dir(tmp_path, "tune", RUN_FILES, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    assert output_dir(tmp_path, "tune", RUN_FILES, resume=True) == tmp_path  # --resume continues
    with pytest.raises(OutputDirError, match="is not empty"):
        output_dir(tmp_path, "tune", RUN_FILES)


def test_tune_does_not_run_silently_in_float32(tmp_path):
    from tuning.run import tune

    config = TuneConfig.of(out=str(tmp_path / "run"))
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match='jax.config.update\\("jax_enable_x64", True\\)'):
            tune(config, w.Robust())
    finally:
        jax.config.update("jax_enable_x64", True)
    with pytest.raises(ValueError, match="config.float32 is True but jax_enable_x64 is on"):
        tune(config.replace(float32=True), w.Robust())
    assert not (tmp_path / "run").exists()


def test_config_json_records_the_objects_that_ran():
    config = TuneConfig().checked()
    fl = recorded(
        config,
        w.FeedbackLinearization(kinematic_law="point"),
        w.LagrangianPlant(),
        w.SmoothSaturation(),
    )
    assert (fl.controller, fl.plant, fl.saturation) == ("fl", "lagrangian", "smooth")
    assert (fl.adaptation, fl.kinematic_law) == (None, "point")  # FL has no adaptation
    pid = recorded(config.replace(controller=PID), _pid(), w.PaperPlant(), None)
    assert pid.controller == PID and pid.adaptation is None and pid.kinematic_law is None
    printed = recorded(config, w.Robust(layers="paper"), w.PaperPlant(), w.HardSaturation())
    assert printed.controller == OBJECT + repr(w.Robust(layers="paper"))
    _, problems = from_dict(printed.to_dict(), saved=True)
    assert problems == [
        f"controller was {w.Robust(layers='paper')!r}, an object given to tuning.run.tune that "
        "has no name to rebuild it from: continue the run from a script, with "
        "tune(config, controller, plant=..., saturation=..., resume=True)"
    ]


def _pid():
    return optimize._controller(optimize.build_parser(), TuneConfig(controller=PID))


def test_the_star_after_a_scenario_name_is_explained():
    row = {m: {"before": 1.0, "after": 1.0} for m in ("transient_error",)}
    report = {"per_scenario": {"slip_x1.8*": {**row, "diverged": {"after": False}}}}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr("tuning.report.METRICS", ("transient_error",))
        text = format_scenarios(report)
    assert (
        text.splitlines()[-1] == "  * a named scenario outside the ranges of wmrjax.SampleRanges()"
    )


def test_the_exit_statuses_are_one_table():
    assert optimize.exit_status({"worse_than_start": False, "after_run_failures": []}) == 0
    assert optimize.exit_status({"worse_than_start": True, "after_run_failures": []}) == 3
    assert optimize.exit_status({"worse_than_start": True, "after_run_failures": ["x"]}) == 5
    assert EXIT_HELP in optimize.build_parser().format_help()
    for status in range(6):
        assert f"  {status}  " in EXIT_HELP


@pytest.mark.slow
def test_a_failed_step_after_the_run_loses_nothing_and_exits_5(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "gains_ros2.yaml").write_text("old: run\n")  # an earlier --export run's file
    (out / "notes.txt").write_text("mine\n")

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("tuning.after_run.plot_losses", broken)
    result = optimize.main(
        [*TINY, "--controller", PID, "--quiet", "--overwrite", "--out", str(out)]
    )
    printed = capsys.readouterr().out
    assert optimize.exit_status(result) == 5
    assert result["after_run_failures"] == [
        "the plots failed: OSError(28, 'No space left on device')"
    ]
    assert "WARNING: the plots failed" in printed.splitlines()[-2]
    saved = json.loads((out / "result.json").read_text())
    assert saved["after_run_failures"] == result["after_run_failures"]
    assert {"config.json", "history.csv", "gains.json", "notes.txt"} <= {
        p.name for p in out.iterdir()
    }
    assert not (out / "gains_ros2.yaml").exists()  # never a mix of two runs
    assert "[gradient] it" not in printed  # --quiet
    assert "baseline: feedback linearization" not in printed  # FL: beside the robust law only
    assert saved["fl_initial_gains"] is None
    config = json.loads((out / "config.json").read_text())
    assert config["adaptation"] is None and config["kinematic_law"] is None


def test_a_failed_identification_is_refused_unless_accepted(tmp_path, capsys):
    from wmrjax.io.scenario_file import scenario_to_dict

    failed = {
        "scenario": scenario_to_dict(w.paper_scenario()),
        "verdict": {"failed": True, "causes": ["on the box: robot.m_g = 0.1"]},
    }
    path = tmp_path / "identified.json"
    path.write_text(json.dumps(failed))
    out = tmp_path / "run"
    err = _usage_error(capsys, [*TINY, "--scenario", str(path), "--out", str(out)])
    assert "is a failed identification (on the box: robot.m_g = 0.1)" in err
    assert "--accept-failed-identification" in err and not out.exists()
    accepted = TuneConfig.of(scenario=str(path), accept_failed_identification=True)
    preflight(accepted, w.Robust(), w.Gains.paper())  # taken as the user says
    with pytest.raises(ValueError, match="--accept-failed-identification needs --scenario"):
        TuneConfig.of(accept_failed_identification=True).checked()


def test_a_tool_refuses_a_controller_it_cannot_roll_out_before_writing(tmp_path, capsys):
    @dataclasses.dataclass(frozen=True)
    class TupleOut(w.FeedbackLinearization):
        def __call__(self, *args):
            return tuple(super().__call__(*args))

    @dataclasses.dataclass(frozen=True)
    class Unhashable(w.FeedbackLinearization):
        weights: list = dataclasses.field(default_factory=lambda: [1.0, 2.0])

    out = tmp_path / "run"
    err = _usage_error(capsys, [*TINY, "--out", str(out)], TupleOut())
    assert "returned a tuple, not a wmrjax.ControlOutput" in err
    err = _usage_error(capsys, [*TINY, "--out", str(out)], Unhashable())
    assert "is a frozen dataclass, but unhashable: its field weights is a list" in err
    assert not out.exists()


def test_an_accepted_failed_identification_is_said_in_a_warning(tmp_path):
    from tuning.preflight import accepted_failure

    path = tmp_path / "identified.json"
    path.write_text(json.dumps({"verdict": {"failed": True, "causes": ["x 5.07"]}}))
    config = TuneConfig.of(scenario=str(path), accept_failed_identification=True)
    assert accepted_failure(config) == [
        f"--scenario {path} is a failed identification (x 5.07): tuned for all the same, as "
        "--accept-failed-identification asks"
    ]
    path.write_text(json.dumps({"verdict": {"failed": False, "causes": []}}))
    assert accepted_failure(config) == []
