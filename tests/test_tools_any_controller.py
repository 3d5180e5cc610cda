"""The experiment tools that take --gains take --controller too, and read that controller's
parameters with its space: the PID law of docs/examples/pid_feedforward.py, a controller
of the user's own file, with its gains.json and without (its default_params())."""

import json
from pathlib import Path

import jax.numpy as jnp
import pytest

import wmrjax as w
from experiments import certify, paper_figures, unseen, worst_case
from wmrjax.registry import load_controller

PID = f"{Path(__file__).parent.parent / 'docs' / 'examples' / 'pid_feedforward.py'}:PIDFeedforward"
QUIET = ["--quiet", "--no-compile-cache"]


@pytest.fixture(scope="module")
def pid():
    """(the controller, its gains.json with kd = 20 instead of 5, written by its own space)."""
    controller = load_controller(PID)()
    params = controller.default_params()._replace(kd=jnp.asarray(20.0))
    return controller, params


@pytest.fixture
def gains_file(pid, tmp_path):
    controller, params = pid
    path = tmp_path / "gains.json"
    controller.space().save(params, path)
    return path


def test_certify_reads_a_custom_controllers_gains_or_takes_its_defaults(pid, gains_file, tmp_path):
    controller, params = pid
    args = ["--quick", "--controller", PID, *QUIET]
    tuned = certify.main([*args, "--gains", str(gains_file), "--out", str(tmp_path / "tuned")])
    default = certify.main([*args, "--out", str(tmp_path / "default")])
    assert tuned["gains"] == controller.space().to_dict(params)
    assert default["gains"] == controller.space().to_dict(controller.default_params())
    assert tuned["n"] == default["n"] == 8
    # the gains are those run: kd = 20 commands other torques than kd = 5
    peak = [r["worst"]["peak_torque_Nm"]["value"] for r in (tuned, default)]
    assert peak[0] != pytest.approx(peak[1], rel=1e-3)
    saved = json.loads((tmp_path / "tuned" / "certificate.json").read_text())
    assert saved["gains"] == tuned["gains"] and "PIDFeedforward" in saved["controller"]["object"]


def test_unseen_compares_a_custom_controllers_defaults_with_its_gains(gains_file, tmp_path):
    small = ["--n", "2", "--t-final", "2", "--dt", "5e-3", "--error-start", "1"]
    argv = ["--controller", PID, "--gains", str(gains_file), *small, "--out", str(tmp_path / "u")]
    result = unseen.main([*argv, *QUIET])
    assert "PIDFeedforward" in result["controller"]
    change = result["average"]["rms_torque"]
    assert change["before"] != pytest.approx(change["after"], rel=1e-3)  # kd 5 -> 20
    assert json.loads((tmp_path / "u" / "unseen.json").read_text())["average"]["rms_torque"] == (
        change
    )


def test_worst_case_quick_runs_a_custom_controllers_defaults_and_states_its_settings(
    pid, tmp_path, capsys
):
    controller, _ = pid
    small = ["--seeds", "1", "--budget", "8", "--methods", "random"]
    argv = ["--quick", *small, "--controller", PID, "--out", str(tmp_path), *QUIET]
    result = worst_case.main(argv)
    assert result["params"] == controller.space().to_dict(controller.default_params())
    quick = {"seeds": 1, "budget": 8, "restarts": 2, "t_final": 4.0, "dt": 5e-3, "settle": 3.0}
    quick["error_start"] = 1.0
    assert result["quick"] == quick  # the flags given win over --quick's defaults
    assert json.loads((tmp_path / "worst_case.json").read_text())["quick"] == quick
    captured = capsys.readouterr()
    assert "--quick, a smoke test and not a result: --seeds 1, --budget 8, --restarts 2, " in (
        captured.out
    )
    assert "--t-final 4 s, --dt 5 ms, --settle 3 s, --error-start 1 s" in captured.out
    assert "searches" not in captured.err  # --quiet: no progress display
    assert (tmp_path / "worst_case.png").stat().st_size > 10_000


def test_worst_case_help_states_what_quick_sets(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no line wrapped inside a flag's name
    with pytest.raises(SystemExit) as exit_info:
        worst_case.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    sets = "--seeds 2, --budget 64, --restarts 2, --t-final 4 s, --dt 5 ms, --settle 3 s, "
    assert sets + "--error-start 1 s" in text


@pytest.mark.parametrize("tool", [certify, worst_case, paper_figures])
def test_a_gains_file_of_another_controller_is_a_usage_error_naming_the_flag(
    tool, tmp_path, capsys
):
    path = tmp_path / "robust.json"
    w.Gains.paper().save(path)
    with pytest.raises(SystemExit) as exit_info:
        tool.main(["--controller", PID, "--gains", str(path), "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert f"--gains {path}: parameters need exactly the keys ['kp', 'ki', 'kd']" in err
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_certify_refuses_a_setting_the_custom_controller_has_no_field_for(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        certify.main(["--controller", PID, "--adaptation", "bounded", "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 2
    message = "--adaptation bounded: the controller PIDFeedforward has no field 'adaptation'"
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_unseen_refuses_a_missing_before_file_naming_the_flag(gains_file, tmp_path, capsys):
    argv = ["--controller", PID, "--gains", str(gains_file), "--before", str(tmp_path / "none")]
    with pytest.raises(SystemExit) as exit_info:
        unseen.main([*argv, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 2
    assert f"--before {tmp_path / 'none'}: No such file or directory" in capsys.readouterr().err


def test_paper_figures_put_a_custom_controller_in_place_of_the_tuned_law(pid):
    controller, params = pid
    chosen = paper_figures.runs(controller=controller, params=params)
    assert [run["label"] for run in chosen] == [
        "robust, smooth layers",
        "robust, paper layers",
        "FL",
        "FL, guard only",
        "PIDFeedforward",
    ]
    assert chosen[-1]["controller"] is controller and chosen[-1]["gains"] is params
    assert chosen[-1]["limits"] == w.DivergenceLimits()


@pytest.mark.slow
def test_paper_figures_draw_a_custom_controller_beside_the_papers_two(gains_file, tmp_path):
    argv = ["--controller", PID, "--gains", str(gains_file), "--t-final", "2.5", "--dt", "1e-3"]
    report = paper_figures.main([*argv, "--out", str(tmp_path / "out"), *QUIET])
    runs = report["runs"]
    assert list(runs) == [
        "robust, smooth layers",
        "robust, paper layers",
        "FL",
        "FL, guard only",
        "PIDFeedforward",
    ]
    pid_run = runs["PIDFeedforward"]
    assert not pid_run["diverged"] and pid_run["final_y_hat_Nm"] is None  # no Γ̂, Ŷ of its own
    assert pid_run["peak_torque_Nm"] != runs["robust, smooth layers"]["peak_torque_Nm"]
    for name in paper_figures.FIGURES:
        assert (tmp_path / "out" / f"{name}.png").stat().st_size > 10_000
