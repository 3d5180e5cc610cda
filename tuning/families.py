"""Held-out scenarios of slip families that the run does not train on, reported apart.

The tuner trains on the sinusoidal slips of `wmrjax.sample_scenarios`. Each run also
draws `--family-size` scenarios from each family of `UNSEEN` (`wmrjax.search.margin`'s
families, uniform at a fixed slip magnitude ρ, fixed before any result was seen), and
reports them apart at dt/4, initial against returned gains: each family's means and
worst cases (`tuning.evaluation.compare`), and a WARNING for each family on which a
mean, the worst whole-run error, the worst peak torque or the number diverged got
worse. Nothing chooses on them: the selection and the fallback read the held-out loss
only, so the families stay unseen.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from tuning.config import TuneConfig
from tuning.datasets import limited
from tuning.evaluation import METRICS, compare
from wmrjax import Scenario, with_knots
from wmrjax.search.margin import FAMILIES

UNSEEN = {"knots": 1.0, "patches": 2.0}  # family: ρ (m/s) of its draws
SEED_OFFSET = 2000  # the draws' seed is the run's seed + this (the held-out set's: + 1000)
WORST = ("whole_error", "peak_torque")  # the worst cases that the promise reads too


class FamilySets(NamedTuple):
    """The draws of every family of `UNSEEN`, as one batch.

    Attributes:
        names: {family: the names of its scenarios, in the batch's order}.
        batch: every family's draws, family after family (the patches with the knots'
            leaves at 0, so that one compiled rollout serves both).
    """

    names: dict[str, list[str]]
    batch: Scenario


def family_sets(config: TuneConfig) -> FamilySets | None:
    """The run's `FamilySets`, under its torque limit; None with --family-size 0 or with
    --scenario (the families vary the paper's scenario, not an identified robot's)."""
    data = config.data
    if data.family_size == 0 or data.scenario is not None:
        return None
    knots = FAMILIES["knots"]().space.template.slip
    count, step = knots.knots.shape[0], float(knots.knot_step)
    key = jax.random.PRNGKey(data.seed + SEED_OFFSET)
    names, parts = {}, []
    for index, (name, rho) in enumerate(UNSEEN.items()):
        drawn = FAMILIES[name]().sample(jax.random.fold_in(key, index), data.family_size, rho)
        parts.append(drawn if drawn.slip.knots is not None else with_knots(drawn, count, step))
        names[name] = [f"{name}_{i}" for i in range(data.family_size)]
    batch = jax.tree.map(lambda *leaves: jnp.concatenate(leaves), *parts)
    return FamilySets(names, limited(config, batch))


def family_reports(sets: FamilySets, before: dict, after: dict) -> dict:
    """{family: `compare` of its scenarios}; before, after: `user_metrics` of the batch."""
    reports, start = {}, 0
    for family, names in sets.names.items():
        part = slice(start, start + len(names))
        start += len(names)
        reports[family] = compare(
            names, {m: v[part] for m, v in before.items()}, {m: v[part] for m, v in after.items()}
        )
    return reports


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
    lines = [f"[{name}] families the run did not train on, at dt/4 = {dt:g} s (mean / worst):"]
    for family, report in reports.items():
        rho = UNSEEN[family]
        changes = ", ".join(
            f"{m} {100 * report['average'][m]['change']:+.1f} / "
            f"{100 * report['worst'][m]['change']:+.1f} %"
            for m in METRICS
        )
        diverged = report["diverged"]
        lines.append(
            f"  {family} (ρ {rho:g} m/s, {len(report['per_scenario'])}): {changes}; diverged "
            f"{diverged['before']} → {diverged['after']}"
        )
    return "\n".join(lines)


def family_warnings(name: str, reports: dict) -> list[str]:
    """A WARNING line per family on which the returned gains are worse (`worse_on_families`)."""
    return [
        f"[{name}] WARNING: on the {family} family (not trained on), the returned gains are "
        f"worse at dt/4: {', '.join(items)}"
        for family, items in worse_on_families(reports).items()
    ]
