"""Where each controller breaks: vmapped sweeps of the paper scenario over two-parameter grids.

    python -m experiments.sweep [--quick] [--gains FILE] [--out DIR] [--size 12]
                                [--chunk N] [--quiet]

Three grids, each evaluated for the robust controller and FL as one vmapped
computation through `wmrjax.tracking_cost_batch` (split over the devices; with
--chunk, at most N cells at a time, in batches of one size, `map_chunks`):

* slip: amplitude scale (× the paper's slips) × slip onset time;
* lateral: lateral slip η̇ (m/s) × disturbance scale (× the paper's τ_d);
* model: model-mismatch factor (controller's inertias / true ones) × target speed scale.

Each cell is `paper_scenario()` with the two parameters changed; both controllers
use the same gains (--gains, default `Gains.paper()`; FL uses their Λ and K).
Draws, per grid, heatmaps of ∫‖e‖²dt from --error-start (tracking under slip; a
diverged cell is grey) and of the divergence time, with the reason's
initial in each diverged cell (E: error bound, S: singular h, X: state bound,
N: not finite) and the paper's point as ★. Writes sweep.json (axes, values,
wall times; null for NaN) and sweep_<grid>.png to --out. The grids share one
compiled rollout per controller: the first grid's wall time includes its
compilation (cached on disk unless --no-compile-cache), the others' do not.
"""

import json
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import after_run, checked_out, make_parser, start_jax
from tuning.cli import add_out_flags, add_quiet_flag, params_from_flag, progress
from wmrjax._infra.compile_cache import add_compile_cache_flag


class Grid(NamedTuple):
    """A two-parameter sweep: the axes' names and ranges, and the scenario of a cell."""

    name: str
    x_label: str
    x_range: tuple[float, float]
    y_label: str
    y_range: tuple[float, float]
    paper_point: tuple[float, float]
    scenario: object  # (x, y) -> Scenario, traceable


def _slip(x, y):
    from wmrjax import paper_scenario

    base = paper_scenario()
    slip = base.slip._replace(bias=base.slip.bias * x, amp=base.slip.amp * x, t_on=y)
    return base._replace(slip=slip)


def _lateral(x, y):
    from wmrjax import paper_scenario

    base = paper_scenario()
    slip = base.slip._replace(bias=base.slip.bias.at[2].set(x))
    disturbance = base.disturbance._replace(
        bias=base.disturbance.bias * y, amp=base.disturbance.amp * y
    )
    return base._replace(slip=slip, disturbance=disturbance)


def _model(x, y):
    from wmrjax import paper_scenario

    base = paper_scenario()
    target = base.target._replace(vel=base.target.vel * y)
    return base._replace(estimate=base.robot.scaled_inertia(x), target=target)


GRIDS = (
    Grid(
        "slip",
        "slip amplitude (× paper)",
        (0.0, 2.0),
        "slip onset (s)",
        (0.5, 10.0),
        (1.0, 2.0),
        _slip,
    ),
    Grid(
        "lateral",
        "lateral slip η̇ (m/s)",
        (0.0, 1.5),
        "disturbance (× paper)",
        (0.0, 4.0),
        (0.5, 1.0),
        _lateral,
    ),
    Grid(
        "model",
        "model inertias / true",
        (0.4, 1.4),
        "target speed (× paper)",
        (0.25, 2.0),
        (0.8, 1.0),
        _model,
    ),
)
REASON_MARK = {0: "", 1: "N", 2: "E", 3: "S", 4: "X"}  # wmrjax.sim.divergence.Reason values
CONTROLLERS = ("robust", "fl")
WRITES = ("sweep.json", *(f"sweep_{grid.name}.png" for grid in GRIDS))


def evaluate_grid(
    grid: Grid, gains, controller: str, size: int, dt: float, t_final, cost, chunk=None, done=None
):
    """Costs of every cell (size × size, y along axis 0) and the wall time in s.

    chunk: cells per batch, at most (`wmrjax._infra.devices.map_chunks`, the last batch padded;
    None: the whole grid in one); done: called with the cells of each batch done.
    """
    import wmrjax as w
    from wmrjax._infra.devices import map_chunks

    xs = jnp.linspace(*grid.x_range, size)
    ys = jnp.linspace(*grid.y_range, size)
    yy, xx = jnp.meshgrid(ys, xs, indexing="ij")
    batch = jax.vmap(grid.scenario)(xx.ravel(), yy.ravel())
    options = dict(controller=controller, dt=dt, t_final=t_final)
    start = time.perf_counter()
    costs = map_chunks(
        lambda cells: w.tracking_cost_batch(gains, cells, cost, **options),
        batch,
        chunk or size**2,
        done=done,
    )
    elapsed = time.perf_counter() - start
    return (
        np.asarray(xs),
        np.asarray(ys),
        jax.tree.map(lambda v: v.reshape(size, size), costs),
        elapsed,
    )


def plot_grid(path: Path, grid: Grid, xs, ys, by_controller: dict, t_final: float) -> None:
    """Error and divergence heatmaps, one row per controller."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(
        len(by_controller), 2, figsize=(11, 4.2 * len(by_controller)), squeeze=False
    )
    dx, dy = (xs[1] - xs[0]) / 2, (ys[1] - ys[0]) / 2  # cells centred on the grid values
    extent = [xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy]
    for row, (controller, costs) in zip(axes, by_controller.items(), strict=True):
        error = np.where(costs.diverged, np.nan, costs.error)
        finite = error[np.isfinite(error) & (error > 0)]
        norm = LogNorm(finite.min(), finite.max()) if finite.size else None
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.75")
        im = row[0].imshow(
            error, origin="lower", aspect="auto", extent=extent, norm=norm, cmap=cmap
        )
        fig.colorbar(im, ax=row[0], label="∫‖e‖²dt (m²·s), grey: diverged")
        t_div = np.where(costs.diverged, costs.t_diverged, np.nan)
        cmap = matplotlib.colormaps["magma"].with_extremes(bad="white")
        im = row[1].imshow(
            t_div, origin="lower", aspect="auto", extent=extent, vmin=0, vmax=t_final, cmap=cmap
        )
        fig.colorbar(im, ax=row[1], label="divergence time (s), white: healthy")
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                mark = REASON_MARK.get(int(costs.reason[i, j]), "?")
                if mark:
                    row[1].text(x, y, mark, ha="center", va="center", fontsize=9, color="tab:cyan")
        for ax, what in zip(row, ("tracking error", "divergence"), strict=True):
            ax.plot(*grid.paper_point, "*", ms=14, color="red", mec="white", label="paper")
            ax.set(xlabel=grid.x_label, ylabel=grid.y_label, title=f"{controller}: {what}")
            ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.sweep", __doc__)
    parser.add_argument(
        "--size", type=int, default=12, help="cells per axis (default: %(default)s)"
    )
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s (default: %(default)s)")
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument(
        "--error-start", type=float, default=3.0, help="∫‖e‖²dt from here, s (default: %(default)s)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="3 × 3 cells over 4 s: a smoke test (for the tests)"
    )
    parser.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="cells per batch, at most, to bound memory (default: a whole grid in one)",
    )
    parser.add_argument(
        "--grids",
        nargs="+",
        choices=[g.name for g in GRIDS],
        default=None,
        help="grids to run (default: all)",
    )
    parser.add_argument(
        "--gains",
        default=None,
        metavar="FILE",
        help="gains of both controllers (default: Gains.paper())",
    )
    add_out_flags(parser, "./wmrjax-runs/sweep-<time>")
    parser.add_argument("--no-plots", dest="plots", action="store_false", help="sweep.json only")
    add_quiet_flag(parser)
    add_compile_cache_flag(parser)
    args = parser.parse_args(argv)
    if args.quick:
        args.size, args.t_final = 3, 4.0
    if args.size < 2:
        parser.error(f"--size must be >= 2, got {args.size}")
    if args.chunk is not None and args.chunk < 1:
        parser.error(f"--chunk must be >= 1, got {args.chunk}")
    if not (args.dt > 0 and 0 <= args.error_start < args.t_final):
        parser.error("--dt must be > 0 and 0 <= --error-start < --t-final")
    start_jax(args.compile_cache)
    import wmrjax as w

    gains = params_from_flag(parser, w.Robust(), args.gains)
    out = checked_out(parser, args, "sweep", WRITES)
    cost = w.CostConfig(error_start=args.error_start, settle=min(10.0, args.t_final / 2))

    grids = [grid for grid in GRIDS if not args.grids or grid.name in args.grids]
    report = {"size": args.size, "dt_s": args.dt, "t_final_s": args.t_final, "grids": {}}
    drawn = []  # (grid, xs, ys, costs by controller) of each grid, for the heatmaps
    cells = len(grids) * len(CONTROLLERS) * args.size**2
    with progress(cells, "cells", quiet=args.quiet, unit="cell") as bar:
        for grid in grids:
            by_controller, entry = {}, {"x": grid.x_label, "y": grid.y_label}
            for controller in CONTROLLERS:
                xs, ys, costs, seconds = evaluate_grid(
                    grid,
                    gains,
                    controller,
                    args.size,
                    args.dt,
                    args.t_final,
                    cost,
                    chunk=args.chunk,
                    done=bar.update,
                )
                by_controller[controller] = costs
                entry[controller] = {
                    "error_m2s": costs.error.tolist(),
                    "diverged": costs.diverged.tolist(),
                    "t_diverged_s": [
                        [float(t) if d else None for t, d in zip(*pair, strict=True)]
                        for pair in zip(costs.t_diverged, costs.diverged, strict=True)
                    ],
                    "reason": [[w.Reason(int(r)).name for r in row] for row in costs.reason],
                    "wall_time_s": seconds,
                }
                bar.write(
                    f"{grid.name:8s} {controller:6s} {args.size}x{args.size} cells: "
                    f"{int(costs.diverged.sum())} diverged, {seconds:.1f} s"
                )
            entry["x_values"], entry["y_values"] = xs.tolist(), ys.tolist()
            report["grids"][grid.name] = entry
            drawn.append((grid, xs, ys, by_controller))
    with open(out / "sweep.json", "w") as f:
        json.dump(report, f, indent=1, allow_nan=False)
        f.write("\n")
    print("wrote", out / "sweep.json", flush=True)

    def draw():
        for grid, xs, ys, by_controller in drawn:
            path = out / f"sweep_{grid.name}.png"
            plot_grid(path, grid, xs, ys, by_controller, args.t_final)
            print("wrote", path)

    if args.plots:
        after_run("the heatmaps", draw)
    return report


if __name__ == "__main__":
    main()
