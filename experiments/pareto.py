"""The tracking-effort Pareto front of tuned robust gains, on held-out 20 s scenarios.

    python -m experiments.pareto [--weights 1 2 3.5 6 10] [--weight-no-worse 0]
                                 [--out DIR] [--overwrite] [--quick] [--quiet]

Runs the tuner (`python -m tuning.optimize`) once per RMS-torque weight
(--weight-rms-torque; every other setting at its default but
--weight-no-worse), each into its own subdirectory of --out, and plots the
held-out averages at dt/4 of each tuned gain set: ∫‖e‖²dt over the whole run
and from --error-start (tracking under slip) against RMS torque, with
`Gains.paper()` and the default RMS weight marked; FL with `Gains.paper()`, far
off the front's scale, is given in a footnote. The
tuner's `no_worse` penalty is off by default here: it resists any move that
makes a metric worse than `Gains.paper()`'s, and the front is drawn to show
exactly those trades. FL's averages are the tuner's report of it (at dt, not
dt/4) and cover each rollout's healthy window only; the share of its held-out
rollouts that diverged is in the footnote.
Writes pareto.json and pareto.png.

The tuning runs are sequential: each one already fills the machine's cores
with its batch, so vmapping over the weights would add no parallelism here.
"""

import json
import math
from pathlib import Path

from experiments.common import after_run, checked_out, make_parser
from tuning import optimize
from tuning.cli import add_out_flags, add_quiet_flag, progress
from tuning.config import TuneConfig
from wmrjax._infra.compile_cache import add_compile_cache_flag

DEFAULT_WEIGHTS = (1.0, 2.0, 3.5, 6.0, 10.0)
METRICS = ("whole_error", "tracking_error", "rms_torque")  # what the front plots
FL = "FL, Gains.paper()"
WRITES = ("pareto.json", "pareto.png", "weight_*/*")  # weight_*: the tuning runs' directories
QUICK = [  # seconds-long tuning runs: for the tests
    *("--iterations", "2", "--batch-size", "2", "--pool-size", "4", "--heldout-size", "1"),
    *("--family-size", "0"),
    *("--t-final", "2.5", "--error-start", "1.0", "--eval-every", "2", "--checkpoint-every", "0"),
]


def front_point(result: dict) -> dict:
    """The tuned gains' held-out averages at dt/4 from a tuner's result.json."""
    average = result["methods"]["gradient"]["report_dt4"]["average"]
    return {name: average[name]["after"] for name in METRICS}


def reference_points(result: dict) -> dict:
    """Gains.paper() (robust, at dt/4) and FL with it (at dt, with the share of the
    held-out rollouts that diverged) on the same held-out set."""
    average = result["methods"]["gradient"]["report_dt4"]["average"]
    paper = {name: average[name]["before"] for name in METRICS}
    fl = {name: result["fl_initial_gains"][name] for name in (*METRICS, "diverged")}
    return {"Gains.paper()": paper, FL: fl}


def plot(path: Path, points: list[dict], references: dict, default_weight: float) -> None:
    """The front and Gains.paper() on axes of their own; FL, far off them, as a footnote."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fl = references[FL]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, metric, label in zip(
        axes,
        ("whole_error", "tracking_error"),
        ("∫‖e‖²dt, whole run (m²·s)", "∫‖e‖²dt from --error-start (m²·s)"),
        strict=True,
    ):
        torque = [p["rms_torque"] for p in points]
        ax.plot(torque, [p[metric] for p in points], "o-", label="tuned, per RMS-torque weight")
        for p in points:
            ax.annotate(
                f"{p['weight']:g}" + (" (fallback)" if p.get("fallback") else ""),
                (p["rms_torque"], p[metric]),
                xytext=(5, 5),
                textcoords="offset points",
                fontsize=8,
            )
        for p in (p for p in points if p["weight"] == default_weight):
            ax.plot(
                p["rms_torque"], p[metric], "s", ms=11, mfc="none", mew=2, label="default weight"
            )
        paper = references["Gains.paper()"]
        ax.plot(paper["rms_torque"], paper[metric], "*", ms=13, label="Gains.paper()")
        ax.margins(0.15)
        ax.set(xlabel="RMS torque (N·m)", ylabel=label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("held-out scenarios: tracking against effort (labels: RMS-torque weight)")
    fig.text(
        0.5,
        0.01,
        f"off these axes: {FL} (at dt), {fl['diverged']:.0%} of the rollouts diverged;\n"
        f"over their healthy windows ∫‖e‖²dt {fl['whole_error']:.3g} m²·s whole run, "
        f"{fl['tracking_error']:.3g} from --error-start, at {fl['rms_torque']:.3g} N·m RMS",
        ha="center",
        fontsize=8,
    )
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.pareto", __doc__)
    parser.add_argument(
        "--weights",
        type=float,
        nargs="+",
        default=list(DEFAULT_WEIGHTS),
        help="RMS-torque weights, one tuning run each (default: %(default)s)",
    )
    parser.add_argument(
        "--weight-no-worse",
        type=float,
        default=0.0,
        help="the tuner's --weight-no-worse (default: %(default)s: the plain weighted sum)",
    )
    add_out_flags(parser, "./wmrjax-runs/pareto-<time>")
    parser.add_argument(
        "--quick", action="store_true", help="seconds-long tuning runs (for the tests)"
    )
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    args = parser.parse_args(argv)
    if any(not weight >= 0 for weight in args.weights):
        parser.error(f"--weights must be >= 0, got {args.weights}")
    if not (math.isfinite(args.weight_no_worse) and args.weight_no_worse >= 0):
        parser.error(f"--weight-no-worse must be finite and >= 0, got {args.weight_no_worse}")
    out = checked_out(parser, args, "pareto", WRITES)
    default_weight = TuneConfig().weights.rms_torque

    points, references = [], None
    with progress(len(args.weights), "tuning runs", quiet=args.quiet, unit="run") as bar:
        for weight in args.weights:
            tuner_args = [*(QUICK if args.quick else []), "--weight-rms-torque", str(weight)]
            tuner_args += ["--weight-no-worse", str(args.weight_no_worse)]
            tuner_args += ["--no-plots", "--out", str(out / f"weight_{weight:g}")]
            if not args.compile_cache:
                tuner_args.append("--no-compile-cache")
            result = optimize.main(tuner_args)
            points.append(
                {
                    "weight": weight,
                    **front_point(result),
                    "gains": result["methods"]["gradient"]["final_gains"],
                    "fallback": result["methods"]["gradient"]["selection"]["fallback"],
                }
            )
            references = references or reference_points(result)
            bar.update()
    report = {
        "points": points,
        "references": references,
        "default_weight": default_weight,
        "weight_no_worse": args.weight_no_worse,
    }
    (out / "pareto.json").write_text(json.dumps(report, indent=2) + "\n")
    for p in points:
        print(f"weight {p['weight']:6g}: " + " ".join(f"{k} {p[k]:.4g}" for k in METRICS))
    for p in (p for p in points if p["fallback"]):
        print(
            f"WARNING: weight {p['weight']:g}: the tuner ended worse than it started; its point "
            "is the gains it fell back to (its result.json, selection)"
        )
    for name, ref in references.items():
        print(f"{name}: " + " ".join(f"{k} {v:.4g}" for k, v in ref.items()))
    print("wrote", out / "pareto.json", flush=True)
    after_run("the plot pareto.png", plot, out / "pareto.png", points, references, default_weight)
    print("wrote", out / "pareto.png")
    return report


if __name__ == "__main__":
    main()
