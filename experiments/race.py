"""The race between tuners read off their histories (`python -m experiments.tuners`): when
each reaches a held-out loss, the table of those times, and the curves.

A run is the history.csv rows of one tuner on one seed. Its clock is the tuning time,
elapsed_s less eval_s (the held-out evaluations are left out: every tuner is judged
on the same evaluations, whose cost is not the tuner's). Losses are divided by the
seed's initial held-out loss, which every tuner of a seed shares.
"""

import csv
import math
from pathlib import Path

import numpy as np


def read_run(path: Path) -> dict:
    """The evaluated rows of a history.csv as arrays: tuning time s, rollouts, held-out
    loss / the initial one (row 0), and the tuner's total tuning time and rollouts."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    seconds = [float(r["elapsed_s"]) - float(r.get("eval_s") or 0.0) for r in rows]
    held = [
        (s, int(r["rollouts"]), float(r["heldout_loss"]))
        for s, r in zip(seconds, rows, strict=True)
        if r["heldout_loss"]
    ]
    t, n, loss = (np.array(column) for column in zip(*held, strict=True))
    return {
        "seconds": t,
        "rollouts": n,
        "loss": loss / loss[0],
        "total_s": seconds[-1],
        "total_rollouts": int(rows[-1]["rollouts"]),
    }


def reach(run: dict, level: float, axis: str = "seconds") -> float:
    """The run's first `axis` value (seconds or rollouts) at which its held-out loss is at
    or below `level`; inf if it never is."""
    hits = np.nonzero(run["loss"] <= level)[0]
    return float(run[axis][hits[0]]) if hits.size else math.inf


def best(run: dict) -> float:
    """The run's lowest held-out loss (relative)."""
    return float(np.min(run["loss"]))


def median(values) -> float:
    """The median, inf counted as larger than everything (so a level reached on half the
    seeds or fewer, of an even count, or on fewer than half, has an infinite median)."""
    return float(np.median(np.asarray(values, dtype=float)))


def levels_table(runs: dict[str, list[dict]]) -> dict:
    """For each method (runs: method -> one run per seed, seeds in the same order): its
    median best, and the median time and rollouts that each method takes to reach that
    level, every seed with its own runs."""
    table = {}
    for level_of, level_runs in runs.items():
        level = median([best(r) for r in level_runs])
        table[level_of] = {
            "level": level,
            "seconds": {m: median([reach(r, level) for r in rs]) for m, rs in runs.items()},
            "rollouts": {
                m: median([reach(r, level, "rollouts") for r in rs]) for m, rs in runs.items()
            },
        }
    return table


def gradient_speedups(runs: dict[str, list[dict]], reference: str = "gradient") -> dict:
    """For each other method b: per seed, the time b takes to reach its own best, over the
    time the reference method takes to reach it (0 where the reference never does, inf
    where b never beat the start, which the reference holds at 0); and their median. The
    issue's targets read this: at least 3 (8 gains), 10 (many parameters)."""
    out = {}
    for name, own in runs.items():
        if name == reference:
            continue
        ratios = []
        for mine, theirs in zip(runs[reference], own, strict=True):
            target = best(theirs)
            needed = reach(mine, target)  # 0 where b never beat the start: reached at once
            ratios.append(reach(theirs, target) / needed if needed > 0 else math.inf)
        out[name] = {"per_seed": ratios, "median": median(ratios)}
    return out


def seeds_reaching(runs: dict[str, list[dict]], targets: list[float], reference="gradient"):
    """For each method but the reference: on how many seeds its best held-out loss is at
    or below that seed's target (the reference's returned loss, relative), within its
    whole budget."""
    return {
        name: sum(int(best(run) <= target) for run, target in zip(own, targets, strict=True))
        for name, own in runs.items()
        if name != reference
    }


def envelope(run: dict, grid: np.ndarray, axis: str = "seconds") -> np.ndarray:
    """The run's best held-out loss so far at each point of grid (its initial loss before
    its first evaluation after 0)."""
    so_far = np.minimum.accumulate(run["loss"])
    index = np.searchsorted(run[axis], grid, side="right") - 1
    return so_far[np.clip(index, 0, None)]


def plot(path: Path, problems: dict[str, dict[str, list[dict]]]) -> None:
    """Best held-out loss so far against tuning time and against rollouts, a row per
    problem: each method's median over seeds, its band the seeds' range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(problems), 2, figsize=(11, 4 * len(problems)), squeeze=False)
    for row, (problem, runs) in zip(axes, problems.items(), strict=True):
        for ax, axis, label in zip(
            row, ("seconds", "rollouts"), ("tuning time (s)", "rollouts"), strict=True
        ):
            end = max(r[axis][-1] for rs in runs.values() for r in rs)
            grid = np.linspace(0, end, 300)
            for method, rs in runs.items():
                curves = np.array([envelope(r, grid, axis) for r in rs])
                (line,) = ax.plot(grid, np.median(curves, axis=0), label=method)
                ax.fill_between(
                    grid, curves.min(0), curves.max(0), color=line.get_color(), alpha=0.15
                )
            ax.set_xlabel(label)
            ax.set_ylabel("best held-out loss / initial")
            ax.set_title(f"{problem}: {len(next(iter(runs.values())))} seeds")
            ax.grid(alpha=0.3)
            ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
