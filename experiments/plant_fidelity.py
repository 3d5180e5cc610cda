"""How much the plant matters: the paper's printed dynamics (12) against the Lagrangian one.

    python -m experiments.plant_fidelity [--tuned-on-paper FILE] [--tuned-on-lagrangian FILE]
                                         [--quick] [--out DIR] [--quiet]

Both controllers (`Gains.paper()`; FL uses its Λ and K) run on `paper_scenario()`
and on the tuner's held-out batch (`tuning.evaluation.heldout_set`: the named
scenarios, the paper's among them, and --heldout-size drawn ones) under each plant (`plant="paper"`,
`plant="lagrangian"`, `wmrjax.model.lagrangian`). Gains tuned on one plant
(`python -m tuning.optimize --plant paper|lagrangian`, their gains.json) are
evaluated on both. Reports ∫‖e‖²dt over the run and from --error-start, the
number diverged, RMS and peak torque (means over the batch, over the healthy
window of each rollout); writes fidelity.json, prints the table, and draws
fidelity.png: ‖e‖(t) and τ_R(t) on the paper scenario under both plants.
"""

from pathlib import Path

import numpy as np

from experiments.common import after_run, checked_out, make_parser, start_jax
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from tuning.outputs import write_json
from wmrjax._infra.compile_cache import add_compile_cache_flag

PLANTS = ("paper", "lagrangian")


def _row(costs, index=slice(None)) -> dict:
    """Means over the scenarios `index` of what users measure (over the defined values)."""
    from tuning.evaluation import mean_of_defined

    costs = {k: np.atleast_1d(np.asarray(v)[index]) for k, v in costs._asdict().items()}
    return {
        "whole_error_m2s": mean_of_defined(costs["error"] + costs["transient_error"]),
        "tracking_error_m2s": mean_of_defined(costs["error"]),
        "diverged": int(costs["diverged"].sum()),
        "rms_torque_nm": mean_of_defined(costs["rms_torque"]),
        "peak_torque_nm": mean_of_defined(costs["peak_torque"]),
    }


def evaluate(cases: dict, heldout, paper_index: int, settings: dict, quiet=True) -> list[dict]:
    """Rows per (case, plant): the paper scenario (`heldout`'s scenario `paper_index`)
    and the whole held-out batch; cases: name -> (controller, gains); quiet: no
    progress display."""
    import wmrjax as w

    rows = []
    with progress(len(cases) * len(PLANTS), "batches", quiet=quiet, unit="batch") as bar:
        for case, (controller, gains) in cases.items():
            for plant in PLANTS:
                costs = w.tracking_cost_batch(
                    gains, heldout, controller=controller, plant=plant, **settings
                )
                paper = slice(paper_index, paper_index + 1)
                for set_name, index in (("paper", paper), ("held-out", slice(None))):
                    row = {"case": case, "scenarios": set_name, "plant": plant}
                    rows.append({**row, **_row(costs, index)})
                bar.update()
    return rows


def format_table(rows: list[dict]) -> str:
    head = f"{'case':28s} {'scenarios':9s} {'plant':10s} {'whole':>8s} {'tracking':>8s} "
    head += f"{'div':>4s} {'RMS τ':>7s} {'peak τ':>7s}"
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['case']:28s} {r['scenarios']:9s} {r['plant']:10s} {r['whole_error_m2s']:8.4f} "
            f"{r['tracking_error_m2s']:8.4f} {r['diverged']:4d} {r['rms_torque_nm']:7.2f} "
            f"{r['peak_torque_nm']:7.1f}"
        )
    return "\n".join(lines)


def plot(path: Path, runs: dict) -> None:
    """‖e‖(t) (log) and τ_R(t) of each (controller, plant) run on the paper scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_t) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for (controller, plant), tr in runs.items():
        style = "-" if plant == "paper" else "--"
        label = f"{controller}, {plant} plant" + (" (diverged)" if tr.diverged else "")
        ax_e.semilogy(tr.t, np.linalg.norm(np.asarray(tr.error), axis=1), style, label=label)
        if controller == "robust":
            ax_t.plot(tr.t, tr.torque[:, 0], style, label=label)
    ax_e.set_ylabel("‖e‖ (m)")
    ax_e.legend(fontsize=8)
    ax_t.set_ylabel("τ_R (N·m)")
    ax_t.set_xlabel("t (s)")
    ax_t.set_ylim(-30, 30)
    ax_t.legend(fontsize=8)
    fig.suptitle("paper scenario: the printed plant (12) and the Lagrangian plant")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.plant_fidelity", __doc__)
    parser.add_argument("--tuned-on-paper", metavar="FILE", help="gains tuned with --plant paper")
    parser.add_argument(
        "--tuned-on-lagrangian", metavar="FILE", help="gains tuned with --plant lagrangian"
    )
    parser.add_argument(
        "--heldout-size", type=int, default=16, help="drawn held-out scenarios (default: 16)"
    )
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s (default: %(default)s)")
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument(
        "--error-start", type=float, default=3.0, help="∫‖e‖²dt from here, s (default: %(default)s)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="2 drawn scenarios over 3 s, error from 1 s: a smoke test",
    )
    add_out_flags(parser, "./wmrjax-runs/fidelity-<time>")
    parser.add_argument("--no-plots", dest="plots", action="store_false", help="no figure")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.heldout_size, args.t_final, args.error_start = 2, 3.0, 1.0
    if not (args.dt > 0 and 0 <= args.error_start < args.t_final and args.heldout_size >= 0):
        parser.error("--dt must be > 0, 0 <= --error-start < --t-final, --heldout-size >= 0")
    start_jax(args.compile_cache)
    import wmrjax as w
    from tuning.evaluation import heldout_set

    cases = {
        "robust Gains.paper()": ("robust", w.Gains.paper()),
        "fl Gains.paper()": ("fl", w.Gains.paper()),
    }
    for plant in PLANTS:
        path = getattr(args, f"tuned_on_{plant}")
        if path is not None:
            gains = params_from_flag(parser, w.Robust(), path, f"--tuned-on-{plant}")
            cases[f"robust tuned on {plant}"] = ("robust", gains)
    out = checked_out(parser, args, "fidelity", ["fidelity.json", "fidelity.png"])
    names, heldout = heldout_set(1000, args.heldout_size, w.SampleRanges())
    cost = w.CostConfig(error_start=args.error_start, settle=min(10.0, args.t_final / 2))
    settings = {"dt": args.dt, "t_final": args.t_final, "cost": cost}
    rows = evaluate(cases, heldout, names.index("paper"), settings, args.quiet)
    print(format_table(rows))
    report = {
        "dt_s": args.dt,
        "t_final_s": args.t_final,
        "n_heldout": len(heldout.pose0),
        "rows": rows,
    }
    write_json(out / "fidelity.json", report)
    print(f"results in {out.resolve()}", flush=True)

    def draw():
        runs = {
            (controller, plant): w.simulate(
                w.Gains.paper(),
                w.paper_scenario(),
                controller=controller,
                plant=plant,
                dt=args.dt,
                t_final=args.t_final,
            )
            for controller in ("robust", "fl")
            for plant in PLANTS
        }
        plot(out / "fidelity.png", runs)

    if args.plots:
        after_run("the figure fidelity.png", draw)
    return report


if __name__ == "__main__":
    main()
