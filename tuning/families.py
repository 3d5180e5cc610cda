"""Slip families beyond the ranges' sinusoids: reported apart, and trained on if asked.

The tuner trains on the sinusoidal slips of `wmrjax.sample_scenarios`. Each run also
draws `--family-size` scenarios from each family of `UNSEEN` (`wmrjax.search.margin`'s
families, uniform at a fixed slip magnitude ρ, fixed before any result was seen), and
reports them apart at dt/4, initial against returned gains: each family's means and
worst cases (`tuning.evaluation.compare`), and a WARNING for each family on which a
mean, the worst whole-run error, the worst peak torque or the number diverged got
worse. Nothing chooses on them: the selection and the fallback read the held-out loss
only, so a family left out of training stays unseen.

`--train-families knots=0.25` (`mixture`) draws that fraction of the training pool
from a family, at the same ρ and from other seeds (`tuning.datasets.training_pool`);
the report then marks the family as trained on. Every scenario of such a pool carries
the knots' leaves (0 where its family has no knots), so that one compiled rollout
serves them all.
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tuning.config import TuneConfig
from tuning.evaluation import METRICS, compare
from wmrjax import Scenario, with_knots
from wmrjax.search.margin import FAMILIES

UNSEEN = {"knots": 1.0, "patches": 2.0}  # family: ρ (m/s) of its draws
SEED_OFFSET = 2000  # the draws' seed is the run's seed + this (the held-out set's: + 1000)
WORST = ("whole_error", "peak_torque")  # the worst cases that the promise reads too


def mixture(spec: str | None) -> dict[str, float]:
    """{family: fraction of the training pool} of a --train-families SPEC
    ("knots=0.25,patches=0.25"; None or "": {}). ValueError names what is wrong."""
    fractions = {}
    for item in spec.split(",") if spec else ():
        name, _, value = item.partition("=")
        try:
            fraction = float(value)
        except ValueError:
            fraction = math.nan
        if name not in UNSEEN or name in fractions or not 0 < fraction < 1:
            raise ValueError(
                f"--train-families takes FAMILY=FRACTION, comma-separated, each family of "
                f"{list(UNSEEN)} once with 0 < FRACTION < 1, got {spec!r}"
            )
        fractions[name] = fraction
    if sum(fractions.values()) >= 1:
        raise ValueError(f"--train-families: the fractions must sum to < 1, got {spec!r}")
    return fractions


def check_mixture(config: TuneConfig) -> None:
    """ValueError unless --train-families can build the pool: a valid SPEC, at least one
    pool scenario per family and one from the ranges, no --scenario, no --robust."""
    data = config.data
    fractions = mixture(data.train_families)
    if not fractions:
        return
    if data.scenario is not None or config.robust != "none":
        raise ValueError("--train-families: not with --scenario or --robust adversarial")
    counts = pool_counts(fractions, data.pool_size)
    if min(counts.values()) < 1 or data.pool_size - sum(counts.values()) < 1:
        raise ValueError(
            f"--train-families {data.train_families} leaves a family or the ranges no "
            f"scenario of --pool-size {data.pool_size}"
        )


def pool_counts(fractions: dict[str, float], pool_size: int) -> dict[str, int]:
    """{family: its scenarios of a training pool of pool_size}."""
    return {name: round(fraction * pool_size) for name, fraction in fractions.items()}


def with_knot_leaves(scenarios: Scenario) -> Scenario:
    """The scenarios with the knot family's leaves (their values 0) where they have none."""
    if scenarios.slip.knots is not None:
        return scenarios
    knots = FAMILIES["knots"]().space.template.slip
    return with_knots(scenarios, knots.knots.shape[0], float(knots.knot_step))


def concatenated(parts: list[Scenario]) -> Scenario:
    """Batches of one structure, one after the other."""
    return jax.tree.map(lambda *leaves: jnp.concatenate(leaves), *parts)


class FamilySets(NamedTuple):
    """The draws of every family of `UNSEEN`, as one batch.

    Attributes:
        names: {family: the names of its scenarios, in the batch's order}.
        batch: every family's draws, family after family (the patches with the knots'
            leaves at 0, so that one compiled rollout serves both).
        trained: the families that the run trains on too (--train-families).
    """

    names: dict[str, list[str]]
    batch: Scenario
    trained: set[str]


def family_reports(sets: FamilySets, before: dict, after: dict) -> dict:
    """{family: `compare` of its scenarios that diverge under neither set of gains (a
    metric of a diverged rollout covers its healthy window only, which ends elsewhere for
    each), with "diverged" over all of them and "trained_on" (whether the run trained on
    the family too)}; before, after: `user_metrics` of the batch."""
    reports, start = {}, 0
    for family, names in sets.names.items():
        part = slice(start, start + len(names))
        start += len(names)
        b, a = ({m: np.asarray(v)[part] for m, v in run.items()} for run in (before, after))
        kept = ~(b["diverged"] | a["diverged"])
        report = compare(
            [n for n, keep in zip(names, kept, strict=True) if keep],
            {m: v[kept] for m, v in b.items()},
            {m: v[kept] for m, v in a.items()},
        )
        runs = {"before": b["diverged"], "after": a["diverged"]}
        report["diverged"] = {k: int(lost.sum()) for k, lost in runs.items()}
        report["worst"]["diverged"] = {
            k: [n for n, gone in zip(names, lost, strict=True) if gone] for k, lost in runs.items()
        }
        reports[family] = {**report, "trained_on": family in sets.trained}
    return reports


def _status(report: dict) -> str:
    return "trained on" if report["trained_on"] else "not trained on"


def worse_on_families(reports: dict) -> dict[str, list[str]]:
    """{family: what got worse}: means that rose, the worst whole-run error and peak
    torque where they rose, more scenarios diverged; families with nothing are left out."""
    worse = {}
    for family, report in reports.items():
        items = [f"mean {m}" for m in METRICS if report["average"][m]["change"] > 0]
        items += [f"worst {m}" for m in WORST if report["worst"][m]["change"] > 0]
        if report["diverged"]["after"] > report["diverged"]["before"]:
            items.append("diverged")
        if items:
            worse[family] = items
    return worse


def format_families(name: str, reports: dict, dt: float) -> str:
    """Each family's mean and worst-case changes at dt/4, one line per family."""
    lines = [f"[{name}] slip families beyond the ranges, at dt/4 = {dt:g} s (mean / worst):"]
    for family, report in reports.items():
        rho = UNSEEN[family]
        changes = ", ".join(
            f"{m} {100 * report['average'][m]['change']:+.1f} / "
            f"{100 * report['worst'][m]['change']:+.1f} %"
            for m in METRICS
        )
        diverged, kept = report["diverged"], len(report["per_scenario"])
        lines.append(
            f"  {family} ({_status(report)}; ρ {rho:g} m/s; {kept} healthy under both): "
            f"{changes}; diverged {diverged['before']} → {diverged['after']}"
        )
    return "\n".join(lines)


def family_warnings(name: str, reports: dict) -> list[str]:
    """A WARNING line per family on which the returned gains are worse (`worse_on_families`)."""
    return [
        f"[{name}] WARNING: on the {family} family ({_status(reports[family])}), the "
        f"returned gains are worse at dt/4: {', '.join(items)}"
        for family, items in worse_on_families(reports).items()
    ]
