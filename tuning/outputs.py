"""Files a tuning run writes: JSON, CSV and PNG plots (matplotlib, headless)."""

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def write_json(path: Path, data: dict) -> None:
    with open(path, "w") as f:
        json.dump(data, f, indent=2, allow_nan=True)
        f.write("\n")


def write_history(path: Path, histories: dict[str, list[dict]]) -> None:
    """One CSV with a `method` column; columns missing in a row are left empty."""
    rows = [{"method": m, **row} for m, hist in histories.items() for row in hist]
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


def plot_losses(path: Path, histories: dict[str, list[dict]]) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for method, hist in histories.items():
        train = [(r["rollouts"], r["loss"]) for r in hist if np.isfinite(r["loss"])]
        held = [(r["rollouts"], r["heldout_loss"]) for r in hist if "heldout_loss" in r]
        if train:
            ax.plot(*zip(*train, strict=True), alpha=0.5, label=f"{method}: training batch")
        ax.plot(*zip(*held, strict=True), "o-", label=f"{method}: held-out")
    ax.set_xlabel("scenario-rollouts")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_paper_tracking(
    path: Path, before, after, title: str = "paper scenario (Section 4)"
) -> None:
    """Paths of the target D and of the tracked point P (the axle midpoint M faint),
    and ‖e‖ = ‖ζ - (c, 0)‖ over time, before and after tuning."""
    fig, (ax_xy, ax_e) = plt.subplots(1, 2, figsize=(11, 4))
    ax_xy.plot(*np.asarray(before.target).T, "k--", label="target D")
    for name, traj in (("initial gains", before), ("returned gains", after)):
        (line,) = ax_xy.plot(*np.asarray(traj.point).T, label=f"{name}: point P")
        ax_xy.plot(
            *np.asarray(traj.pose)[:, :2].T,
            color=line.get_color(),
            lw=0.8,
            alpha=0.3,
            label=f"{name}: axle midpoint M",
        )
        ax_e.plot(traj.t, np.linalg.norm(np.asarray(traj.error), axis=1), label=name)
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.axis("equal")
    ax_xy.legend(fontsize="small")
    ax_e.set_xlabel("t (s)")
    ax_e.set_ylabel("‖e‖ (m)")
    ax_e.set_yscale("log")
    ax_e.legend()
    for ax in (ax_xy, ax_e):
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_metric_changes(path: Path, report: dict, metrics: tuple[str, ...]) -> None:
    """Relative change of each metric after tuning: per scenario (dots) and of the mean (bar)."""
    fig, ax = plt.subplots(figsize=(7.5, 4))
    rows = np.arange(len(metrics))
    means = [100 * report["average"][m]["change"] for m in metrics]
    ax.barh(rows, means, color=["tab:green" if v <= 0 else "tab:red" for v in means], alpha=0.6)
    for i, m in enumerate(metrics):
        changes = [
            100 * (v[m]["after"] / v[m]["before"] - 1)
            for v in report["per_scenario"].values()
            if np.isfinite(v[m]["before"]) and np.isfinite(v[m]["after"]) and v[m]["before"] > 0
        ]
        ax.plot(changes, np.full(len(changes), i), "k.", alpha=0.5)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(rows, metrics)
    ax.invert_yaxis()
    ax.set_xlabel("change after tuning (%): bar = of the mean, dots = per scenario")
    ax.set_xlim(-100, 100)
    ax.grid(alpha=0.3, axis="x")
    fig.suptitle("held-out scenarios at dt/4: tuned gains against the initial ones")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
