"""Smoke tests of `python -m tuning.optimize` at tiny sizes."""

import csv
import functools
import json
import re
import subprocess
import sys

import jax
import numpy as np
import pytest
from helpers import run_optimize

import tuning.margins
import wmrjax as w
from experiments import pareto
from tuning import harness, optimize
from tuning.evaluation import METRICS, named_scenarios
from tuning.gradient import loss_and_grad
from tuning.objective import Batch, Floors, Objective, Weights, batch_costs
from wmrjax import CostConfig, Gains, RobotParams, sample_scenarios
from wmrjax.search.margin import FAMILIES, margin

TINY = [
    "--batch-size",
    "2",
    "--pool-size",
    "4",
    "--heldout-size",
    "1",
    "--family-size",  # the families' report: its own test below sets its size
    "0",
    "--t-final",
    "2.5",
    "--error-start",
    "1.0",
    "--eval-every",
    "2",
    "--no-plots",
    "--no-compile-cache",
]


def _history(out):
    with open(out / "history.csv") as f:
        return list(csv.DictReader(f))


def test_help_exits_zero():
    proc = subprocess.run(
        [sys.executable, "-m", "tuning.optimize", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0
    for option in ("--method", "--weight-tracking", "--grad-mode", "--resume", "--out", "--config"):
        assert option in proc.stdout
    for output in ("config.json", "result.json", "history.csv", "gains.json", "metric_changes"):
        assert output in proc.stdout  # the files a run writes are listed


@pytest.mark.slow
def test_tiny_gradient_run_lowers_loss_and_writes_everything(tmp_path, monkeypatch):
    out = tmp_path / "run"
    with_plots = [arg for arg in TINY if arg != "--no-plots"]
    # --margin's searches at a smoke test's size: one family, at most 2 searches of 8 draws
    # and 2 ascent steps of 1 restart (16 rollouts)
    monkeypatch.setattr(tuning.margins, "FAMILIES", {"patches": FAMILIES["patches"]})
    cheap = functools.partial(margin, budget=16, restarts=1, resolution=4.0)
    monkeypatch.setattr(tuning.margins, "margin", cheap)
    argv = [*with_plots, "--iterations", "4", "--fixed-batch", "--margin", "--family-size", "2"]
    argv += ["--out", str(out)]
    result = optimize.main(argv)
    for name in (
        "config.json",
        "history.csv",
        "result.json",
        "gains.json",
        "loss_curves.png",
        "paper_tracking_gradient.png",
        "metric_changes_gradient.png",
    ):
        assert (out / name).stat().st_size > 0, name
    saved = json.loads((out / "result.json").read_text())
    run = saved["methods"]["gradient"]
    assert saved["x64"] is True and saved["seed"] == 0
    assert run["train_loss_after"] < run["train_loss_before"]
    names = [*named_scenarios(), "sampled_0"]
    assert saved["heldout_scenarios"] == names
    for report in (run["report"], run["report_dt4"]):  # every metric, before and after
        assert set(report["average"]) == set(METRICS)
        assert list(report["per_scenario"]) == names
        for row in report["per_scenario"].values():
            assert set(row) == {*METRICS, "diverged"}
            assert all(
                np.isfinite(row[m]["before"]) and np.isfinite(row[m]["after"]) for m in METRICS
            )
        for m, v in report["average"].items():
            mean = np.mean([row[m]["after"] for row in report["per_scenario"].values()])
            assert v["after"] == pytest.approx(mean) and v["change"] == pytest.approx(
                v["after"] / v["before"] - 1
            )
    assert set(run["dt_check"]["relative_change"]) == set(METRICS)
    assert saved["objective"]["weights"] == Weights(**saved["objective"]["weights"])._asdict()
    assert run["rollouts"] == 8
    assert Gains.load(out / "gains.json").to_dict() == run["final_gains"]
    rows = _history(out)
    assert len(rows) == 5 and float(rows[-1]["loss"]) < float(rows[1]["loss"])
    assert result["methods"]["gradient"]["dt_check"]["dt"] == pytest.approx(2.5e-4)
    # experiments.pareto reads its points from this result
    point, references = pareto.front_point(saved), pareto.reference_points(saved)
    average = run["report_dt4"]["average"]
    assert point["rms_torque"] == average["rms_torque"]["after"]
    assert references["Gains.paper()"]["whole_error"] == average["whole_error"]["before"]
    pareto.plot(out / "pareto.png", [{"weight": 3.5, **point}], references, 3.5)
    assert (out / "pareto.png").stat().st_size > 10_000
    for family, report in run["families"].items():  # the families it did not train on
        assert list(report["per_scenario"]) == [f"{family}_0", f"{family}_1"]
        assert set(report["average"]) == set(METRICS) and set(report["worst"]) > set(METRICS)
    assert set(run["families"]) == {"knots", "patches"}
    for found in (saved["margin_initial_gains"]["patches"], run["margin"]["patches"]):
        assert [p["rho"] for p in found["probes"]][:1] == [8.0] and len(found["probes"]) <= 2
        assert all(p["rollouts"] <= 16 for p in found["probes"])
        assert set(found["probes"][0]["theta"]) == {"slip.bias", "slip.t_on", "slip.t_off"}


@pytest.mark.slow
def test_resume_ends_with_the_same_gains(tmp_path, monkeypatch):
    base = [*TINY, "--iterations", "4", "--checkpoint-every", "2"]
    full = optimize.main([*base, "--out", str(tmp_path / "full")])
    part = tmp_path / "part"
    save = harness._save

    def save_then_die(path, payload):  # the run is killed right after its first checkpoint
        save(path, payload)
        raise KeyboardInterrupt

    monkeypatch.setattr(harness, "_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        optimize.main([*base, "--out", str(part)])
    monkeypatch.undo()
    resumed = optimize.main(["--resume", "--out", str(part)])
    final = resumed["methods"]["gradient"]["final_gains"]
    assert final == full["methods"]["gradient"]["final_gains"]
    selection = resumed["methods"]["gradient"]["selection"]
    assert selection == full["methods"]["gradient"]["selection"]  # the same choice, from
    # the same candidates: the best iterate is kept in the checkpoint
    rows = _history(part)
    assert rows[-1]["lam1"] != rows[0]["lam1"]  # the resumed half did move the gains


@pytest.mark.slow
def test_cmaes_smoke_with_a_config_file(tmp_path):
    config = tmp_path / "run.json"
    config.write_text(
        json.dumps({"t_final": 1.5, "torque_limit": 30.0, "ranges": {"long_amp": [0.1, 0.2]}})
    )
    result = optimize.main(
        [
            "--config",
            str(config),
            *TINY,
            "--method",
            "cmaes",
            "--cmaes-generations",
            "2",
            "--cmaes-popsize",
            "4",
            "--out",
            str(tmp_path / "cma"),
        ]
    )
    run = result["methods"]["cmaes"]
    assert run["rollouts"] == 2 * 4 * 2
    assert np.isfinite(run["heldout_loss_after"])
    saved = json.loads((tmp_path / "cma" / "config.json").read_text())
    assert saved["t_final"] == 2.5  # the command line overrides the file
    assert saved["ranges"]["long_amp"] == [0.1, 0.2] and saved["ranges"]["t_on"] == [1.0, 4.0]
    assert (
        result["torque_limit"] == 30.0
        and result["rollouts"]["controller"]["adaptation"] == "bounded"
    )
    assert result["rollouts"]["controller"]["kinematic_law"] == "point"  # under a limit
    per_scenario = run["report"]["per_scenario"]  # the report is measured under the limit
    assert max(row["peak_torque"]["after"] for row in per_scenario.values()) <= 30.0


@pytest.mark.slow
def test_forward_and_reverse_gradients_agree():
    scenarios = sample_scenarios(jax.random.PRNGKey(5), 2)
    theta = (
        w.gain_space().to_vector(Gains.paper()) + 0.1
    )  # away from the reference: every term moves
    cost = CostConfig(error_start=1.0, settle=1.5)
    settings = w.Settings(dt=1e-3, t_final=2.5, cost=cost)
    objective = Objective(w.Robust(), settings, Weights(), Floors(), w.gain_space())
    batch = Batch(scenarios, batch_costs(Gains.paper(), scenarios, w.Robust(), settings))
    (v_rev, _), g_rev = jax.jit(loss_and_grad(objective, "rev"))(theta, batch)
    (v_fwd, _), g_fwd = jax.jit(loss_and_grad(objective, "fwd"))(theta, batch)
    np.testing.assert_allclose(v_fwd, v_rev, rtol=1e-12)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-8, atol=1e-12)
    assert np.all(np.isfinite(g_rev)) and np.abs(g_rev).max() > 0


def test_the_cli_choices_are_the_librarys():
    from wmrjax.registry import ADAPTATIONS, KINEMATIC_LAWS, PLANTS, SATURATIONS

    parser = optimize.build_parser()
    library = {
        "adaptation": ADAPTATIONS,
        "kinematic_law": KINEMATIC_LAWS,
        "saturation": SATURATIONS,
        "plant": PLANTS,
    }
    for name, names in library.items():
        (action,) = [a for a in parser._actions if a.dest == name]
        assert sorted(action.choices) == sorted(names)


def test_nulls_in_a_config_file_mean_the_defaults_that_depend_on_the_limit(tmp_path):
    config = tmp_path / "run.json"
    nulls = {name: None for name in optimize.LIMIT_DEPENDENT}
    config.write_text(json.dumps({**nulls, "torque_limit": 40}))
    args = optimize.parse_args(["--config", str(config)])
    assert args.torque_limit == 40
    assert (args.adaptation, args.kinematic_law, args.weights.stiffness) == (
        "bounded",
        "point",
        1.0,
    )
    config.write_text(json.dumps(nulls))
    args = optimize.parse_args(["--config", str(config)])
    assert (args.adaptation, args.kinematic_law) == ("paper", "paper")
    assert args.weights.stiffness == Weights().stiffness


def test_config_file_sets_defaults_that_flags_override(tmp_path):
    config = tmp_path / "run.json"
    config.write_text(json.dumps({"t_final": 20.0, "batch_size": 16, "ranges": {"t_on": [1, 8]}}))
    args = optimize.parse_args(["--config", str(config), "--batch-size", "4"])
    assert args.t_final == 20.0 and args.data.batch_size == 4 and args.optimizer.iterations == 40
    config.write_text(json.dumps({"out": str(tmp_path / "old-run")}))
    assert optimize.parse_args(["--config", str(config)]).output.out is None  # never reuse
    config.write_text(json.dumps({"t_final": 20.0, "batch_size": 16, "ranges": {"t_on": [1, 8]}}))
    args = optimize.parse_args(["--config", str(config), "--batch-size", "4"])
    assert args.data.ranges["t_on"] == [1.0, 8.0] and args.data.ranges["long_amp"] == [0.5, 3.0]


def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda d: ["--init-gains", str(d / "missing.json")], "--init-gains .*missing.json"),
        (lambda d: ["--init-gains", _write(d / "g.json", '{"lam": [2')], "not valid JSON"),
        (lambda d: ["--resume", "--out", str(d)], "holds no run"),
        (
            lambda d: ["--resume", "--out", str(d), "--iter", "3", "--no-plots"],
            r"takes no others: drop --iterations, --no-plots \(",
        ),
        (lambda d: ["--out", _write(d / "file", "") + "/sub"], "cannot create"),
        (lambda d: ["--weight-tracking", "nan"], "--weight-tracking must be finite"),
        (lambda d: ["--weight-worst", "2"], "--weight-worst must be in"),
        (lambda d: ["--settle", "30"], "--settle 30.0 must be in"),
        (lambda d: ["--batch-size", "9", "--pool-size", "8"], "larger than --pool-size"),
        (lambda d: ["--lr", "inf"], "--lr must be finite"),
        (lambda d: ["--train-families", "waves=0.5"], "--train-families takes FAMILY=FRACTION"),
        (lambda d: ["--train-families", "knots=0.001"], "leaves a family or the ranges no"),
        (lambda d: ["--iterations", "0"], "--iterations must be"),
        (lambda d: ["--resume"], "--resume needs --out"),
        (lambda d: ["--t-final", "0.0005", "--error-start", "0", "--settle", "0"], "one step"),
        (lambda d: ["--method", "cmaes", "--cmaes-popsize", "1"], "--cmaes-popsize must be >= 2"),
        (lambda d: ["--config", _write(d / "c.json", '{"t_finl": 2}')], "unknown keys"),
        (
            lambda d: ["--config", _write(d / "c.json", '{"batch_size": "8"}')],
            "must be of type int",
        ),
        (
            lambda d: ["--config", _write(d / "c.json", '{"ranges": {"t_on": [4, 1]}}')],
            "low <= high",
        ),
        (
            lambda d: ["--config", _write(d / "c.json", '{"ranges": {"slip_ramp": [-1, 0]}}')],
            "must start at >= 0",
        ),
        (lambda d: ["--config", _write(d / "c.json", '{"method": "sgd"}')], "must be one of"),
        (lambda d: ["--torque-limit", "0"], "--torque-limit must be finite and > 0"),
        (lambda d: ["--torque-limit", "inf"], "--torque-limit must be finite and > 0"),
        (lambda d: ["--adaptation", "conditional"], "needs --torque-limit"),
        (lambda d: ["--adaptation", "bounded"], "needs --torque-limit"),
        (lambda d: ["--saturation", "smooth"], "needs --torque-limit"),
        (
            lambda d: ["--config", _write(d / "c.json", '{"torque_limit": "50"}')],
            "torque_limit must be a number",
        ),
    ],
)
def test_bad_arguments_are_one_error_line_and_status_2(tmp_path, capsys, make_args, message):
    with pytest.raises(SystemExit) as exit_info:
        optimize.main([*make_args(tmp_path), "--no-compile-cache"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("python -m tuning.optimize: error:")
    assert re.search(message, last), last


@pytest.mark.slow
def test_the_default_run_improves_every_heldout_metric_at_dt4(tmp_path):
    # the default 20 s run, reported on a smaller held-out set (the 8 named scenarios,
    # four outside the training ranges, and 4 drawn) and evaluated only at its end
    args = ["--heldout-size", "4", "--eval-every", "40", "--no-plots", "--no-compile-cache"]
    proc, result = run_optimize(args, tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:]
    report = result["methods"]["gradient"]["report_dt4"]
    changes = {m: v["change"] for m, v in report["average"].items()}
    assert all(change < 0 for change in changes.values()), changes
    assert report["diverged"]["after"] == 0
    assert not result["methods"]["gradient"]["dt_check"]["artefact"]


@pytest.mark.slow
def test_the_run_under_20_Nm_keeps_every_heldout_target(tmp_path):
    # tuned gains lose no held-out scenario under 20 N·m motors: none diverges and none
    # is astray (max ‖e‖ after 10 s past the look-ahead C); the named scenarios hold the
    # hard slip onsets that the paper's kinematic law loses under this limit
    args = ["--torque-limit", "20", "--heldout-size", "4", "--eval-every", "40", "--no-plots"]
    proc, result = run_optimize([*args, "--no-compile-cache"], tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert result["rollouts"]["controller"]["kinematic_law"] == "point"
    report = result["methods"]["gradient"]["report_dt4"]
    assert report["diverged"]["after"] == 0
    settled = [row["max_error_settled"]["after"] for row in report["per_scenario"].values()]
    assert max(settled) < RobotParams().c, settled
    assert not result["methods"]["gradient"]["dt_check"]["artefact"]  # no chatter at 1 ms


def test_report_and_dt_check_survive_metrics_undefined_on_every_scenario():
    from tuning.dt_check import dt_check
    from tuning.evaluation import compare

    def metrics(scale):  # two scenarios that both diverged before the settled window
        row = {m: np.array([1.0, 2.0]) * scale for m in METRICS}
        row["max_error_settled"] = np.array([np.nan, np.nan])
        row["tracking_error"] = np.zeros(2)  # and before the tracking window
        row["diverged"] = np.array([True, True])
        return row

    coarse = compare(["a", "b"], metrics(1.0), metrics(1.0))["average"]
    fine = compare(["a", "b"], metrics(1.0), metrics(1.01))["average"]
    assert np.isnan(coarse["max_error_settled"]["after"])
    assert np.isnan(coarse["tracking_error"]["change"])  # 0 before: no relative change
    check = dt_check(coarse, fine)
    assert np.isnan(check["relative_change"]["max_error_settled"])
    assert check["relative_change"]["tracking_error"] == 0.0
    assert check["worst"] in METRICS and check["relative_change"][check["worst"]] == pytest.approx(
        0.01
    )
    assert not check["artefact"]


def test_compare_tuners_times_each_best_within_the_tolerance_and_reached():
    from tuning.comparison import REACH_TOLERANCE, compare_tuners
    from tuning.report import format_comparison

    def rows(*points):  # (held-out loss, seconds) at successive evaluations
        return [
            {"heldout_loss": loss, "elapsed_s": t, "rollouts": 8 * i, "iteration": i}
            for i, (loss, t) in enumerate(points)
        ]

    histories = {
        "gradient": rows((11.0, 0.0), (10.45, 9.0), (10.30, 20.0)),
        "cmaes": rows((11.0, 0.0), (10.60, 5.0), (10.40, 30.0)),
    }
    c = compare_tuners(histories)
    assert c["best_heldout"] == {"gradient": 10.30, "cmaes": 10.40}
    assert REACH_TOLERANCE * 10.40 > 0.05  # 10.45 is within the tolerance of 10.40
    assert c["gradient_to_reach_cmaes_best"]["within_tolerance"]["elapsed_s"] == 9.0
    assert c["gradient_to_reach_cmaes_best"]["reached"]["elapsed_s"] == 20.0
    assert c["cmaes_to_reach_gradient_best"]["reached"] is None  # never at or below 10.30
    assert c["cmaes_to_reach_gradient_best"]["within_tolerance"]["elapsed_s"] == 30.0
    assert c["own_best_at"]["cmaes"]["within_tolerance"]["iteration"] == 1  # 10.60 ≤ 10.608
    assert c["own_best_at"]["cmaes"]["reached"]["iteration"] == 2
    assert c["own_best_at"]["gradient"]["reached"]["elapsed_s"] == 20.0
    lines = [line.strip() for line in format_comparison(c).splitlines()]
    assert "cmaes to gradient's best: within 2 %: 30.0 s (iteration 2); reached: never" in lines


def _report(before: float, after: float, diverged=(False, False)):
    from tuning.evaluation import compare

    def metrics(scale, div):
        return {**{m: np.array([1.0, 2.0]) * scale for m in METRICS}, "diverged": np.array(div)}

    return compare(
        ["paper", "sampled_0"], metrics(before, (False, False)), metrics(after, diverged)
    )


def test_the_per_scenario_table_puts_each_header_over_its_values():
    from tuning.report import format_scenarios

    header, first = format_scenarios(_report(1.0, 2.0)).splitlines()[1:3]
    assert header.split()[0] == "scenario" and first.split()[0] == "paper"
    # each cell is 22 wide, one space apart, after the 18-wide name column; each header
    # word sits inside the columns of its cell
    starts = [2 + 18 + 1 + i * 23 for i in range(len(METRICS))]
    for metric, start in zip(METRICS, starts, strict=True):
        assert start <= header.index(metric) < header.index(metric) + len(metric) <= start + 22
        assert "->" in first[start : start + 22]


def test_the_tuner_falls_back_when_it_ends_worse_than_it_started():
    from tuning.harness import Best
    from tuning.selection import select

    kept = select(9.0, 10.0, Best(5, "theta5", 8.0))
    assert kept["returned"] == "final" and not kept["fallback"]
    worse = select(12.0, 10.0, Best(5, "theta5", 8.0))
    assert worse["fallback"] and worse["returned"] == "best evaluated iterate"
    assert worse["iteration"] == 5 and worse["final_heldout_loss"] == 12.0
    assert worse["returned_heldout_loss"] == 8.0 and worse["initial_heldout_loss"] == 10.0
    initial = select(12.0, 10.0, Best(0, "theta0", 10.0))
    assert initial["returned"] == "initial gains" and initial["iteration"] == 0
    assert select(float("nan"), 10.0, Best(0, "theta0", 10.0))["fallback"]  # NaN is not better


def test_worse_metrics_name_every_mean_that_rose_and_more_divergences():
    from tuning.selection import warning_lines, worse_metrics

    assert worse_metrics(_report(1.0, 0.9)) == {}
    worse = worse_metrics(_report(1.0, 1.1, diverged=(True, False)))
    assert set(worse) == {*METRICS, "diverged"} and worse["diverged"] == 1
    assert worse["rms_torque"] == pytest.approx(0.1)
    lines = warning_lines("gradient", {"fallback": False}, worse)
    assert len(lines) == 1 and "rms_torque (+10.0 %)" in lines[0] and "diverged (+1" in lines[0]


def test_the_exit_status_tells_a_script_that_the_tuner_ended_worse():
    from tuning.selection import WORSE_THAN_START

    assert optimize.exit_status({"worse_than_start": False}) == 0
    assert optimize.exit_status({"worse_than_start": True}) == WORSE_THAN_START == 3


def test_the_harness_keeps_its_evaluated_iterates_across_a_resume(tmp_path, monkeypatch):
    from tuning.harness import _best_of, run
    from tuning.tuner import Method, StepInfo

    # theta = k·(1, ..., 1) after k steps; held-out losses 5, 3, 4 at steps 0, 2, 4
    method = Method(
        name="fake",
        init=lambda theta: theta,
        step=lambda state, batch: (state + 1.0, StepInfo(0.0, 0.0, 0, 0, 1)),
        params=lambda state: state,
    )
    losses = {0.0: 5.0, 2.0: 3.0, 4.0: 4.0}

    def go(resume):
        return run(
            method,
            np.zeros(8),
            space=w.gain_space(),
            iterations=4,
            train_batch=lambda it: None,
            evaluate=lambda theta: {"heldout_loss": losses[float(theta[0])]},
            eval_every=2,
            checkpoint_every=2,
            out_dir=tmp_path,
            resume=resume,
            log=lambda line: None,
        )

    theta, history, best, archive = go(resume=False)
    assert theta[0] == 4.0 and best.iteration == 2 and best.heldout_loss == 3.0
    assert [(e.iteration, e.heldout_loss, e.theta[0]) for e in archive] == [
        (0, 5.0, 0.0),
        (2, 3.0, 2.0),
        (4, 4.0, 4.0),
    ]
    np.testing.assert_array_equal(best.theta, np.full(8, 2.0))
    again = _best_of(
        history, w.gain_space()
    )  # an older checkpoint: the best from the history's gain columns
    assert again.iteration == 2 and again.heldout_loss == 3.0
    np.testing.assert_allclose(again.theta, best.theta, rtol=1e-15)
    save = harness._save

    def save_then_die(path, payload):
        save(path, payload)
        raise KeyboardInterrupt

    (tmp_path / "checkpoint_fake.pkl").unlink()
    monkeypatch.setattr(harness, "_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        go(resume=False)
    monkeypatch.undo()
    resumed = go(resume=True)  # from the checkpoint at iteration 2; step 4 is worse
    assert resumed.best.iteration == 2 and resumed.best.heldout_loss == 3.0
    np.testing.assert_array_equal(resumed.best.theta, best.theta)
    assert [e.iteration for e in resumed.archive] == [0, 2, 4]
    for entry, kept in zip(resumed.archive, archive, strict=True):
        np.testing.assert_array_equal(entry.theta, kept.theta)


@pytest.mark.slow
def test_a_run_that_ends_worse_returns_the_initial_gains_and_exits_3(tmp_path):
    # four steps under 20 N·m that end far worse on the held-out loss (+226 %)
    args = ["--torque-limit", "20", "--iterations", "4", "--t-final", "6", "--error-start", "2"]
    args += ["--settle", "3", "--heldout-size", "2", "--pool-size", "8", "--batch-size", "4"]
    proc = subprocess.run(
        [sys.executable, "-m", "tuning.optimize", *args, "--no-plots", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "WARNING: the tuner ended worse than it started" in proc.stdout
    result = json.loads((tmp_path / "result.json").read_text())
    selection = result["methods"]["gradient"]["selection"]
    assert result["worse_than_start"] and selection["returned"] == "initial gains"
    assert selection["final_heldout_loss"] > 2 * selection["initial_heldout_loss"]
    assert "tracking_error" in selection["final_worse_metrics"]
    assert Gains.load(tmp_path / "gains.json").to_dict() == result["initial_gains"]
    assert Gains.load(tmp_path / "gains_final.json").to_dict() == selection["final_gains"]
    assert result["methods"]["gradient"]["heldout_loss_change"] == 0.0


def test_the_command_line_is_the_config_and_a_default_is_written_once():
    from tuning.config import FIELDS, TuneConfig

    parsed = optimize.parse_args([])
    expected = TuneConfig().with_presets()
    for name in FIELDS:
        if name != "ranges":
            assert parsed.setting(name) == expected.setting(name), name
    parser = optimize.build_parser()
    dests = {a.dest for a in parser._actions}
    assert {n for n, f in FIELDS.items() if f.metadata["cli"]} <= dests
    limited = optimize.parse_args(["--torque-limit", "20"])
    assert (limited.adaptation, limited.kinematic_law) == ("bounded", "point")


def test_a_saved_config_is_versioned_and_an_old_one_migrated(tmp_path, capsys):
    from tuning.config import VERSION, TuneConfig

    old = TuneConfig().to_dict()
    for name in ("version", "controller", "kinematic_law", "weight_no_worse"):
        old.pop(name)
    (tmp_path / "config.json").write_text(json.dumps(old))
    config = optimize.parse_args(["--resume", "--out", str(tmp_path)])
    assert config.version == VERSION and config.controller == "robust"
    assert config.kinematic_law == "paper" and config.weights.no_worse == 0.0  # as they ran
    (tmp_path / "config.json").write_text(json.dumps({**old, "version": VERSION + 1}))
    with pytest.raises(SystemExit):
        optimize.parse_args(["--resume", "--out", str(tmp_path)])
    assert "newer than this wmrjax reads" in capsys.readouterr().err


# the config.json of a run of the code before the sub-configs (flat, version 2), with a
# few settings off their defaults
OLD_CONFIG_JSON = {
    **{"controller": "robust", "method": "gradient", "iterations": 60, "batch_size": 8},
    **{"pool_size": 64, "heldout_size": 16, "seed": 3, "heldout_seed": None},
    **{"learning_rate": 0.1, "lr_final": 0.1, "clip_norm": 1.0, "average_fraction": 0.75},
    **{"robust": "none", "adversary_steps": 2, "adversary_step_size": 0.05},
    **{"adversary_share": 0.25, "weight_transient": 3.0, "weight_tracking": 1.5},
    **{"weight_settled": 1.0, "weight_rms_torque": 3.5, "weight_peak_torque": 2.0},
    **{"weight_divergence": 20.0, "weight_worst": 0.5, "weight_worst_fraction": 0.25},
    **{"weight_no_worse": 30.0, "weight_stiffness": 0.3, "error_start": 3.0, "settle": 10.0},
    "barrier_width": 0.1,
    "ranges": {
        **{"long_amp": [0.5, 3.0], "long_freq": [0.3, 1.2], "lateral": [-0.75, 0.75]},
        **{"t_on": [1.0, 8.0], "slip_duration": [4.0, 30.0], "slip_ramp": [0.0, 0.5]},
        **{"dist_bias": [1.0, 4.0], "dist_amp": [0.0, 1.5], "dist_freq": [0.2, 1.0]},
        **{"estimate_factor": [0.5, 1.2], "target_speed": [0.3, 0.8]},
        **{"target_heading": [0.0, 0.9], "target_curve_amp": [0.0, 0.8]},
        **{"target_curve_freq": [0.2, 0.6], "heading0": [-0.5, 0.5]},
    },
    **{"scenario": None, "accept_failed_identification": False, "scenario_spread": 1.0},
    **{"export": "yaml", "ros_node": "wmrjax_controller", "t_final": 20.0, "dt": 0.001},
    **{"torque_limit": None, "adaptation": "paper", "kinematic_law": "paper"},
    **{"saturation": "hard", "plant": "paper", "fixed_batch": False, "grad_mode": "rev"},
    **{"init_gains": None, "bounds": True, "eval_every": 5, "checkpoint_every": 10},
    **{"cmaes_generations": 30, "cmaes_sigma": 0.4, "cmaes_popsize": None, "float32": False},
    **{"plots": False, "compile_cache": True, "out": "/elsewhere/old-run", "version": 2},
}


# settings added after OLD_CONFIG_JSON was written, at their defaults
ADDED_SINCE = {
    **{"adversary_cost_rate": 0.02, "adversary_check_restarts": 4},
    **{"adversary_check_steps": 40, "time_budget": None, "optuna_sampler": "tpe"},
    **{"optuna_steps": 30, "optuna_trials": 4, "margin": False, "family_size": 16},
    "train_families": None,
}


def test_a_flat_config_json_of_the_old_format_resumes_into_the_sub_configs(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps(OLD_CONFIG_JSON))
    config = optimize.read_config(["--resume", "--out", str(tmp_path)])
    assert config.optimizer.iterations == 60 and config.optimizer.grad_mode == "rev"
    assert config.data.seed == 3 and config.data.ranges["t_on"] == [1.0, 8.0]
    assert config.weights.tracking == 1.5 and config.cmaes.sigma == 0.4
    assert config.output.export == "yaml" and not config.output.plots
    assert config.output.out == str(tmp_path)  # the run's directory, wherever it moved
    # written again, it is the same file, the same keys in the same order, with the
    # settings added since at their defaults
    again = config.to_dict()
    assert [key for key in again if key not in ADDED_SINCE] == list(OLD_CONFIG_JSON)
    assert again == {**OLD_CONFIG_JSON, **ADDED_SINCE, "out": str(tmp_path)}
    assert optimize.read_config(["--config", str(tmp_path / "config.json")]).output.out is None


def _argv(settings: dict) -> list[str]:
    """The command line that gives these settings (flat names) off their defaults."""
    from tuning.config import FIELDS, flag

    argv = []
    for name, value in settings.items():
        is_switch = type(FIELDS[name].default) is bool
        argv += [flag(name)] if is_switch else [flag(name), str(value)]
    return argv


# a value off the default for every option, and the options it needs beside it
OFF_DEFAULT = {
    **{"controller": "fl", "method": "both", "iterations": 7, "batch_size": 3, "pool_size": 9},
    **{
        "heldout_size": 2,
        "family_size": 3,
        "seed": 4,
        "heldout_seed": 5,
        "learning_rate": 0.2,
        "lr_final": 0.5,
    },
    **{"clip_norm": 2.0, "average_fraction": 0.5, "robust": "adversarial"},
    **{"adversary_steps": 3, "adversary_step_size": 0.1, "adversary_share": 0.5},
    **{"adversary_cost_rate": 0.05, "adversary_check_restarts": 3, "adversary_check_steps": 4},
    **{"weight_transient": 1.0, "weight_tracking": 1.5, "weight_settled": 2.0},
    **{"weight_rms_torque": 1.0, "weight_peak_torque": 1.0, "weight_divergence": 5.0},
    **{"weight_worst": 0.25, "weight_worst_fraction": 0.5, "weight_no_worse": 10.0},
    **{"weight_stiffness": 2.0, "error_start": 2.0, "settle": 5.0, "barrier_width": 0.2},
    **{"scenario": "s.json", "accept_failed_identification": True, "scenario_spread": 2.0},
    **{"export": "yaml", "ros_node": "node", "t_final": 10.0, "dt": 0.002},
    **{"torque_limit": 20.0, "adaptation": "bounded", "kinematic_law": "point"},
    **{"saturation": "smooth", "plant": "lagrangian", "fixed_batch": True, "grad_mode": "rev"},
    **{"init_gains": "g.json", "bounds": False, "eval_every": 3, "checkpoint_every": 0},
    **{"cmaes_generations": 4, "cmaes_sigma": 0.5, "cmaes_popsize": 6, "float32": True},
    **{"optuna_sampler": "gp", "optuna_steps": 5, "optuna_trials": 3, "time_budget": 30.0},
    **{"margin": True, "train_families": "patches=0.25"},
    **{"plots": False, "out": "dir"},
}
NEEDS = {
    "accept_failed_identification": {"scenario": "s.json"},
    "adaptation": {"torque_limit": 20.0},
    "saturation": {"torque_limit": 20.0},
}


def test_every_option_sets_its_own_field_of_a_sub_config_and_back():
    import dataclasses

    from tuning.config import FIELDS, PLACES, SUBCONFIGS, TuneConfig

    on_cli = {name for name, field in FIELDS.items() if field.metadata["cli"]}
    assert set(OFF_DEFAULT) == on_cli
    for part, kind in SUBCONFIGS.items():  # every field of a sub-config has one flat name
        for field in dataclasses.fields(kind):
            assert PLACES[kind.PREFIX + field.name] == (part, field.name)
    defaults = optimize.read_config([])
    for name, value in OFF_DEFAULT.items():
        given = {**NEEDS.get(name, {}), name: value}
        config = optimize.read_config(_argv(given))
        part, leaf = PLACES[name]
        assert getattr(config if part is None else getattr(config, part), leaf) == value, name
        assert config == defaults.replace(**given), name  # and nothing else
        changed = {n: config.setting(n) for n in on_cli if config.setting(n) != defaults.setting(n)}
        assert changed == given and optimize.read_config(_argv(changed)) == config  # back
        assert TuneConfig.of(**config.to_dict()) == config  # config.json holds all of it
    with pytest.raises(TypeError, match="unknown settings \\['t_finl'\\]"):
        TuneConfig.of(t_finl=2.0)


def test_a_config_checks_itself_and_names_the_option():
    from tuning.config import TuneConfig

    with pytest.raises(ValueError, match="--iterations must be finite and > 0"):
        TuneConfig.of(iterations=0).checked()
    with pytest.raises(ValueError, match="--saturation smooth needs --torque-limit"):
        TuneConfig(saturation="smooth").checked()
    checked = TuneConfig(torque_limit=20.0, t_final=8.0).checked()
    assert checked.settle == 4.0 and checked.adaptation == "bounded" and checked.data.ranges


@pytest.mark.slow
def test_tune_is_a_library_function_on_the_users_objects(tmp_path):
    from tuning.config import TuneConfig
    from tuning.run import tune

    jax.config.update("jax_enable_x64", True)
    config = TuneConfig.of(
        iterations=2,
        batch_size=2,
        pool_size=2,
        heldout_size=1,
        family_size=0,
        t_final=1.0,
        error_start=0.5,
        eval_every=1,
        plots=False,
        out=str(tmp_path),
        compile_cache=False,
    )
    controller = w.FeedbackLinearization(kinematic_law="point")
    result = tune(config, controller, w.Gains.paper(), plant=w.LagrangianPlant())
    saved = json.loads((tmp_path / "config.json").read_text())  # what ran, by name
    assert (saved["controller"], saved["kinematic_law"], saved["adaptation"]) == (
        "fl",
        "point",
        None,
    )
    assert saved["plant"] == "lagrangian" and result["fl_initial_gains"] is None
    assert result["controller"] == repr(controller)
    assert result["rollouts"]["controller"] == {
        "type": "FeedbackLinearization",
        "kinematic_law": "point",
    }
    assert (
        w.Gains.load(tmp_path / "gains.json").to_dict()
        == result["methods"]["gradient"]["final_gains"]
    )
    with open(tmp_path / "history.csv") as f:
        assert "lam1" in f.readline()
    assert json.loads((tmp_path / "config.json").read_text())["t_final"] == 1.0
