"""Speed of the simulator and its gradients, side by side with NumPy, Numba and solve_ivp.

    python -m experiments.benchmark            # the full run (the paper's 20 s), ~20 min on 2 cores
    python -m experiments.benchmark --quick    # 1 s horizons, small batches: mostly compilation
    python -m experiments.benchmark --out bench.json
    (scipy comes with the test extras: pip install -e ".[test]"; numba with
    pip install -e ".[bench]", and the table says when it is missing)

One command measures, on this machine, with `wmrjax._infra.devices.configure_cpu()`
applied (every core a device, whole rollout loops compiled as one kernel):
forward throughput of `tracking_cost_batch` in scenario-steps/s (RK4 steps ×
scenarios; best of 3 runs after compiling) at several batch sizes in float64
and float32; the reverse- and forward-mode gradient of the batch-mean loss
w.r.t. the gains (time, ratio to the forward pass, XLA's memory estimate);
compile times; the baselines on the same model and scenarios: the hand-written
NumPy model of
`experiments.numpy_model` (batch vectorised, a Python loop over RK4 steps), the
same loop compiled by Numba in `experiments.numba_model` (scalar code, the
scenarios across the cores; at every batch size, best of 3 after a first call
that compiles) and `scipy.integrate.solve_ivp` (DOP853) per scenario at matched
accuracy, each checked against the JAX costs; the FLOP and transcendental counts
of one RK4 step (XLA cost analysis) against the machine's peak; a roofline:
the measured cost, on one core, of one float64 sin and of one FMA per array
element (`_roofline`), and what they make of one RK4 step's counts; and the
speed-up from the second core (a subprocess with one device). It prints a
table and writes JSON.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

from wmrjax._infra.devices import configure_cpu

ACCURACY = 1e-4  # relative error of ∫‖e‖²dt on paper_scenario() against the fine reference
AGREEMENT = 1e-8  # max relative difference baseline vs JAX (float64, same RK4 steps)
FMA_UNITS = 2  # 512-bit FMA units per core of a Xeon Scalable (an assumption; see the peak)
REPEATS = 3  # timed runs of a forward pass or a baseline rollout; the best counts
ROOFLINE_ELEMENTS = 2**20  # float64 elements per pass of the roofline kernels (8 MB)
FMA_CHAIN = 64  # dependent FMAs per element in the roofline's FMA kernel

SIZES = {
    "full": dict(t_final=20.0, batches=(1, 64, 1024, 4096), grad_batch=1024, ivp_batch=2),
    "quick": dict(t_final=1.0, batches=(1, 1024), grad_batch=8, ivp_batch=1),
}


def _best_of(repeats: int, fn, *args):
    """(best seconds of `repeats` calls, the last result)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - start)
    return best, out


def _timed(fn, *args, compiled_out=None, repeats=1):
    """(compile seconds, run seconds, result): compiled ahead of time, then the best of
    `repeats` runs.

    compiled_out: a list that receives the compiled function, for its memory analysis.
    """
    import jax

    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    if compiled_out is not None:
        compiled_out.append(compiled)
    run_s, out = _best_of(repeats, lambda: jax.block_until_ready(compiled(*args)))
    return compile_s, run_s, out


def _forward(w, jax, gains, scenarios, t_final, dt):
    return _timed(
        lambda g, s: w.tracking_cost_batch(g, s, t_final=t_final, dt=dt),
        gains,
        scenarios,
        repeats=REPEATS,
    )


def _cast(jax, tree, dtype):
    return jax.tree.map(lambda x: x.astype(dtype), tree)


def _peak_flops() -> dict:
    cores = os.cpu_count() or 1
    ghz = None
    try:
        with open("/proc/cpuinfo") as f:
            ghz = next(float(line.split(":")[1]) for line in f if "cpu MHz" in line) / 1e3
    except (OSError, StopIteration, ValueError):
        ghz = float("nan")
    with open("/proc/cpuinfo") as f:
        info = f.read()
    lanes64 = 8 if "avx512f" in info else 4 if "avx2" in info else 2
    peak = cores * ghz * 1e9 * lanes64 * 2 * FMA_UNITS
    return {
        "float64_flop_per_s": peak,
        "derivation": (
            f"{cores} cores × {ghz:.2f} GHz × {lanes64} float64 lanes × 2 (FMA) × "
            f"{FMA_UNITS} FMA units = {peak / 1e9:.0f} GFLOP/s (float32: twice)"
        ),
    }


def _step_cost(w, jax, jnp, gains, scenario, dt) -> dict:
    """XLA's counts for one RK4 step of the closed loop, one scenario: "flops" and
    "transcendentals" (sin, cos, sqrt, rsqrt, ... evaluations).

    Four times the counts of one evaluation of the closed loop at a node, its time
    signals given: XLA counts a loop's body once, and a step is a scan over its four
    stages. Left out: the angle additions that advance the signals (about 90 FLOP per
    step), the divergence check and the bookkeeping between steps.
    """
    from wmrjax.model.signals import signals_at
    from wmrjax.sim.rollout import LoopState, closed_loop

    field = closed_loop(w.Robust(), w.PaperPlant(), w.HardSaturation())
    zero = jnp.zeros(())
    y0 = LoopState(scenario.pose0, jnp.zeros(2), w.AdaptiveGains.zeros(), zero, zero, zero)

    def stage(y, u):
        return field(u, y, (gains, scenario, w.CostConfig()))[0]

    args = (y0, signals_at(scenario, jnp.asarray(100 * dt)))
    cost = jax.jit(stage).lower(*args).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {k: 4 * float(cost[k]) for k in ("flops", "transcendentals")}


def _roofline() -> dict:
    """The measured cost, on one core, of one float64 sin and of one FMA per array element.

    sin: y[i] = sin(x[i]) over ROOFLINE_ELEMENTS arguments uniform in [0, 40) rad (the
    model's phases over 20 s). FMA: a[i] = a[i]·b + c, FMA_CHAIN times per element (a
    dependent chain per element, independent across elements), divided by FMA_CHAIN.
    Best of 5 passes each. With Numba: compiled loops (sin from libm, as in the Numba
    baseline; the FMA loop contracted and vectorised by LLVM). Without it: NumPy ufuncs
    (np.sin; a multiply and an add pass per FMA, memory bound: an upper bound).
    """
    import numpy as np

    from experiments import numba_model

    rng = np.random.default_rng(0)
    x = rng.uniform(0.0, 40.0, ROOFLINE_ELEMENTS)
    y, a = np.empty_like(x), np.ones_like(x)
    if numba_model.available():
        sines, fmas, method = _numba_roofline_kernels()
        sines(x, y)  # compiles
        fmas(a, 0.5, 0.5)
    else:
        method = "numpy: np.sin; np.multiply then np.add per FMA (memory bound)"

        def sines(x, y):
            np.sin(x, out=y)

        def fmas(a, b, c):
            for _ in range(FMA_CHAIN):
                np.multiply(a, b, out=a)
                np.add(a, c, out=a)

    sin_s, _ = _best_of(5, sines, x, y)
    fma_s, _ = _best_of(5, fmas, a, 0.5, 0.5)
    xla_s, _ = _best_of(5, _xla_sine_pass(x))
    return {
        "sin_ns": sin_s / ROOFLINE_ELEMENTS * 1e9,
        "xla_sin_ns": xla_s / ROOFLINE_ELEMENTS * 1e9,
        "fma_ns": fma_s / (ROOFLINE_ELEMENTS * FMA_CHAIN) * 1e9,
        "method": f"{method}; {ROOFLINE_ELEMENTS} elements, one core, best of 5",
    }


def _xla_sine_pass(x):
    """A function that runs XLA's float64 sin over x once, on the first device (compiled)."""
    import jax
    import jax.numpy as jnp

    on_device = jax.device_put(x, jax.devices()[0])
    sine = jax.jit(jnp.sin)
    sine(on_device).block_until_ready()
    return lambda: sine(on_device).block_until_ready()


def _numba_roofline_kernels():
    """(sin kernel, FMA kernel, method): single-threaded Numba loops for `_roofline`."""
    import math

    import numba

    @numba.njit(fastmath=False)
    def sines(x, y):
        for i in range(x.size):
            y[i] = math.sin(x[i])

    @numba.njit(fastmath={"contract"})  # a·b + c fused into one FMA
    def fmas(a, b, c):
        for i in range(a.size):
            v = a[i]
            for _ in range(FMA_CHAIN):
                v = v * b + c
            a[i] = v

    return sines, fmas, "numba: math.sin (libm); a·b + c contracted to FMA"


def _solve_ivp_rate(nm, p, gains, t_final, rtol):
    """(simulated s per wall s, final states (9, n)) of DOP853 per scenario."""
    import numpy as np
    from scipy.integrate import solve_ivp

    n = p["pose0"].shape[0]
    finals, start = [], time.perf_counter()
    for i in range(n):
        one = {k: v[i : i + 1] for k, v in p.items()}
        sol = solve_ivp(
            lambda t, y, one=one: nm.derivative(t, y[:, None], one, gains)[:, 0],
            (0.0, t_final),
            nm.initial_state(one)[:, 0],
            method="DOP853",
            rtol=rtol,
            atol=rtol * 1e-2,
        )
        finals.append(sol.y[:, -1])
    wall = time.perf_counter() - start
    return n * t_final / wall, np.stack(finals, axis=1)


def _agreement(final, costs) -> tuple[float, int]:
    """(max relative difference of a baseline's ∫‖e‖², ∫‖τ‖² (final[7:9]) from the JAX
    costs, how many rollouts compared): the healthy ones, as JAX freezes a diverged
    rollout and the baselines do not."""
    import numpy as np

    ref = np.stack([np.asarray(costs.error), np.asarray(costs.torque)])
    healthy = ~np.asarray(costs.diverged)
    diff = np.abs(final[7:9] - ref)[:, healthy] / np.abs(ref)[:, healthy]
    return float(np.max(diff)), int(healthy.sum())


def _baseline_row(name, batch, steps, wall, final, costs, jax_rate) -> dict:
    """A baseline's row: `steps` scenario-steps in `wall` s, against JAX's float64 rate."""
    agree, compared = _agreement(final, costs)
    return {
        "batch": batch,
        "steps_per_s": steps / wall,
        f"jax_over_{name}": jax_rate * wall / steps,
        "compared": compared,
        "max_rel_diff_vs_jax": agree,
        "agrees": agree < AGREEMENT,
    }


def _numba_rollout(nb, table, gains, dt, n_steps) -> tuple[float, float, object]:
    """(first call s, best of REPEATS s, final state) of the Numba baseline.

    The first call takes one RK4 step: on the first batch it compiles the kernel (or
    loads it from Numba's on-disk cache), later it costs next to nothing.
    """
    start = time.perf_counter()
    nb.rollout(table, gains, dt, 1)
    first_s = time.perf_counter() - start
    wall, final = _best_of(REPEATS, nb.rollout, table, gains, dt, n_steps)
    return first_s, wall, final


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


def _forward_one_device(size: str) -> dict:
    """Forward float64 steps/s at batch 1024 with one CPU device (the second core idle)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import wmrjax as w

    t_final = SIZES[size]["t_final"]
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), 1024)
    _, run_s, _ = _forward(w, jax, w.Gains.paper(), scenarios, t_final, 1e-3)
    return {"steps_per_s": 1024 * round(t_final / 1e-3) / run_s}


def _gradients(size: str) -> dict:
    """Forward- and reverse-mode gradients of the batch-mean loss, against the forward pass."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import wmrjax as w

    t_final, batch = SIZES[size]["t_final"], SIZES[size]["grad_batch"]
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), batch)
    space = w.gain_space()
    theta = space.to_vector(w.Gains.paper())

    def mean_loss(v, s):
        return jnp.mean(w.tracking_cost_batch(space.to_params(v), s, t_final=t_final).loss)

    f_compile, f_run, loss64 = _timed(mean_loss, theta, scenarios)
    j_compile, j_run, grad_fwd = _timed(jax.jacfwd(mean_loss), theta, scenarios)
    out = {
        "batch": batch,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "forward_s": f_run,
        "forward_compile_s": f_compile,
        "forward_mode_s": j_run,
        "forward_mode_ratio": j_run / f_run,
        "forward_mode_compile_s": j_compile,
    }
    compiled = []
    r_compile, r_run, grad_rev = _timed(
        jax.grad(mean_loss), theta, scenarios, compiled_out=compiled
    )
    memory = compiled[0].memory_analysis()
    theta32, s32 = _cast(jax, theta, "float32"), _cast(jax, scenarios, "float32")
    loss32, grad32 = jax.jit(jax.value_and_grad(mean_loss))(theta32, s32)
    loss64, loss32, grad32 = float(loss64), float(loss32), np.asarray(grad32, float)
    out |= {
        "reverse_s": r_run,
        "reverse_ratio": r_run / f_run,
        "reverse_compile_s": r_compile,
        "reverse_peak_bytes_xla": int(
            memory.temp_size_in_bytes + memory.argument_size_in_bytes + memory.output_size_in_bytes
        ),
        "reverse_vs_forward_mode_max_rel": float(
            np.max(np.abs(np.asarray(grad_rev) - grad_fwd) / np.abs(grad_fwd))
        ),
        "float32_loss_rel_diff": abs(loss32 - loss64) / abs(loss64),
        "float32_grad_rel_diff": float(
            np.max(np.abs(grad32 - np.asarray(grad_rev)) / np.abs(np.asarray(grad_rev)))
        ),
    }
    return out


def run(size: str) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    import wmrjax as w
    from experiments import numba_model as nb
    from experiments import numpy_model as nm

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

    forward, costs64 = [], {}  # costs64: the float64 costs by batch, the baselines' reference
    for dtype in ("float64", "float32"):
        for batch in cfg["batches"]:
            scenarios = _cast(jax, w.sample_scenarios(key, batch), dtype)
            compile_s, run_s, costs = _forward(
                w, jax, _cast(jax, gains, dtype), scenarios, t_final, dt
            )
            forward.append(
                {
                    "dtype": dtype,
                    "batch": batch,
                    "seconds": run_s,
                    "compile_s": compile_s,
                    "steps_per_s": batch * n_steps / run_s,
                    "diverged": int(np.sum(costs.diverged)),
                }
            )
            if dtype == "float64":
                costs64[batch] = costs
            print(f"forward {dtype} batch {batch}: {forward[-1]['steps_per_s']:.3g} steps/s")
    result["forward"] = forward

    def jax_rate(batch):
        return next(
            r["steps_per_s"] for r in forward if r["dtype"] == "float64" and r["batch"] == batch
        )

    result["gradient"] = _gradients(size)
    print("gradient, whole loops:", result["gradient"])
    result["gradient_part_loops"] = _section_in_subprocess("gradients-part-loops", size)
    print("gradient, one dispatch per operation:", result["gradient_part_loops"])

    # NumPy baseline, same model and scenarios
    numpy_rows = []
    for batch in (1, 1024):
        p = nm.scenario_arrays(w.sample_scenarios(key, batch))
        start = time.perf_counter()
        final = nm.rollout(p, flat_gains, dt, n_steps)
        wall = time.perf_counter() - start
        numpy_rows.append(
            _baseline_row(
                "numpy", batch, batch * n_steps, wall, final, costs64[batch], jax_rate(batch)
            )
        )
        print(f"numpy batch {batch}: {numpy_rows[-1]}")
    result["numpy"] = numpy_rows

    # Numba baseline: the NumPy model's loop compiled, same scenarios, every batch size
    if nb.available():
        numba_rows = []
        for batch in cfg["batches"]:
            table = nb.parameter_table(nm.scenario_arrays(w.sample_scenarios(key, batch)))
            first_s, wall, final = _numba_rollout(nb, table, flat_gains, dt, n_steps)
            row = _baseline_row(
                "numba", batch, batch * n_steps, wall, final, costs64[batch], jax_rate(batch)
            )
            numba_rows.append(row | {"compile_s": first_s})
            print(f"numba batch {batch}: {numba_rows[-1]}")
        result["numba"] = numba_rows
    else:
        result["numba"] = {"missing": f"numba is not installed: {nb.INSTALL}"}

    # solve_ivp at matched accuracy on the paper scenario
    paper = w.paper_scenario()
    fine = float(w.tracking_cost(gains, paper, t_final=t_final, dt=dt / 8).error)
    coarse = float(w.tracking_cost(gains, paper, t_final=t_final, dt=dt).error)
    p_paper = nm.scenario_arrays(w.stack_scenarios([paper]))
    rtol, ivp_error = None, None
    for candidate in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
        _, final = _solve_ivp_rate(nm, p_paper, flat_gains, t_final, candidate)
        ivp_error = abs(final[7, 0] - fine) / fine
        if ivp_error < ACCURACY:
            rtol = candidate
            break
    sc = w.sample_scenarios(key, cfg["ivp_batch"])
    ivp_rate, ivp_final = _solve_ivp_rate(nm, nm.scenario_arrays(sc), flat_gains, t_final, rtol)
    ivp_ref = np.asarray(w.tracking_cost_batch(gains, sc, t_final=t_final, dt=dt / 8).error)
    one = next(r for r in forward if r["dtype"] == "float64" and r["batch"] == 1)
    jax_sim_rate = t_final / one["seconds"]
    result["solve_ivp"] = {
        "method": "DOP853",
        "rtol": rtol,
        "paper_error_rel_to_fine": ivp_error,
        "jax_paper_error_rel_to_fine_at_dt": abs(coarse - fine) / fine,
        "batch": cfg["ivp_batch"],
        "simulated_s_per_wall_s": ivp_rate,
        "jax_batch1_simulated_s_per_wall_s": jax_sim_rate,
        "jax_over_solve_ivp": jax_sim_rate / ivp_rate,
        "max_rel_diff_vs_fine_jax": float(np.max(np.abs(ivp_final[7] - ivp_ref) / ivp_ref)),
    }
    print("solve_ivp:", result["solve_ivp"])

    peak = _peak_flops()
    step_cost = _step_cost(w, jax, jnp, gains, paper, dt)
    flops = step_cost["flops"]
    best_rate = max(r["steps_per_s"] for r in forward if r["dtype"] == "float64")
    result["flops"] = {
        "per_step_per_scenario": flops,
        "transcendentals_per_step_per_scenario": step_cost["transcendentals"],
        **peak,
        "best_float64_achieved_flop_per_s": flops * best_rate,
        "fraction_of_peak": flops * best_rate / peak["float64_flop_per_s"],
    }
    roofline = _roofline()
    cores = os.cpu_count() or 1
    # one RK4 step, one scenario, one core: bound by its transcendentals (each counted as
    # one XLA sin: an upper bound, sqrt is cheaper) or by its arithmetic (flops/2 FMAs)
    roofline |= {
        "step_sin_bound_ns": step_cost["transcendentals"] * roofline["xla_sin_ns"],
        "step_fma_bound_ns": flops / 2 * roofline["fma_ns"],
        "jax_step_ns_per_core": cores / best_rate * 1e9,
    }
    if nb.available():
        best_numba = max(r["steps_per_s"] for r in result["numba"])
        roofline["numba_step_ns_per_core"] = cores / best_numba * 1e9
    result["roofline"] = roofline
    print("roofline:", roofline)
    batch = 1024
    one_device = _section_in_subprocess("forward-one-device", size)["steps_per_s"]
    all_devices = next(
        r["steps_per_s"] for r in forward if r["dtype"] == "float64" and r["batch"] == batch
    )
    result["devices"] = {
        "batch": batch,
        "one_device_steps_per_s": one_device,
        "all_devices_steps_per_s": all_devices,
        "speedup": all_devices / one_device,
    }
    return result


SECTIONS = {  # name: (configure_cpu arguments, function of the size)
    "forward-one-device": (dict(host_devices=1), _forward_one_device),
    # the same gradients without the whole-loop flag: which setting each transformation wants
    "gradients-part-loops": (dict(whole_loops=False), _gradients),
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
    if "missing" in result["numba"]:
        lines.append(f"Numba baseline left out: {result['numba']['missing']}")
    else:
        row(
            "Numba compile (or cache load), first call (s)",
            f"{result['numba'][0]['compile_s']:.1f}",
        )
        for r in result["numba"]:
            row(f"Numba float64 batch {r['batch']} (steps/s)", f"{r['steps_per_s']:.3g}")
            row(f"  JAX / Numba at batch {r['batch']}", f"{r['jax_over_numba']:.1f}×")
    ivp = result["solve_ivp"]
    row(f"solve_ivp DOP853 rtol {ivp['rtol']} (sim s / s)", f"{ivp['simulated_s_per_wall_s']:.3g}")
    row("JAX batch 1 (sim s / s)", f"{ivp['jax_batch1_simulated_s_per_wall_s']:.3g}")
    row("  JAX / solve_ivp", f"{ivp['jax_over_solve_ivp']:.0f}×")
    for key, label in (("gradient", "whole loops"), ("gradient_part_loops", "per-op loops")):
        g = result[key]
        row(f"[{label}] forward batch {g['batch']} (s)", f"{g['forward_s']:.2f}")
        if "reverse_s" in g:
            row(f"[{label}] reverse gradient (s)", f"{g['reverse_s']:.2f}")
            row("  / forward", f"{g['reverse_ratio']:.2f}×")
            row("  XLA memory estimate (GB)", f"{g['reverse_peak_bytes_xla'] / 1e9:.2f}")
            row("  compile (s)", f"{g['reverse_compile_s']:.1f}")
        row(f"[{label}] forward-mode gradient, 8 tangents (s)", f"{g['forward_mode_s']:.2f}")
        row("  / forward", f"{g['forward_mode_ratio']:.2f}×")
        row("  compile (s)", f"{g['forward_mode_compile_s']:.1f}")
    g = result["gradient_part_loops"]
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
    if "numba_step_ns_per_core" in rf:
        row("per RK4 step, Numba best (ns per core)", f"{rf['numba_step_ns_per_core']:.0f}")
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
        help="1 s horizons, batches 1 and 1024: a smoke run, mostly compilation",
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
