"""The forward pass: `tracking_cost_batch` in scenario-steps/s at each batch size, in
float64 and float32, on every device or on one."""

import jax
import numpy as np

import wmrjax as w
from experiments.bench.timing import REPEATS, SIZES, cast, timed


def forward(gains, scenarios, t_final, dt):
    """(compile s, best of `REPEATS` run s, costs) of `tracking_cost_batch`."""
    return timed(
        lambda g, s: w.tracking_cost_batch(g, s, t_final=t_final, dt=dt),
        gains,
        scenarios,
        repeats=REPEATS,
    )


def forward_rows(gains, key, batches, t_final, dt) -> tuple[list[dict], dict]:
    """(a row per dtype and batch size, the float64 costs by batch size: the baselines'
    reference), each row printed as it is measured."""
    n_steps = round(t_final / dt)
    rows, costs64 = [], {}
    for dtype in ("float64", "float32"):
        for batch in batches:
            scenarios = cast(w.sample_scenarios(key, batch), dtype)
            compile_s, run_s, costs = forward(cast(gains, dtype), scenarios, t_final, dt)
            rows.append(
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
            print(f"forward {dtype} batch {batch}: {rows[-1]['steps_per_s']:.3g} steps/s")
    return rows, costs64


def float64_rate(rows: list[dict], batch: int) -> float:
    """The float64 forward steps/s at `batch` among `forward_rows`' rows."""
    return next(r["steps_per_s"] for r in rows if r["dtype"] == "float64" and r["batch"] == batch)


def forward_one_device(size: str) -> dict:
    """Forward float64 steps/s at batch 1024 with one CPU device (the second core idle)."""
    jax.config.update("jax_enable_x64", True)
    t_final = SIZES[size]["t_final"]
    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), 1024)
    _, run_s, _ = forward(w.Gains.paper(), scenarios, t_final, 1e-3)
    return {"steps_per_s": 1024 * round(t_final / 1e-3) / run_s}
