"""What the machine allows: the FLOP and transcendental counts of one RK4 step (XLA cost
analysis) against the machine's peak, and a roofline: the measured cost, on one core, of
one float64 sin and of one FMA per array element, and what they make of one step's counts."""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w
from experiments.bench.timing import best_of

FMA_UNITS = 2  # 512-bit FMA units per core of a Xeon Scalable (an assumption; see the peak)
ROOFLINE_ELEMENTS = 2**20  # float64 elements per pass of the roofline kernels (8 MB)
FMA_CHAIN = 64  # dependent FMAs per element in the roofline's FMA kernel


def peak_flops() -> dict:
    """The machine's float64 peak FLOP/s, and how it was derived."""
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


def step_cost(gains, scenario, dt) -> dict:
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


def roofline() -> dict:
    """The measured cost, on one core, of one float64 sin and of one FMA per array element.

    sin: y[i] = sin(x[i]) over ROOFLINE_ELEMENTS arguments uniform in [0, 40) rad (the
    model's phases over 20 s). FMA: a[i] = a[i]·b + c, FMA_CHAIN times per element (a
    dependent chain per element, independent across elements), divided by FMA_CHAIN.
    Best of 5 passes each. With Numba: compiled loops (sin from libm, as in the Numba
    baseline; the FMA loop contracted and vectorised by LLVM). Without it: NumPy ufuncs
    (np.sin; a multiply and an add pass per FMA, memory bound: an upper bound).
    """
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

    sin_s, _ = best_of(5, sines, x, y)
    fma_s, _ = best_of(5, fmas, a, 0.5, 0.5)
    xla_s, _ = best_of(5, _xla_sine_pass(x))
    return {
        "sin_ns": sin_s / ROOFLINE_ELEMENTS * 1e9,
        "xla_sin_ns": xla_s / ROOFLINE_ELEMENTS * 1e9,
        "fma_ns": fma_s / (ROOFLINE_ELEMENTS * FMA_CHAIN) * 1e9,
        "method": f"{method}; {ROOFLINE_ELEMENTS} elements, one core, best of 5",
    }


def _xla_sine_pass(x):
    """A function that runs XLA's float64 sin over x once, on the first device (compiled)."""
    on_device = jax.device_put(x, jax.devices()[0])
    sine = jax.jit(jnp.sin)
    sine(on_device).block_until_ready()
    return lambda: sine(on_device).block_until_ready()


def _numba_roofline_kernels():
    """(sin kernel, FMA kernel, method): single-threaded Numba loops for `roofline`."""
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


def flops_result(gains, scenario, dt, forward) -> tuple[dict, dict]:
    """(the "flops" section: one step's counts against the peak and the best float64
    forward rate of the `forward` rows; `step_cost`'s counts)."""
    peak = peak_flops()
    cost = step_cost(gains, scenario, dt)
    flops = cost["flops"]
    best_rate = max(r["steps_per_s"] for r in forward if r["dtype"] == "float64")
    return {
        "per_step_per_scenario": flops,
        "transcendentals_per_step_per_scenario": cost["transcendentals"],
        **peak,
        "best_float64_achieved_flop_per_s": flops * best_rate,
        "fraction_of_peak": flops * best_rate / peak["float64_flop_per_s"],
    }, cost


def roofline_result(cost, forward, numba: list) -> dict:
    """The "roofline" section: `roofline`, and one RK4 step's bounds from `step_cost`'s
    counts against the best float64 forward rate (and the best of the Numba rows, where
    there are any)."""
    measured = roofline()
    flops = cost["flops"]
    best_rate = max(r["steps_per_s"] for r in forward if r["dtype"] == "float64")
    cores = os.cpu_count() or 1
    # one RK4 step, one scenario, one core: bound by its transcendentals (each counted as
    # one XLA sin: an upper bound, sqrt is cheaper) or by its arithmetic (flops/2 FMAs)
    measured |= {
        "step_sin_bound_ns": cost["transcendentals"] * measured["xla_sin_ns"],
        "step_fma_bound_ns": flops / 2 * measured["fma_ns"],
        "jax_step_ns_per_core": cores / best_rate * 1e9,
    }
    if numba:
        best_numba = max(r["steps_per_s"] for r in numba)
        measured["numba_best_step_ns_per_core"] = cores / best_numba * 1e9
    return measured
