"""A real robot's loop from the command line: a bag in, identification, tuning for what was
found, gains out in the robot's format, and the co-tuning experiment end to end."""

import json

import pytest
from helpers import exit_status, logged_scenario, paper_gains_file, read_json, write_files

from tuning.config import TuneConfig
from tuning.identify import main as identify_main
from wmrjax import Gains, figure_eight, paper_scenario, simulate
from wmrjax.identification.leaves import guess_scenario
from wmrjax.identification.spread import load_identified
from wmrjax.identification.verdict import Verdict
from wmrjax.io.csv_log import write_csv
from wmrjax.io.export import load_exported
from wmrjax.io.ros_bag import write_bag
from wmrjax.io.scenario_file import save_scenario
from wmrjax.io.simulated_log import log_from_trajectory


@pytest.fixture(scope="module")
def csv_log(tmp_path_factory):
    """A 4 s log of the project's own kind (a robot 1.3× as heavy, the paper's slips)."""
    path = tmp_path_factory.mktemp("log") / "run.csv"
    trajectory = simulate(Gains.paper(), logged_scenario(), dt=1e-3, t_final=4.0)
    write_csv(log_from_trajectory(trajectory), path)
    return path


def test_identify_usage_errors_exit_2(tmp_path, capsys):
    out = tmp_path / "id"
    assert identify_main([str(tmp_path / "missing.csv"), "--out", str(out)]) == 2
    assert "missing.csv" in capsys.readouterr().err
    (tmp_path / "notes.txt").write_text("not a log")
    assert identify_main([str(tmp_path / "notes.txt"), "--out", str(out)]) == 2
    assert "not a ROS 1 .bag or a ROS 2 bag" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "options, message",
    [
        (["--window", "0.001"], "need at least 2 samples per window"),
        (["--max-evaluations", "0"], "max_evaluations must be >= 1"),
        (["--pose-noise", "-0.01"], "noise.pose_m must be a finite number >= 0"),
        (["--params", "robot.m_g,target.p0"], "no default box for 'target.p0'"),
    ],
)
def test_identify_checks_every_setting_before_the_fit(tmp_path, capsys, csv_log, options, message):
    out = tmp_path / "id"
    assert identify_main([str(csv_log), "--out", str(out), *options]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # nothing written


def test_identify_names_a_log_in_milliseconds(tmp_path, capsys, csv_log):
    lines = csv_log.read_text().splitlines()
    in_ms = [lines[0]] + [
        f"{1000 * float(line.split(',')[0])!r},{line.split(',', 1)[1]}" for line in lines[1:]
    ]
    (tmp_path / "ms.csv").write_text("\n".join(in_ms) + "\n")
    assert identify_main([str(tmp_path / "ms.csv"), "--out", str(tmp_path / "id")]) == 2
    assert "log.t looks like milliseconds (its median step is 10): t must be in seconds" in (
        capsys.readouterr().err
    )


def test_identify_refuses_a_non_empty_out_and_overwrite_removes_only_its_files(
    tmp_path, capsys, csv_log
):
    names = ("identified.json", "identification.png", "notes.txt")
    out = write_files(tmp_path / "id", dict.fromkeys(names, "an earlier run's"))
    assert identify_main([str(csv_log), "--out", str(out)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert all(
        (out / n).read_text() == "an earlier run's" for n in ("identified.json", "notes.txt")
    )
    argv = [str(csv_log), "--out", str(out), "--overwrite", "--no-plots", "--quiet"]
    status = identify_main([*argv, "--max-evaluations", "1"])  # stopped short: a failed fit
    err = capsys.readouterr().err
    assert status == 4, err
    assert (out / "notes.txt").read_text() == "an earlier run's"  # not the command's: kept
    assert not (out / "identification.png").exists()  # the earlier run's plot: removed
    found = read_json(out / "identified.json")
    assert found["verdict"]["failed"]
    assert (
        "the solver stopped at its evaluation limit before converging"
        in found["verdict"]["causes"][-1]
    )
    assert "WARNING: failed identification: the solver stopped at its evaluation limit" in err
    assert "more --max-evaluations" in err and "--accept-failed-identification" in err
    with pytest.raises(ValueError, match="is a failed identification"):
        load_identified(out / "identified.json")
    assert float(load_identified(out / "identified.json", accept_failed=True)[0].robot.m_g) > 0


def test_identify_shows_its_progress_unless_quiet(tmp_path, capsys, csv_log):
    argv = [str(csv_log), "--no-plots", "--max-evaluations", "2"]
    assert identify_main([*argv, "--out", str(tmp_path / "shown")]) == 4
    err = capsys.readouterr().err
    count = read_json(tmp_path / "shown" / "identified.json")["evaluations"]  # every stage's
    assert "solver evaluations (at most 2 per local solve): " in err and "cost " in err
    assert f"{count}eval" in err
    assert identify_main([*argv, "--out", str(tmp_path / "quiet"), "--quiet"]) == 4
    assert "solver evaluations" not in capsys.readouterr().err


def test_identify_help_has_the_exit_statuses(capsys):
    exit_status(identify_main, ["--help"])
    assert "4  tuning.identify: a failed identification" in capsys.readouterr().out


def test_a_plot_that_fails_after_the_result_exits_5(tmp_path, capsys, csv_log, monkeypatch):
    import tuning.identify

    def broken(path, fit):
        raise RuntimeError("no display")

    monkeypatch.setattr(tuning.identify, "plot_replay", broken)
    # a passing verdict (a 4 s log does not pin the robot to the verdict's 2.5 %): the
    # plot's failure is what is tested
    passing = Verdict(False, (), "", ())
    monkeypatch.setattr(tuning.identify, "verdict", lambda fit: passing)
    out = tmp_path / "id"
    assert identify_main([str(csv_log), "--out", str(out), "--quiet"]) == 5
    assert "WARNING: identification.png failed (RuntimeError: no display)" in (
        capsys.readouterr().err
    )
    assert "robot" in read_json(out / "identified.json")  # the result is written


@pytest.mark.parametrize(
    "options, message",
    [
        (["--knots", "1"], "at least 2 knots"),
        (["--knot-step", "0.5"], "--knot-step needs --knots"),
        (["--knots", "5", "--params", "robot.m_g"], "--params needs slip.knots"),
    ],
)
def test_identify_refuses_inconsistent_options(tmp_path, capsys, options, message):
    assert exit_status(identify_main, ["log.csv", *options]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "settings, message",
    [
        (dict(robust="adversarial", scenario="identified.json"), "not with --scenario"),
        (dict(export="json,xml"), r"--export takes .* got \['xml'\]"),
        (dict(scenario_spread=-1.0), "--scenario-spread must be finite and >= 0"),
    ],
)
def test_tuner_checks_the_robot_loop_settings(settings, message):
    with pytest.raises(ValueError, match=message):
        TuneConfig.of(out="x", **settings).checked()


@pytest.mark.slow
def test_a_bag_is_identified_from_the_command_line(tmp_path):
    log = log_from_trajectory(
        simulate(Gains.paper(), logged_scenario(), dt=1e-3, t_final=20.0), seed=0
    )  # 20 s: the dynamics' standard errors within the verdict's 2.5 %
    write_bag(log, tmp_path / "run", version=2, storage="mcap")
    save_scenario(figure_eight(guess_scenario()), tmp_path / "base.json")
    out = tmp_path / "id"
    argv = [str(tmp_path / "run"), "--base", str(tmp_path / "base.json"), "--out", str(out)]
    assert identify_main(argv) == 0  # a passing fit
    found = read_json(out / "identified.json")
    assert found["verdict"] == {"failed": False, "causes": [], "advice": "", "notes": []}
    assert found["robot_stderr"]["m_g"] > 0 and found["robot_stderr"]["i_d"] is None
    assert abs(found["robot"]["m_g"] - 13.0) <= 4 * found["robot_stderr"]["m_g"]
    assert found["prediction"]["identified_m"] < found["prediction"]["base_m"] / 5
    assert (out / "identification.png").stat().st_size > 0


@pytest.mark.slow
def test_the_tuner_tunes_for_an_identified_scenario_and_exports(tmp_path):
    from tuning.preflight import controller_of
    from tuning.run import tune

    identified = {
        "scenario": json.loads(json.dumps(_scenario_dict())),
        "spread": {"robot.m_g": {"kind": "Positive", "stderr": 0.5}},
    }
    (tmp_path / "identified.json").write_text(json.dumps(identified))
    config = TuneConfig.of(
        scenario=str(tmp_path / "identified.json"),
        iterations=2,
        batch_size=1,
        pool_size=2,
        heldout_size=1,
        t_final=2.0,
        error_start=1.0,
        plots=False,
        export="yaml,ros2",
        ros_node="/robot/tracker",
        out=str(tmp_path / "tune"),
    )
    result = tune(config, controller_of(config.checked()))
    assert result["heldout_scenarios"] == ["identified", "drawn_0"]
    gains = Gains.load(tmp_path / "tune" / "gains.json")
    ros2 = (tmp_path / "tune" / "gains_ros2.yaml").read_text()
    lines = [line for line in ros2.splitlines() if not line.startswith("#")]  # after the header
    assert lines[:2] == ["/robot/tracker:", "  ros__parameters:"]
    assert "# tuned with the controller model (scenario.estimate): the scenario file's" in ros2
    assert read_json(tmp_path / "tune" / "result.json")["controller_model"]["estimate"] == (
        _scenario_dict()["estimate"] | {"torque_limit": float("inf")}
    )
    for name in ("gains_ros2.yaml", "gains.yaml"):
        assert Gains.from_dict(load_exported(tmp_path / "tune" / name)).to_dict() == gains.to_dict()


def _scenario_dict():
    from wmrjax.io.scenario_file import scenario_to_dict

    return scenario_to_dict(paper_scenario())


@pytest.mark.slow
def test_cotuning_runs_end_to_end(tmp_path):
    from experiments.cotune import main

    default = paper_gains_file(tmp_path / "default.json")
    argv = ["--deployments", "2", "--iterations", "1", "--t-final", "4", "--dt", "1e-3"]
    argv += ["--default-gains", str(default), "--out", str(tmp_path / "co")]
    result = main(argv)
    assert [row["deployment"] for row in result["deployments"]] == [1, 2]
    assert set(result["references"]) == {"Gains.paper()", "default tuner", "oracle"}
    assert "identified_robot" in result["deployments"][0]
    # 4 s logs do not pin the robot: the verdict fails them, and the gains are kept
    assert result["deployments"][0]["identification_causes"]
    assert result["deployments"][1]["gains"] == result["deployments"][0]["gains"]
    assert (tmp_path / "co" / "gains_ros2.yaml").exists()
    assert (tmp_path / "co" / "cotune.png").stat().st_size > 0
