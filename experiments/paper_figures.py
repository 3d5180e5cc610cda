"""The paper's Figs. 3-6 on `paper_scenario()`: robust controller (both layer variants) and FL.

    python -m experiments.paper_figures [--controller SPEC] [--gains FILE] [--out DIR]
                                        [--dt 2.5e-4] [--quiet]

Runs, at a converged step (default dt = 0.25 ms; the printed layers are stiff
inside the layer, see `wmrjax.control.layers`):

* robust, smooth layers: `Gains.paper()` with the project's layers (the default);
* robust, paper layers: the same gains with the printed piecewise (29), (36);
* FL: the feedback-linearisation baseline, flagged at its divergence (default limits);
* FL, guard only: FL with every divergence limit relaxed, so that only the |ζ1|
  floor inside h⁻¹ (`wmrjax.control.kinematic_law.ZETA1_GUARD`) keeps it going;
* with --gains FILE (e.g. the tuner's gains.json): the tuned robust controller,
  both layer variants;
* with --controller SPEC (a registered name, FILE.py:CLASS or MODULE:CLASS) other
  than the robust one: that controller in place of the tuned robust law, with its
  parameters (--gains, read with its space; default its default_params()),
  beside the paper's two.

Writes to --out: fig3_paths.png (target path and the paths of point P),
fig4_position_errors.png (e1, e2), fig5_velocity_errors.png (s), fig6_torques.png
(torques; Γ̂ and Ŷ) and metrics.json (per run: ∫‖e‖²dt before and after slip
onset, max ‖e‖ after 10 s, divergence time and reason, peak and RMS torque,
final Γ̂ and Ŷ, for a controller that has them; null for a value that is NaN or
inf, e.g. the divergence time of a healthy run). A diverged run is drawn up to its
divergence and marked ×; the axes fit the runs under the default limits, so the
guard-only FL run leaves the plot where it runs away.
"""

import json
import math
from pathlib import Path

import numpy as np

from experiments.common import (
    add_controller_flag,
    after_run,
    checked_out,
    controller_from_flag,
    make_parser,
    start_jax,
)
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag

SETTLE = 10.0  # s: where the paper reads its figures
RELAXED = dict(error_max=math.inf, zeta1_min=0.0, wheel_speed_max=math.inf, adaptive_max=math.inf)
FIGURES = ("fig3_paths", "fig4_position_errors", "fig5_velocity_errors", "fig6_torques")
WRITES = ("metrics.json", *(f"{name}.png" for name in FIGURES))


def runs(tuned=None, controller=None, params=None) -> list[dict]:
    """The runs drawn: label, controller, gains (its parameters) and divergence limits of each.

    tuned: `Gains` of the tuned robust law (both layer variants); or controller and
    params: another controller, drawn in its place (labelled by its class).
    """
    import wmrjax as w

    paper, strict, relaxed = w.Gains.paper(), w.DivergenceLimits(), w.DivergenceLimits(**RELAXED)
    smooth, printed = w.Robust(layers="smooth"), w.Robust(layers="paper")
    fl = w.FeedbackLinearization()
    chosen = [
        dict(label="robust, smooth layers", controller=smooth, gains=paper),
        dict(label="robust, paper layers", controller=printed, gains=paper),
        dict(label="FL", controller=fl, gains=paper),
        dict(label="FL, guard only", controller=fl, gains=paper, relaxed=True),
    ]
    if tuned is not None:
        chosen += [
            dict(label="tuned, smooth layers", controller=smooth, gains=tuned),
            dict(label="tuned, paper layers", controller=printed, gains=tuned),
        ]
    if controller is not None:
        chosen.append(dict(label=type(controller).__name__, controller=controller, gains=params))
    for run in chosen:
        run["relaxed"] = run.get("relaxed", False)
        run["limits"] = relaxed if run["relaxed"] else strict
    return chosen


def run_metrics(traj, costs, settle: float) -> dict:
    """metrics.json's entry of one run (integrals split at slip onset); JSON null for NaN/inf."""
    import wmrjax as w

    end = _healthy_end(traj)
    row = {
        "integral_error_sq_before_slip_m2s": float(costs.transient_error),
        "integral_error_sq_after_slip_m2s": float(costs.error),
        f"max_error_after_{settle:g}s_m": float(costs.max_error_settled),
        "diverged": bool(traj.diverged),
        "t_diverged_s": float(traj.t_diverged),
        "reason": w.Reason(int(traj.reason)).name,
        "peak_torque_Nm": float(costs.peak_torque),
        "rms_torque_Nm": float(costs.rms_torque),
        # the robust controller's adaptive gains; null for a controller without them (FL)
        **{
            key: float(getattr(traj.controller_state, name)[end - 1])
            if hasattr(traj.controller_state, name)
            else None
            for key, name in (("final_gamma_hat_m_per_s", "gamma_hat"), ("final_y_hat_Nm", "y_hat"))
        },
    }
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()}


def _healthy_end(traj) -> int:
    """Number of samples up to the divergence (all of them for a healthy run)."""
    return int(np.searchsorted(np.asarray(traj.t), float(traj.t_diverged), side="right"))


def simulate_all(chosen: list[dict], dt: float, t_final: float, quiet: bool = True):
    """(trajectory, metrics) per run, at step dt over t_final; quiet: no progress display."""
    import wmrjax as w

    scenario = w.paper_scenario()
    cost = w.CostConfig(error_start=float(scenario.slip.t_on), settle=min(SETTLE, t_final / 2))
    results = []
    with progress(len(chosen), "runs", quiet=quiet, unit="run") as bar:
        for run in chosen:
            options = dict(
                controller=run["controller"], dt=dt, t_final=t_final, limits=run["limits"]
            )
            traj = w.simulate(run["gains"], scenario, **options)
            costs = w.tracking_cost(run["gains"], scenario, cost, **options)
            results.append((traj, run_metrics(traj, costs, cost.settle)))
            bar.update()
    return results


def plot_figures(out: Path, chosen: list[dict], results) -> list[Path]:
    """Figs. 3-6 as PNG files in out; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def series(ax, x, y, traj, label, style):
        end = _healthy_end(traj)
        (line,) = ax.plot(x[:end], y[:end], linestyle=style, lw=1.2, label=label)
        if bool(traj.diverged):
            ax.plot(x[end - 1], y[end - 1], "x", ms=10, mew=2, color=line.get_color())

    def view(ax, values, axis="y"):
        """Limits from the runs under the default limits: a runaway leaves the plot."""
        finite = np.concatenate([v[np.isfinite(v)] for v in values])
        low, high = finite.min(), finite.max()
        pad = 0.05 * (high - low) or 1.0
        (ax.set_ylim if axis == "y" else ax.set_xlim)(low - pad, high + pad)

    def bounded(field, i=None):
        """The samples of `field` (column i) of the healthy part of each bounded run."""
        out = []
        for run, (traj, _) in zip(chosen, results, strict=True):
            if not run["relaxed"]:
                v = np.asarray(getattr(traj, field))[: _healthy_end(traj)]
                out.append(v if i is None else v[:, i])
        return out

    styles = ["-", "--", "-", ":", "-.", (0, (5, 1))]
    paths = []

    def save(fig, name, title):
        fig.suptitle(title)
        fig.tight_layout()
        paths.append(out / name)
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)

    first = results[0][0]
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(*np.asarray(first.target).T, "k", lw=2.5, alpha=0.4, label="target D")
    for run, (traj, _), style in zip(chosen, results, styles, strict=False):
        point = np.asarray(traj.point)
        series(ax, point[:, 0], point[:, 1], traj, run["label"], style)
    ax.set(xlabel="x (m)", ylabel="y (m)")
    view(ax, bounded("point", 0), "x")
    view(ax, bounded("point", 1))
    _finish(ax)
    save(fig, "fig3_paths.png", "Fig. 3: paths of the target and of point P (× = diverged)")

    for name, field, symbol, unit, title in (
        ("fig4_position_errors.png", "error", "e", "m", "Fig. 4: position errors"),
        ("fig5_velocity_errors.png", "s", "s", "rad/s", "Fig. 5: velocity errors s = v - v_c"),
        ("fig6_torques.png", "torque", "τ", "N·m", "Fig. 6: torques and adaptive gains"),
    ):
        rows = 3 if field == "torque" else 2
        fig, axes = plt.subplots(rows, 1, figsize=(8, 2.6 * rows), sharex=True)
        labels = ("R", "L") if field == "torque" else ("1", "2")
        for i, ax in enumerate(axes[:2]):
            for run, (traj, _), style in zip(chosen, results, styles, strict=False):
                y = np.asarray(getattr(traj, field))[:, i]
                series(ax, np.asarray(traj.t), y, traj, run["label"], style)
            ax.set_ylabel(f"{symbol}_{labels[i]} ({unit})")
            view(ax, bounded(field, i))
            if field == "torque":
                ax.set_yscale("symlog", linthresh=10.0)
            _finish(ax)
        if field == "torque":
            ax = axes[2]
            for run, (traj, _), style in zip(chosen, results, styles, strict=False):
                if hasattr(traj.controller_state, "gamma_hat"):  # the robust law's Γ̂, Ŷ
                    t, state = np.asarray(traj.t), traj.controller_state
                    label = run["label"]
                    series(ax, t, np.asarray(state.gamma_hat), traj, f"Γ̂ (m/s), {label}", style)
                    series(ax, t, np.asarray(state.y_hat), traj, f"Ŷ (N·m), {label}", style)
            ax.set_ylabel("Γ̂ (m/s), Ŷ (N·m)")
            ax.set_yscale("symlog", linthresh=1.0)
            _finish(ax)
        axes[-1].set_xlabel("t (s)")
        save(fig, name, title)
    return paths


def _finish(ax) -> None:
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.paper_figures", __doc__)
    add_controller_flag(parser)
    parser.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="parameters of --controller (JSON, as its space() saves them) to draw beside the "
        "paper's runs: for the robust law its tuned gains (default: none, or the "
        "default_params() of a controller other than the robust one)",
    )
    parser.add_argument(
        "--dt", type=float, default=2.5e-4, help="RK4 step, s; keep it converged (%(default)s)"
    )
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument("--no-plots", dest="plots", action="store_false", help="metrics only")
    add_out_flags(parser, "./wmrjax-runs/paper-figures-<time>")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    args = parser.parse_args(argv)
    if not (args.dt > 0 and args.t_final > 2.0):
        parser.error("--dt must be > 0 and --t-final > 2 s (the slip starts at 2 s)")
    start_jax(args.compile_cache)
    import wmrjax as w

    controller = controller_from_flag(parser, args.controller)
    if isinstance(controller, w.Robust):
        tuned = None if args.gains is None else params_from_flag(parser, controller, args.gains)
        chosen = runs(tuned)
    else:
        params = params_from_flag(parser, controller, args.gains)
        chosen = runs(controller=controller, params=params)
    out = checked_out(parser, args, "paper-figures", WRITES)
    results = simulate_all(chosen, args.dt, args.t_final, args.quiet)
    metrics = {run["label"]: m for run, (_, m) in zip(chosen, results, strict=True)}
    report = {"dt_s": args.dt, "t_final_s": args.t_final, "runs": metrics}
    with open(out / "metrics.json", "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")
    for label, m in metrics.items():
        print(f"{label:22s} " + " ".join(f"{k}={_fmt(v)}" for k, v in m.items()))
    print("wrote", out / "metrics.json", flush=True)

    def draw():
        for path in plot_figures(out, chosen, results):
            print("wrote", path)

    if args.plots:
        after_run("the figures", draw)
    return report


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)  # None: NaN or inf (a JSON null)


if __name__ == "__main__":
    main()
