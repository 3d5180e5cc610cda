"""The experiment scripts run at small sizes and report comparable rows."""

import json
from pathlib import Path

import jax.numpy as jnp
import jupytext
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from helpers import PAPER_FIGURES_RUNS, exit_status, paper_gains_file, read_json  # noqa: E402

import tuning.evaluation as tuning_evaluation  # noqa: E402
import wmrjax as w  # noqa: E402
from experiments import (  # noqa: E402
    paper_figures,
    paper_scenario,
    plant_fidelity,
    sweep,
    torque_limits,
)

NOTEBOOKS = Path(__file__).parent.parent / "experiments" / "notebooks"


def test_paper_scenario_rows_state_their_window():
    report = paper_scenario.main(["--t-final", "3.0", "--repeats", "1", "--no-compile-cache"])
    robust, fl = report["robust"], report["fl"]
    assert not robust["diverged"] and robust["t_end_s"] == pytest.approx(3.0)
    assert fl["diverged"] and fl["t_end_s"] == fl["t_diverged_s"] < 3.0
    assert "max_error_after_1.5s_m" in robust  # the default settle: half a short horizon
    assert fl["loss_whole_horizon"] > robust["loss_whole_horizon"]


def test_settle_outside_the_horizon_is_a_usage_error():
    argv = ["--t-final", "3.0", "--settle", "5", "--no-compile-cache"]
    assert exit_status(paper_scenario.main, argv) == 2


def test_paper_figures_flag_fl_show_it_with_the_guard_only_and_overlay_tuned_gains(tmp_path):
    path = tmp_path / "gains.json"
    w.Gains.paper()._replace(lam=jnp.array([3.0, 3.0])).save(path)
    # 3 s covers FL's singular h at 2.58 s; 1 ms is enough for these checks
    out = tmp_path / "out"  # a fresh one: a --out that holds the gains file is refused
    args = ["--gains", str(path), "--t-final", "3.0", "--dt", "1e-3", "--out", str(out)]
    report = paper_figures.main([*args, "--no-compile-cache"])
    runs = report["runs"]
    assert set(runs) == {*PAPER_FIGURES_RUNS, "tuned, smooth layers", "tuned, paper layers"}
    assert runs["FL"]["diverged"] and runs["FL"]["reason"] == "SINGULAR"
    assert runs["FL, guard only"]["t_diverged_s"] > runs["FL"]["t_diverged_s"]
    for label in ("robust, smooth layers", "robust, paper layers"):
        row = runs[label]
        assert not row["diverged"] and row["final_y_hat_Nm"] > 0
        assert row["integral_error_sq_before_slip_m2s"] > row["integral_error_sq_after_slip_m2s"]
    tuned, paper = runs["tuned, smooth layers"], runs["robust, smooth layers"]  # larger Λ
    assert tuned["integral_error_sq_before_slip_m2s"] < paper["integral_error_sq_before_slip_m2s"]
    assert read_json(out / "metrics.json")["runs"] == runs
    for name in paper_figures.FIGURES:
        assert (out / f"{name}.png").stat().st_size > 10_000


def test_sweep_quick_grids_and_heatmaps(tmp_path):
    report = sweep.main(["--quick", "--out", str(tmp_path), "--no-compile-cache"])
    assert set(report["grids"]) == {"slip", "lateral", "model"}
    for name, grid in report["grids"].items():
        assert len(grid["x_values"]) == len(grid["y_values"]) == 3
        for controller in ("robust", "fl"):
            cells = np.array(grid[controller]["error_m2s"])
            assert cells.shape == (3, 3) and np.all(np.isfinite(cells))
        assert (tmp_path / f"sweep_{name}.png").exists()
    slip = report["grids"]["slip"]
    assert not np.any(slip["robust"]["diverged"])
    # no slip at all (first column): FL survives; the paper's slips and more break it
    fl_diverged = np.array(slip["fl"]["diverged"])
    assert not fl_diverged[:, 0].any() and fl_diverged[0, 1:].all()


def test_lagging_deficit_of_a_step_is_its_triangle():
    t = np.linspace(0.0, 1.0, 100_001)
    need = np.where(t > 0, 2.0, 0.0)  # a 2 m/s step that the wheels meet at 8 m/s²
    assert torque_limits.lagging_deficit(need, t, 8.0) == pytest.approx(2.0**2 / 16, rel=1e-3)
    assert torque_limits.lagging_deficit(need, t, 1.0) == pytest.approx(1.5, rel=1e-3)  # 1 s
    assert torque_limits.out_of_reach(0.46, 0.0, 0.5, 0.05) is True  # past C - zeta1_min
    assert torque_limits.out_of_reach(0.0, 1.5, 0.5, 0.05) is True  # turned: C cos 1.5 = 0.035
    assert torque_limits.out_of_reach(np.float64(0.3), 0.5, 0.5, 0.05) is False  # JSON-able


def test_slip_drift_grows_as_the_limit_falls_and_ignores_a_backward_push():
    named = tuning_evaluation.named_scenarios()
    drifts = [torque_limits.slip_drift(named["slip_x1.8*"], limit) for limit in (50, 20, 5)]
    assert all(type(x) is float for x in drifts[0])
    forward = [f for f, _ in drifts]
    assert 0 < forward[0] < forward[1] < forward[2]
    assert torque_limits.slip_drift(named["no_slip"], 20.0) == (0.0, 0.0)
    # at 6 s the paper's slips push the robot backward: no forward drift, but a turn
    forward, heading = torque_limits.slip_drift(named["slip_6_12s_x1.2"], 20.0)
    assert forward == 0.0 and heading > 0.0


@pytest.mark.slow
def test_torque_limits_quick_rows_and_drift_bound(tmp_path):
    tuned = paper_gains_file(tmp_path / "tuned.json")
    argv = ["--quick", "--limits", "20", "--tuned", f"20={tuned}"]
    out = tmp_path / "out"
    report = torque_limits.main([*argv, "--out", str(out), "--no-compile-cache"])
    written = read_json(out / "torque_limits.json")
    assert json.dumps(written) == json.dumps(report)  # NaN (a window all lost) included
    rows = {(r["gains"], r["kinematic_law"], r["adaptation"]): r for r in report["rows"]}
    adaptations = ("paper", "conditional", "bounded")
    assert list(rows) == [("paper", k, a) for k in ("paper", "point") for a in adaptations] + [
        ("tuned", "point", "bounded")
    ]
    same = {k: v for k, v in rows[("tuned", "point", "bounded")].items() if k != "gains"}
    assert same == {k: v for k, v in rows[("paper", "point", "bounded")].items() if k != "gains"}
    paper_law = {a: rows[("paper", "paper", a)] for a in adaptations}
    assert len(paper_law["paper"]["diverged"]) == 10  # the paper's laws wind up
    assert len(paper_law["bounded"]["diverged"]) < len(paper_law["conditional"]["diverged"])
    assert not rows[("paper", "point", "bounded")]["diverged"]  # no singular h to reach
    for row in rows.values():
        assert sum(row["reasons"].values()) == len(row["diverged"])
        assert set(row["diverged"]) <= set(row["lost"])
    bound = report["drift_bound"]["20.0"]
    assert bound["no_slip"] == {"forward_m": 0.0, "heading_rad": 0.0, "out_of_reach": False}
    assert bound["slip_x1.8*"]["forward_m"] > bound["paper"]["forward_m"] > 0.0


@pytest.mark.parametrize(
    "spec, message",
    [
        ("twenty=gains.json", "expected LIMIT=FILE"),
        ("20=", "expected LIMIT=FILE"),
        ("30=gains.json", "not among --limits"),
        ("20=missing.json", "No such file"),
    ],
)
def test_torque_limits_refuses_a_bad_tuned_spec(spec, message, capsys):
    exit_status(torque_limits.main, ["--limits", "20", "--tuned", spec])
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_plant_fidelity_quick_table_and_figure(tmp_path):
    tuned = paper_gains_file(tmp_path / "tuned.json")
    out = tmp_path / "out"
    argv = ["--quick", "--tuned-on-paper", str(tuned), "--out", str(out)]
    report = plant_fidelity.main([*argv, "--no-compile-cache"])
    assert (out / "fidelity.png").stat().st_size > 0
    assert read_json(out / "fidelity.json")["rows"] == report["rows"]
    cases = {(r["case"], r["scenarios"], r["plant"]): r for r in report["rows"]}
    assert len(cases) == 3 * 2 * 2  # robust, FL, tuned on paper × paper, held-out × both plants
    robust = [cases[("robust Gains.paper()", "paper", p)] for p in plant_fidelity.PLANTS]
    assert all(r["diverged"] == 0 for r in robust)
    assert robust[0]["whole_error_m2s"] != robust[1]["whole_error_m2s"]  # the slip terms differ
    same = cases[("robust tuned on paper", "paper", "lagrangian")]  # the same gains, so
    assert same["whole_error_m2s"] == robust[1]["whole_error_m2s"]  # the same rollout


@pytest.mark.slow
@pytest.mark.parametrize("name", ["quickstart", "slip_robustness", "scenario_gradients"])
def test_notebooks_run_at_the_small_size(name, monkeypatch, tmp_path):
    """Each notebook's code cells, in order, in one namespace: what a kernel would run;
    outside a kernel its figures are saved."""
    monkeypatch.setenv("WMRJAX_NOTEBOOK_SIZE", "small")
    monkeypatch.setenv("WMRJAX_NOTEBOOK_OUT", str(tmp_path))
    notebook = jupytext.read(NOTEBOOKS / f"{name}.py")
    cells = [c.source for c in notebook.cells if c.cell_type == "code"]
    assert len(cells) >= 3 and any(c.cell_type == "markdown" for c in notebook.cells)
    namespace = {"__name__": "__main__"}
    for source in cells:
        exec(compile(source, f"{name}.py", "exec"), namespace)
    assert plt.get_fignums() == []  # each figure shown is closed
    figures = list(tmp_path.glob("*.png"))
    assert figures and all(f.stat().st_size > 10_000 for f in figures)
