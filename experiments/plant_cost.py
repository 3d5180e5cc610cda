"""What the Lagrangian plant and torque saturation cost, against the paper's plant.

    python -m experiments.plant_cost [--quick] [--out FILE]

On one batch of drawn 20 s scenarios (`sample_scenarios`, seed 0), measured side by
side in one process: the forward pass (`tracking_cost_batch`) and the forward-mode
gradient of the batch-mean loss w.r.t. the eight gains (`jax.jacfwd`, as the
tuner takes it) for each variant:

* paper: the printed plant (12), no torque limit (the reference);
* paper, 50 N·m hard / smooth: the same with ±50 N·m motors, `saturation="hard"` or
  `"smooth"`, and `adaptation="conditional"`;
* lagrangian: `plant="lagrangian"` (`wmrjax.model.lagrangian`), no limit.

Each is compiled ahead of time, then run once (runs are seconds long); the ratios
divide by the paper plant's time of the same kind. Prints a table; --out writes JSON.
"""

import time
from pathlib import Path

from experiments.common import make_parser
from tuning.outputs import write_json
from wmrjax._infra.devices import configure_cpu

VARIANTS = {  # name -> (torque limit N·m, tracking_cost options)
    "paper": (None, {}),
    "paper, 50 N·m hard": (50.0, {"adaptation": "conditional", "saturation": "hard"}),
    "paper, 50 N·m smooth": (50.0, {"adaptation": "conditional", "saturation": "smooth"}),
    "lagrangian": (None, {"plant": "lagrangian"}),
}
SIZES = {"full": dict(batch=64, t_final=20.0), "quick": dict(batch=2, t_final=0.5)}


def _timed(fn, *args) -> float:
    """Seconds of one run of fn(*args), compiled ahead of time."""
    import jax

    compiled = jax.jit(fn).lower(*args).compile()
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    return time.perf_counter() - start


def run(size: str) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import wmrjax as w

    cfg = SIZES[size]
    base = w.sample_scenarios(jax.random.PRNGKey(0), cfg["batch"])
    space = w.gain_space()
    theta = space.to_vector(w.Gains.paper())
    rows = {}
    for name, (limit, options) in VARIANTS.items():
        scenarios = base if limit is None else w.torque_limited(base, limit=limit)

        def mean_loss(v, s, options=options):
            costs = w.tracking_cost_batch(space.to_params(v), s, t_final=cfg["t_final"], **options)
            return jnp.mean(costs.loss)

        rows[name] = {
            "forward_s": _timed(mean_loss, theta, scenarios),
            "gradient_s": _timed(jax.jacfwd(mean_loss), theta, scenarios),
        }
    reference = rows["paper"]
    for row in rows.values():
        row["forward_ratio"] = row["forward_s"] / reference["forward_s"]
        row["gradient_ratio"] = row["gradient_s"] / reference["gradient_s"]
    return {**cfg, "devices": len(jax.devices()), "variants": rows}


def table(result: dict) -> str:
    lines = [
        f"batch {result['batch']}, {result['t_final']} s, {result['devices']} device(s)",
        f"{'variant':22s} {'forward s':>10s} {'ratio':>6s} {'jacfwd s':>10s} {'ratio':>6s}",
    ]
    for name, r in result["variants"].items():
        lines.append(
            f"{name:22s} {r['forward_s']:10.3f} {r['forward_ratio']:6.2f} "
            f"{r['gradient_s']:10.3f} {r['gradient_ratio']:6.2f}"
        )
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.plant_cost", __doc__)
    parser.add_argument("--quick", action="store_true", help="batch 2 over 0.5 s: a smoke run")
    parser.add_argument("--out", default=None, help="write the results as JSON to this file")
    args = parser.parse_args(argv)
    configure_cpu(strict=False)
    result = run("quick" if args.quick else "full")
    print(table(result))
    if args.out:
        write_json(Path(args.out), result)
    return result


if __name__ == "__main__":
    main()
