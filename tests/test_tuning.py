"""Smoke tests of `python -m tuning.optimize` at tiny sizes."""

import csv
import json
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
    for option in ("--method", "--effort-weight", "--grad-mode", "--resume", "--out"):
        assert option in proc.stdout


def test_tiny_gradient_run_lowers_loss_and_writes_everything(tmp_path):
    out = tmp_path / "run"
    result = optimize.main([*TINY[:-1], "--iterations", "4", "--fixed-batch", "--out", str(out)])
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


def test_cmaes_smoke(tmp_path):
    result = optimize.main(
        [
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


def test_forward_and_reverse_gradients_agree():
    scenarios = sample_scenarios(jax.random.PRNGKey(5), 2)
    theta = to_vector(Gains.paper())
    horizon, cost = Horizon(1e-3, 2.5), CostConfig(error_start=1.0)
    (v_rev, _), g_rev = jax.jit(loss_and_grad(cost, horizon, "rev"))(theta, scenarios)
    (v_fwd, _), g_fwd = jax.jit(loss_and_grad(cost, horizon, "fwd"))(theta, scenarios)
    np.testing.assert_allclose(v_fwd, v_rev, rtol=1e-12)
    np.testing.assert_allclose(g_fwd, g_rev, rtol=1e-8, atol=1e-12)
    assert np.all(np.isfinite(g_rev)) and np.abs(g_rev).max() > 0


def test_bad_arguments_are_refused():
    with pytest.raises(SystemExit):
        optimize.main(["--iterations", "0"])
    with pytest.raises(SystemExit):
        optimize.main(["--resume"])
