"""The race between tuners: what `experiments.race` reads off histories, and
`python -m experiments.tuners --quick` end to end."""

import csv
import math

import numpy as np
import pytest
from helpers import read_json

from experiments import race


def _run(seconds, losses, rollouts=None):
    loss = np.asarray(losses, dtype=float)
    return {
        "seconds": np.asarray(seconds, dtype=float),
        "rollouts": np.asarray(rollouts if rollouts is not None else np.arange(len(loss)) * 10),
        "loss": loss / loss[0],
        "total_s": float(seconds[-1]),
        "total_rollouts": 10 * (len(loss) - 1),
    }


def test_read_run_takes_the_tuning_time_and_the_evaluated_rows(tmp_path):
    path = tmp_path / "history.csv"
    rows = [  # elapsed 0, 1, 3, 6 with 0, 0.5, 0.5, 2 s of it evaluating; rows 0, 2, 3 evaluated
        {"iteration": 0, "elapsed_s": 0.0, "eval_s": 0.0, "rollouts": 0, "heldout_loss": 2.0},
        {"iteration": 1, "elapsed_s": 1.0, "eval_s": 0.5, "rollouts": 8, "heldout_loss": ""},
        {"iteration": 2, "elapsed_s": 3.0, "eval_s": 0.5, "rollouts": 16, "heldout_loss": 1.5},
        {"iteration": 3, "elapsed_s": 6.0, "eval_s": 2.0, "rollouts": 24, "heldout_loss": 1.0},
    ]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    run = race.read_run(path)
    np.testing.assert_array_equal(run["seconds"], [0.0, 2.5, 4.0])
    np.testing.assert_array_equal(run["rollouts"], [0, 16, 24])
    np.testing.assert_array_equal(run["loss"], [1.0, 0.75, 0.5])
    assert run["total_s"] == 4.0 and run["total_rollouts"] == 24


def test_reach_levels_and_speedups():
    fast = _run([0, 1, 2, 3], [1.0, 0.6, 0.5, 0.5])
    slow = _run([0, 5, 10, 15], [1.0, 0.9, 0.7, 0.6])
    never = _run([0, 4], [1.0, 1.0])
    assert race.reach(fast, 0.6) == 1.0 and race.reach(slow, 0.6) == 15.0
    assert race.reach(slow, 0.5) == math.inf and race.reach(fast, 0.6, "rollouts") == 10
    runs = {"gradient": [fast, fast], "cmaes": [slow, never]}
    table = race.levels_table(runs)
    assert table["gradient"]["level"] == 0.5
    assert table["gradient"]["seconds"] == {"gradient": 2.0, "cmaes": math.inf}
    assert table["cmaes"]["level"] == pytest.approx(0.8)  # the median of 0.6 and 1.0
    assert table["cmaes"]["seconds"] == {"gradient": 1.0, "cmaes": math.inf}  # 10 and inf
    speedup = race.gradient_speedups(runs)["cmaes"]
    # seed 0: cmaes reaches its best 0.6 at 15 s, the gradient at 1 s; seed 1: cmaes never
    # beat the start, which every method holds at 0 s
    assert speedup["per_seed"] == [15.0, math.inf] and speedup["median"] == math.inf
    assert race.seeds_reaching(runs, [0.5, 1.0]) == {"cmaes": 1}  # seed 1: 1.0 <= 1.0
    grid = np.array([0, 4.9, 5, 12, 99])
    np.testing.assert_array_equal(race.envelope(slow, grid), [1, 1, 0.9, 0.7, 0.6])


@pytest.mark.slow
def test_the_quick_race_runs_every_installed_method_and_reports(tmp_path):
    from experiments import tuners

    out = tmp_path / "race"
    report = tuners.main(["--quick", "--out", str(out), "--problems", "scheduled"])
    methods = report["methods"]
    assert methods[:3] == ["gradient", "cmaes", "tpe"]  # gp too where PyTorch is installed
    assert set(report["problems"]["scheduled"]["levels"]) == set(methods)
    assert set(report["problems"]["scheduled"]["gradient_speedup"]) == set(methods) - {"gradient"}
    runs = {r["method"]: r for r in report["runs"]}
    gradient = runs["gradient"]
    for name, summary in runs.items():
        assert (out / "scheduled" / name / "seed0" / "gains.json").is_file()
        assert set(summary["test"]["average"]) >= {"tracking_error", "peak_torque"}
        if name != "gradient":  # its budget: the --budget-factor 3 × the gradient's time
            config = read_json(out / "scheduled" / name / "seed0" / "config.json")
            assert config["time_budget"] == pytest.approx(3 * gradient["tuning_s"])
    assert (out / "tuners.png").is_file() and read_json(out / "tuners.json")["methods"] == methods
