"""Smoke tests of `python -m tuning.optimize` at tiny sizes."""

import csv
import json
import re
import subprocess
import sys

import jax
import numpy as np
import pytest

from tuning import optimize
from tuning.gradient import loss_and_grad
from tuning.objective import Horizon
from tuning.params import to_vector
from wmrjax import CostConfig, Gains, sample_scenarios

TINY = [
    "--batch-size",
    "2",
    "--heldout-size",
    "2",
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
    for option in ("--method", "--effort-weight", "--grad-mode", "--resume", "--out", "--config"):
        assert option in proc.stdout
    for output in ("config.json", "result.json", "history.csv", "gains.json", "loss_curves.png"):
        assert output in proc.stdout  # the files a run writes are listed


def test_tiny_gradient_run_lowers_loss_and_writes_everything(tmp_path):
    out = tmp_path / "run"
    with_plots = [arg for arg in TINY if arg != "--no-plots"]
    result = optimize.main([*with_plots, "--iterations", "4", "--fixed-batch", "--out", str(out)])
    for name in (
        "config.json",
        "history.csv",
        "result.json",
        "gains.json",
        "loss_curves.png",
        "paper_tracking_gradient.png",
    ):
        assert (out / name).stat().st_size > 0, name
    saved = json.loads((out / "result.json").read_text())
    run = saved["methods"]["gradient"]
    assert saved["x64"] is True and saved["seed"] == 0
    assert run["train_loss_after"] < saved["train_loss_before"]
    assert run["rollouts"] == 8
    assert Gains.load(out / "gains.json").to_dict() == run["final_gains"]
    rows = _history(out)
    assert len(rows) == 5 and float(rows[-1]["loss"]) < float(rows[1]["loss"])
    assert result["methods"]["gradient"]["dt_check"]["dt"] == pytest.approx(2.5e-4)


def test_resume_ends_with_the_same_gains(tmp_path):
    base = [*TINY, "--checkpoint-every", "2"]
    full = optimize.main([*base, "--iterations", "4", "--out", str(tmp_path / "full")])
    part = tmp_path / "part"
    optimize.main([*base, "--iterations", "2", "--out", str(part)])
    config = json.loads((part / "config.json").read_text())
    config["iterations"] = 4  # as if a 4-iteration run had been killed after its checkpoint
    (part / "config.json").write_text(json.dumps(config))
    resumed = optimize.main(["--resume", "--out", str(part)])
    final = resumed["methods"]["gradient"]["final_gains"]
    assert final == full["methods"]["gradient"]["final_gains"]
    assert final != resumed["initial_gains"]  # the resumed half did move the gains


def test_cmaes_smoke_with_a_config_file(tmp_path):
    config = tmp_path / "run.json"
    config.write_text(json.dumps({"t_final": 1.5, "ranges": {"long_amp": [0.1, 0.2]}}))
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
    assert np.isfinite(run["heldout_after"]["heldout_loss"])
    saved = json.loads((tmp_path / "cma" / "config.json").read_text())
    assert saved["t_final"] == 2.5  # the command line overrides the file
    assert saved["ranges"]["long_amp"] == [0.1, 0.2] and saved["ranges"]["t_on"] == [1.0, 4.0]


def test_forward_and_reverse_gradients_agree():
    scenarios = sample_scenarios(jax.random.PRNGKey(5), 2)
    theta = to_vector(Gains.paper())
    horizon, cost = Horizon(1e-3, 2.5), CostConfig(error_start=1.0)
    (v_rev, _), g_rev = jax.jit(loss_and_grad(cost, horizon, "rev"))(theta, scenarios)
    (v_fwd, _), g_fwd = jax.jit(loss_and_grad(cost, horizon, "fwd"))(theta, scenarios)
    np.testing.assert_allclose(v_fwd, v_rev, rtol=1e-12)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-8, atol=1e-12)
    assert np.all(np.isfinite(g_rev)) and np.abs(g_rev).max() > 0


def test_config_file_sets_defaults_that_flags_override(tmp_path):
    config = tmp_path / "run.json"
    config.write_text(json.dumps({"t_final": 20.0, "batch_size": 16, "ranges": {"t_on": [1, 8]}}))
    args = optimize.parse_args(["--config", str(config), "--batch-size", "4"])
    assert args.t_final == 20.0 and args.batch_size == 4 and args.iterations == 40
    config.write_text(json.dumps({"out": str(tmp_path / "old-run")}))
    assert optimize.parse_args(["--config", str(config)]).out is None  # never reuse a run's dir
    config.write_text(json.dumps({"t_final": 20.0, "batch_size": 16, "ranges": {"t_on": [1, 8]}}))
    args = optimize.parse_args(["--config", str(config), "--batch-size", "4"])
    assert args.ranges["t_on"] == [1.0, 8.0] and args.ranges["long_amp"] == [0.5, 2.0]


def _write(path, text):
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("make_args", "message"),
    [
        (lambda d: ["--init-gains", str(d / "missing.json")], "--init-gains .*missing.json"),
        (lambda d: ["--init-gains", _write(d / "g.json", '{"lam": [2')], "not valid JSON"),
        (lambda d: ["--resume", "--out", str(d)], "holds no run"),
        (lambda d: ["--out", _write(d / "file", "") + "/sub"], "cannot create"),
        (lambda d: ["--effort-weight", "nan"], "--effort-weight must be finite"),
        (lambda d: ["--lr", "inf"], "--lr must be finite"),
        (lambda d: ["--iterations", "0"], "--iterations must be"),
        (lambda d: ["--resume"], "--resume needs --out"),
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
