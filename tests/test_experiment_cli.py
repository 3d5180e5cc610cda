"""What every experiment script's command line shares: the exit statuses in --help, a
non-empty --out refused unless --overwrite (which removes only the script's own files),
progress that --quiet turns off, and exit 5 when a plot fails after the results."""

import pytest
from helpers import exit_status, paper_gains_file, read_json, write_files

from experiments import (
    certify,
    cotune,
    paper_figures,
    paper_scenario,
    pareto,
    plant_cost,
    plant_fidelity,
    sweep,
    torque_limits,
    unlike_logs,
    unseen,
    worst_case,
)
from tuning.cli import AFTER_RUN_FAILED, EXIT_HELP, output_dir

WRITING = {  # a script that writes to --out: the arguments of a small run, and a file it writes
    certify: (["--quick"], "certificate.json"),
    unseen: (["--gains", "GAINS"], "unseen.json"),
    worst_case: (["--quick"], "worst_case.json"),
    paper_figures: ([], "metrics.json"),
    sweep: (["--quick"], "sweep.json"),
    pareto: (["--quick"], "pareto.json"),
    plant_fidelity: (["--quick"], "fidelity.json"),
    torque_limits: (["--quick"], "torque_limits.json"),
    cotune: ([], "cotune.json"),
}


@pytest.mark.parametrize(
    "tool", [*WRITING, paper_scenario, plant_cost, unlike_logs], ids=lambda m: m.__name__
)
def test_help_ends_with_the_exit_statuses(tool, capsys):
    assert exit_status(tool.main, ["--help"]) == 0
    assert capsys.readouterr().out.rstrip().endswith(EXIT_HELP)


@pytest.mark.parametrize("tool", list(WRITING), ids=lambda m: m.__name__)
def test_a_non_empty_out_is_refused_before_anything_runs(tool, tmp_path, capsys):
    gains = paper_gains_file(tmp_path / "gains.json")
    args, written = WRITING[tool]
    out = write_files(tmp_path / "out", {"notes.txt": "mine\n", written: "{}\n"})  # another run's
    argv = [str(gains) if a == "GAINS" else a for a in args]
    assert exit_status(tool.main, [*argv, "--out", str(out), "--no-compile-cache"]) == 2
    assert f"--out {out} is not empty" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == sorted(["notes.txt", written])
    assert (out / written).read_text() == "{}\n"


def test_overwrite_replaces_only_the_scripts_files_and_quiet_hides_the_progress(tmp_path, capsys):
    out = write_files(tmp_path / "out", {"notes.txt": "mine\n", "certificate.json": "{}\n"})
    argv = ["--quick", "--out", str(out), "--overwrite", "--no-compile-cache"]
    certify.main(argv)
    assert "rollouts: 100%" in capsys.readouterr().err  # 8 of 8 rollouts done
    assert read_json(out / "certificate.json")["n"] == 8
    assert (out / "notes.txt").read_text() == "mine\n"
    certify.main([*argv, "--quiet"])
    assert "rollouts" not in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["certificate.json", "notes.txt"]


def test_the_patterns_of_cotune_and_pareto_reach_their_tuning_runs_and_nothing_else(tmp_path):
    mine = ["notes.txt", "deployment_1/notes.txt", "other/gains.json"]
    theirs = ["gains_ros2.yaml", "deployment_1/identified.json", "deployment_1/tune/gains.json"]
    theirs += ["default_tuner/result.json", "oracle/history.csv", "real_robot.json"]
    write_files(tmp_path, {name: "x\n" for name in (*mine, *theirs, "weight_2/result.json")})
    output_dir(tmp_path, "cotune", cotune.WRITES, overwrite=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == sorted([*mine, "weight_2/result.json"])
    output_dir(tmp_path, "pareto", pareto.WRITES, overwrite=True)
    assert not (tmp_path / "weight_2" / "result.json").exists()
    assert all((tmp_path / name).exists() for name in mine)


def test_a_failed_plot_after_the_results_is_a_warning_and_exit_5(tmp_path, monkeypatch, capsys):
    def broken(*args):
        raise RuntimeError("no display")

    monkeypatch.setattr(sweep, "plot_grid", broken)
    argv = ["--quick", "--grids", "slip", "--out", str(tmp_path), "--quiet", "--no-compile-cache"]
    assert exit_status(sweep.main, argv) == AFTER_RUN_FAILED
    assert set(read_json(tmp_path / "sweep.json")["grids"]) == {"slip"}
    warning = "WARNING: the heatmaps failed after the results were written: RuntimeError: "
    warning += "no display"
    assert warning in capsys.readouterr().err
