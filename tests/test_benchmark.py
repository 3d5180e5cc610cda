"""`python -m experiments.benchmark --quick` runs, writes every field, and its baselines agree."""

import importlib.util
import json
import os
import subprocess
import sys

import pytest

FIELDS = {
    "forward": ["dtype", "batch", "seconds", "compile_s", "steps_per_s", "diverged"],
    "gradient": [
        "batch",
        "forward_s",
        "reverse_s",
        "reverse_ratio",
        "reverse_compile_s",
        "reverse_peak_bytes_xla",
        "reverse_vs_forward_mode_max_rel",
        "forward_mode_s",
        "forward_mode_ratio",
        "forward_mode_compile_s",
        "float32_loss_rel_diff",
        "float32_grad_rel_diff",
    ],
    "numpy": ["batch", "steps_per_s", "jax_over_numpy", "max_rel_diff_vs_jax", "agrees"],
    "numba": [
        "batch",
        "steps_per_s",
        "jax_over_numba",
        "compile_s",
        "max_rel_diff_vs_jax",
        "agrees",
        "compared",
    ],
    "numba_lean": [
        "batch",
        "steps_per_s",
        "jax_over_numba_lean",
        "compile_s",
        "max_rel_diff_vs_jax",
        "agrees",
        "compared",
    ],
    "solve_ivp": [
        "rtol",
        "paper_error_rel_to_fine",
        "simulated_s_per_wall_s",
        "jax_batch1_simulated_s_per_wall_s",
        "jax_over_solve_ivp",
        "max_rel_diff_vs_fine_jax",
    ],
    "flops": [
        "per_step_per_scenario",
        "transcendentals_per_step_per_scenario",
        "float64_flop_per_s",
        "derivation",
        "fraction_of_peak",
    ],
    "devices": ["one_device_steps_per_s", "all_devices_steps_per_s", "speedup"],
    "roofline": [
        "sin_ns",
        "xla_sin_ns",
        "fma_ns",
        "method",
        "step_sin_bound_ns",
        "step_fma_bound_ns",
        "jax_step_ns_per_core",
    ],
}


@pytest.mark.slow
def test_quick_benchmark_fields_and_agreement(tmp_path):
    numba_installed = importlib.util.find_spec("numba") is not None
    out = tmp_path / "bench.json"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.benchmark", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "JAX / NumPy" in proc.stdout
    result = json.loads(out.read_text())
    if not numba_installed:  # the table says so, the JSON says how to install it
        assert all("pip install" in result[k]["missing"] for k in ("numba", "numba_lean"))
        assert "Numba baseline (lean) left out" in proc.stdout
    for section, fields in FIELDS.items():
        if section.startswith("numba") and not numba_installed:
            continue
        rows = result[section] if isinstance(result[section], list) else [result[section]]
        for row in rows:
            assert set(fields) <= set(row), (section, set(fields) - set(row))
    assert {r["dtype"] for r in result["forward"]} == {"float64", "float32"}
    assert all(r["diverged"] == 0 for r in result["forward"])
    # baselines do equal work: same numbers as the JAX rollout
    assert all(r["agrees"] for r in result["numpy"]), result["numpy"]
    if numba_installed:
        assert "JAX / Numba full" in proc.stdout and "JAX / Numba lean" in proc.stdout
        batches = [r["batch"] for r in result["forward"] if r["dtype"] == "float64"]
        for form in ("numba", "numba_lean"):
            assert [r["batch"] for r in result[form]] == batches
            assert all(r["agrees"] for r in result[form]), result[form]
    ivp = result["solve_ivp"]
    assert ivp["rtol"] is not None and ivp["paper_error_rel_to_fine"] < 1e-4
    assert ivp["jax_paper_error_rel_to_fine_at_dt"] < 1e-4
    assert ivp["max_rel_diff_vs_fine_jax"] < 1e-3
    assert result["gradient_part_loops"] == {"skipped": "measured in the full run only"}
    assert "[per-op loops] gradients: measured in the full run only" in proc.stdout
    assert result["grad_mode_rule"] == {"skipped": "measured in the full run only"}
    assert "gradient mode by parameter count: measured in the full run only" in proc.stdout
    grads = result["gradient"]
    assert grads["reverse_vs_forward_mode_max_rel"] < 1e-8
    assert grads["float32_loss_rel_diff"] < 1e-3
    assert result["flops"]["per_step_per_scenario"] > 100


@pytest.mark.slow
def test_plant_cost_quick_measures_every_variant(tmp_path):
    from experiments import plant_cost

    out = tmp_path / "cost.json"
    result = plant_cost.main(["--quick", "--out", str(out)])
    assert json.loads(out.read_text()) == result
    assert list(result["variants"]) == list(plant_cost.VARIANTS)
    reference = result["variants"]["paper"]
    assert reference["forward_ratio"] == 1.0 and reference["gradient_ratio"] == 1.0
    for row in result["variants"].values():
        assert row["forward_s"] > 0 and row["gradient_s"] > 0
