"""The baselines on the same model and scenarios, each checked against the JAX costs: the
hand-written NumPy model of `experiments.numpy_model` (batch vectorised, a Python loop over
RK4 steps), the same loop compiled by Numba in `experiments.numba_model` (scalar code, the
scenarios across the cores; its full form, a direct port, and its lean one, what a user
after speed writes) and `scipy.integrate.solve_ivp` (DOP853) per scenario at
matched accuracy."""

import time

import numpy as np

import wmrjax as w
from experiments import numpy_model as nm
from experiments.bench.forward import float64_rate
from experiments.bench.timing import REPEATS, best_of

ACCURACY = 1e-4  # relative error of ∫‖e‖²dt on paper_scenario() against the fine reference
AGREEMENT = 1e-8  # max relative difference baseline vs JAX (float64, same RK4 steps)
RTOLS = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9)  # solve_ivp's tolerances tried, until one is accurate


def solve_ivp_rate(p, gains, t_final, rtol):
    """(simulated s per wall s, final states (9, n)) of DOP853 per scenario."""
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


def agreement(final, costs) -> tuple[float, int]:
    """(max relative difference of a baseline's ∫‖e‖², ∫‖τ‖² (final[7:9]) from the JAX
    costs, how many rollouts compared): the healthy ones, as JAX freezes a diverged
    rollout and the baselines do not."""
    ref = np.stack([np.asarray(costs.error), np.asarray(costs.torque)])
    healthy = ~np.asarray(costs.diverged)
    diff = np.abs(final[7:9] - ref)[:, healthy] / np.abs(ref)[:, healthy]
    return float(np.max(diff)), int(healthy.sum())


def baseline_row(name, batch, steps, wall, final, costs, jax_rate) -> dict:
    """A baseline's row: `steps` scenario-steps in `wall` s, against JAX's float64 rate."""
    agree, compared = agreement(final, costs)
    return {
        "batch": batch,
        "steps_per_s": steps / wall,
        f"jax_over_{name}": jax_rate * wall / steps,
        "compared": compared,
        "max_rel_diff_vs_jax": agree,
        "agrees": agree < AGREEMENT,
    }


def numba_rollout(table, gains, dt, n_steps, lean) -> tuple[float, float, object]:
    """(first call s, best of REPEATS s, final state) of the Numba baseline, in its lean
    form or its full one (`numba_model.rollout`).

    The first call takes one RK4 step: on the first batch it compiles the kernel (or
    loads it from Numba's on-disk cache), later it costs next to nothing.
    """
    from experiments import numba_model as nb  # here: numba loads only where it is timed

    start = time.perf_counter()
    nb.rollout(table, gains, dt, 1, lean=lean)
    first_s = time.perf_counter() - start
    wall, final = best_of(REPEATS, lambda: nb.rollout(table, gains, dt, n_steps, lean=lean))
    return first_s, wall, final


def numpy_rows(key, flat_gains, dt, n_steps, costs64, forward) -> list[dict]:
    """The NumPy baseline at batches 1 and 1024 (`baseline_row`s against the `forward`
    rows), each printed as it is measured."""
    rows = []
    for batch in (1, 1024):
        p = nm.scenario_arrays(w.sample_scenarios(key, batch))
        start = time.perf_counter()
        final = nm.rollout(p, flat_gains, dt, n_steps)
        wall = time.perf_counter() - start
        rate = float64_rate(forward, batch)
        rows.append(
            baseline_row("numpy", batch, batch * n_steps, wall, final, costs64[batch], rate)
        )
        print(f"numpy batch {batch}: {rows[-1]}")
    return rows


def numba_key(lean: bool) -> str:
    """The benchmark's key of the Numba rows of one form: "numba" (full) or "numba_lean"."""
    return "numba_lean" if lean else "numba"


def numba_rows(key, batches, flat_gains, dt, n_steps, costs64, forward, lean=False):
    """The Numba baseline, full or lean (`numba_model.rollout`), at every batch size (rows
    as `numpy_rows`', with its first call's time), or what to install where numba is
    missing."""
    from experiments import numba_model as nb

    if not nb.available():
        return {"missing": f"numba is not installed: {nb.INSTALL}"}
    rows = []
    for batch in batches:
        table = nb.parameter_table(nm.scenario_arrays(w.sample_scenarios(key, batch)))
        first_s, wall, final = numba_rollout(table, flat_gains, dt, n_steps, lean)
        rate = float64_rate(forward, batch)
        name = numba_key(lean)
        row = baseline_row(name, batch, batch * n_steps, wall, final, costs64[batch], rate)
        rows.append(row | {"compile_s": first_s})
        print(f"{name} batch {batch}: {rows[-1]}")
    return rows


def solve_ivp_result(key, gains, flat_gains, t_final, dt, ivp_batch, forward) -> dict:
    """solve_ivp at the first of `RTOLS` whose ∫‖e‖² on the paper scenario is within
    `ACCURACY` of the fine JAX reference (dt/8), its rate on `ivp_batch` scenarios against
    JAX's at batch 1 (the `forward` rows)."""
    paper = w.paper_scenario()
    fine = float(w.tracking_cost(gains, paper, t_final=t_final, dt=dt / 8).error)
    coarse = float(w.tracking_cost(gains, paper, t_final=t_final, dt=dt).error)
    p_paper = nm.scenario_arrays(w.stack_scenarios([paper]))
    rtol, ivp_error = None, None
    for candidate in RTOLS:
        _, final = solve_ivp_rate(p_paper, flat_gains, t_final, candidate)
        ivp_error = abs(final[7, 0] - fine) / fine
        if ivp_error < ACCURACY:
            rtol = candidate
            break
    sc = w.sample_scenarios(key, ivp_batch)
    ivp_rate, ivp_final = solve_ivp_rate(nm.scenario_arrays(sc), flat_gains, t_final, rtol)
    ivp_ref = np.asarray(w.tracking_cost_batch(gains, sc, t_final=t_final, dt=dt / 8).error)
    one = next(r for r in forward if r["dtype"] == "float64" and r["batch"] == 1)
    jax_sim_rate = t_final / one["seconds"]
    return {
        "method": "DOP853",
        "rtol": rtol,
        "paper_error_rel_to_fine": ivp_error,
        "jax_paper_error_rel_to_fine_at_dt": abs(coarse - fine) / fine,
        "batch": ivp_batch,
        "simulated_s_per_wall_s": ivp_rate,
        "jax_batch1_simulated_s_per_wall_s": jax_sim_rate,
        "jax_over_solve_ivp": jax_sim_rate / ivp_rate,
        "max_rel_diff_vs_fine_jax": float(np.max(np.abs(ivp_final[7] - ivp_ref) / ivp_ref)),
    }
