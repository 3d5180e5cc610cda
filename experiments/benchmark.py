"""Speed of the simulator and its gradients, side by side with NumPy, Numba and solve_ivp.

    python -m experiments.benchmark            # the full run (the paper's 20 s), ~20 min on 2 cores
    python -m experiments.benchmark --quick    # 1 s horizons, small batches, whole loops only
    python -m experiments.benchmark --out bench.json
    (scipy comes with the test extras: pip install -e ".[test]"; numba with
    pip install -e ".[bench]", and the table says when it is missing)

One command measures, on this machine, with `wmrjax._infra.devices.configure_cpu()`
applied (every core a device, whole rollout loops compiled as one kernel):
forward throughput of `tracking_cost_batch` in scenario-steps/s (RK4 steps ×
scenarios; best of 3 runs after compiling) at several batch sizes in float64
and float32; the reverse- and forward-mode gradient of the batch-mean loss
w.r.t. the gains (time, ratio to the forward pass, XLA's memory estimate);
forward against reverse mode by parameter count, where `--grad-mode auto`'s
rule comes from (`experiments.bench.gradients.mode_rule`, full run only);
compile times; the baselines on the same model and scenarios: the hand-written
NumPy model of `experiments.numpy_model` (batch vectorised, a Python loop over
RK4 steps), the same loop compiled by Numba in `experiments.numba_model`
(scalar code, the scenarios across the cores) in its full form (a direct port
of the model) and its lean one (the robots' constants once per scenario, the
sinusoids by angle addition, as wmrjax computes them; each at every batch size,
best of 3 after a first call that compiles), and `scipy.integrate.solve_ivp`
(DOP853) per scenario at matched accuracy, each checked against the JAX costs;
the FLOP and transcendental counts of one RK4 step (XLA cost analysis) against
the machine's peak; a roofline: the measured cost, on one core, of one float64
sin and of one FMA per array element (`experiments.bench.roofline`), and what
they make of one RK4 step's counts; and the speed-up from the second core (a
subprocess with one device). It prints a table and writes JSON.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from experiments.bench.baselines import numba_key, numba_rows, numpy_rows, solve_ivp_result
from experiments.bench.forward import float64_rate, forward_one_device, forward_rows
from experiments.bench.gradients import gradients, mode_rule
from experiments.bench.roofline import flops_result, roofline_result
from experiments.bench.timing import SIZES
from wmrjax._infra.devices import configure_cpu


def _section_in_subprocess(section: str, size: str) -> dict:
    """Run one section of this benchmark in a fresh process (XLA flags are per process)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    command = [sys.executable, "-m", "experiments.benchmark", "--section", section]
    out = subprocess.run(
        [*command, *(["--quick"] if size == "quick" else [])],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(size: str) -> dict:
    """Every section of the benchmark at `size` ("full" or "quick"), in the order they run
    (each printed as it is measured): what `main` writes as JSON."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import wmrjax as w
    from experiments import numba_model as nb

    cfg = SIZES[size]
    t_final, dt = cfg["t_final"], 1e-3
    n_steps = round(t_final / dt)
    gains = w.Gains.paper()
    flat_gains = np.concatenate([np.ravel(x) for x in gains])
    key = jax.random.PRNGKey(0)
    result = {
        "size": size,
        "t_final_s": t_final,
        "dt_s": dt,
        "machine": {
            "processor": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "devices": [str(d) for d in jax.devices()],
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        },
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "numba": nb.numba.__version__ if nb.available() else None,
        },
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    # costs64: the float64 costs by batch, the baselines' reference
    forward, costs64 = forward_rows(gains, key, cfg["batches"], t_final, dt)
    result["forward"] = forward
    result["gradient"] = gradients(size)
    print("gradient, whole loops:", result["gradient"])
    if size == "full":  # the quick run's short rollouts would time dispatch, not the loops
        result["gradient_part_loops"] = _section_in_subprocess("gradients-part-loops", size)
    else:
        result["gradient_part_loops"] = {"skipped": "measured in the full run only"}
    print("gradient, one dispatch per operation:", result["gradient_part_loops"])
    result["grad_mode_rule"] = mode_rule(size)
    result["numpy"] = numpy_rows(key, flat_gains, dt, n_steps, costs64, forward)
    for lean in (False, True):
        result[numba_key(lean)] = numba_rows(
            key, cfg["batches"], flat_gains, dt, n_steps, costs64, forward, lean
        )
    result["solve_ivp"] = solve_ivp_result(
        key, gains, flat_gains, t_final, dt, cfg["ivp_batch"], forward
    )
    print("solve_ivp:", result["solve_ivp"])
    result["flops"], cost = flops_result(gains, w.paper_scenario(), dt, forward)
    numba_forms = [result[numba_key(lean)] for lean in (False, True)]  # a dict where missing
    numba_forms = [r for rows in numba_forms if isinstance(rows, list) for r in rows]
    result["roofline"] = roofline_result(cost, forward, numba_forms)
    print("roofline:", result["roofline"])
    batch = 1024
    one_device = _section_in_subprocess("forward-one-device", size)["steps_per_s"]
    all_devices = float64_rate(forward, batch)
    result["devices"] = {
        "batch": batch,
        "one_device_steps_per_s": one_device,
        "all_devices_steps_per_s": all_devices,
        "speedup": all_devices / one_device,
    }
    return result


SECTIONS = {  # name: (configure_cpu arguments, function of the size)
    "forward-one-device": (dict(host_devices=1), forward_one_device),
    # the same gradients without the whole-loop flag: which setting each transformation wants
    "gradients-part-loops": (dict(whole_loops=False), gradients),
}


def table(result: dict) -> str:
    """The benchmark as a plain-text table."""
    lines = [
        f"wmrjax benchmark ({result['size']}): {result['t_final_s']} s at dt = "
        f"{result['dt_s'] * 1e3:g} ms, {result['machine']['cores']} cores, "
        f"{len(result['machine']['devices'])} devices, jax {result['versions']['jax']}, "
        f"{result['date']}",
        "",
        f"{'what':<46} {'figure':>14}",
    ]

    def row(what, figure):
        lines.append(f"{what:<46} {figure:>14}")

    for r in result["forward"]:
        row(f"forward {r['dtype']} batch {r['batch']} (steps/s)", f"{r['steps_per_s']:.3g}")
    for r in result["numpy"]:
        row(f"NumPy float64 batch {r['batch']} (steps/s)", f"{r['steps_per_s']:.3g}")
        row(f"  JAX / NumPy at batch {r['batch']}", f"{r['jax_over_numpy']:.1f}×")
    for lean, form in ((False, "full"), (True, "lean")):
        key = numba_key(lean)
        if "missing" in result[key]:
            lines.append(f"Numba baseline ({form}) left out: {result[key]['missing']}")
            continue
        row(
            f"Numba {form}: compile (or cache load), first call (s)",
            f"{result[key][0]['compile_s']:.1f}",
        )
        for r in result[key]:
            row(f"Numba {form} float64 batch {r['batch']} (steps/s)", f"{r['steps_per_s']:.3g}")
            row(f"  JAX / Numba {form} at batch {r['batch']}", f"{r[f'jax_over_{key}']:.1f}×")
    ivp = result["solve_ivp"]
    row(f"solve_ivp DOP853 rtol {ivp['rtol']} (sim s / s)", f"{ivp['simulated_s_per_wall_s']:.3g}")
    row("JAX batch 1 (sim s / s)", f"{ivp['jax_batch1_simulated_s_per_wall_s']:.3g}")
    row("  JAX / solve_ivp", f"{ivp['jax_over_solve_ivp']:.0f}×")
    for key, label in (("gradient", "whole loops"), ("gradient_part_loops", "per-op loops")):
        g = result[key]
        if "skipped" in g:
            lines.append(f"[{label}] gradients: {g['skipped']}")
            continue
        row(f"[{label}] forward batch {g['batch']} (s)", f"{g['forward_s']:.2f}")
        if "reverse_s" in g:
            row(f"[{label}] reverse gradient (s)", f"{g['reverse_s']:.2f}")
            row("  / forward", f"{g['reverse_ratio']:.2f}×")
            row("  XLA memory estimate (GB)", f"{g['reverse_peak_bytes_xla'] / 1e9:.2f}")
            row("  compile (s)", f"{g['reverse_compile_s']:.1f}")
        row(f"[{label}] forward-mode gradient, 8 tangents (s)", f"{g['forward_mode_s']:.2f}")
        row("  / forward", f"{g['forward_mode_ratio']:.2f}×")
        row("  compile (s)", f"{g['forward_mode_compile_s']:.1f}")
    rule = result["grad_mode_rule"]
    if "skipped" in rule:
        lines.append(f"gradient mode by parameter count: {rule['skipped']}")
    else:
        for r in rule["rows"]:
            row(
                f"tuning s, fwd / rev, batch {r['batch']}, {r['n']} parameters",
                f"{r['fwd_tuning_s'] / r['rev_tuning_s']:.2f} ({r['rule']}"
                f"{'' if r['rule'] == r['faster'] else ', not the faster'})",
            )
        lines.append(
            f"  (tuning s: compile + {rule['iterations']} steps; the rule: fwd up to "
            f"{rule['forward_mode_max_params']} parameters)"
        )
    g = result["gradient"]
    f64 = [r for r in result["forward"] if r["dtype"] == "float64"]
    row(f"compile forward, float64 batch {f64[-1]['batch']} (s)", f"{f64[-1]['compile_s']:.1f}")
    row(
        "float32 vs float64: loss, gradient (rel)",
        f"{g['float32_loss_rel_diff']:.1e}, {g['float32_grad_rel_diff']:.1e}",
    )
    fl = result["flops"]
    row("FLOP per RK4 step (XLA cost analysis)", f"{fl['per_step_per_scenario']:.0f}")
    row("fraction of float64 peak", f"{100 * fl['fraction_of_peak']:.2f} %")
    rf = result["roofline"]
    row("transcendentals per RK4 step (XLA)", f"{fl['transcendentals_per_step_per_scenario']:.0f}")
    row("float64 sin, one core (ns per element)", f"{rf['sin_ns']:.2f}")
    row("float64 sin, XLA, one device (ns per element)", f"{rf['xla_sin_ns']:.2f}")
    row("float64 FMA, one core (ns per element)", f"{rf['fma_ns']:.3f}")
    row(
        "per RK4 step: XLA-sin-bound ns, FMA-bound ns",
        f"{rf['step_sin_bound_ns']:.0f}, {rf['step_fma_bound_ns']:.0f}",
    )
    row("per RK4 step, JAX float64 best (ns per core)", f"{rf['jax_step_ns_per_core']:.0f}")
    if "numba_best_step_ns_per_core" in rf:
        row("per RK4 step, Numba best (ns per core)", f"{rf['numba_best_step_ns_per_core']:.0f}")
    d = result["devices"]
    row(f"second core: all / one device, batch {d['batch']}", f"{d['speedup']:.2f}×")
    lines += ["", f"peak: {fl['derivation']}", f"roofline: {rf['method']}"]
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.benchmark",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="1 s horizons, batches 1 and 1024, the gradients with whole loops only (not "
        "per-op loops): a smoke run, mostly compilation",
    )
    parser.add_argument("--out", default=None, help="write the results as JSON to this file")
    parser.add_argument("--section", choices=sorted(SECTIONS), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    size = "quick" if args.quick else "full"
    if args.section:  # one part in its own process, with its own XLA flags
        configure, section = SECTIONS[args.section]
        configure_cpu(**configure)
        print(json.dumps(section(size)))
        return {}
    configure_cpu(strict=False)
    result = run(size)
    print()
    print(table(result))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
            f.write("\n")
    return result


if __name__ == "__main__":
    main()
