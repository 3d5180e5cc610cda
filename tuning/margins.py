"""--margin: the robustness margins of the initial and the returned gains, per slip family
(`wmrjax.search.margin`), at the run's rollout settings, seed and torque limit."""

import jax

from tuning.config import TuneConfig
from tuning.datasets import limited
from tuning.objective import Objective
from wmrjax.search.margin import FAMILIES, margin, margin_report, probe_line
from wmrjax.search.worst_case import Attack

OBJECTIVE = "ise"  # what the ascent raises between the draws and a divergence


def margins(config: TuneConfig, objective: Objective, params, log=print) -> dict:
    """{family: `margin_report`} of `params` on every family of `FAMILIES`: `margin`'s
    default search, seeded by the run's seed, of rollouts as the run's (plant,
    saturation, dt, horizon, cost), on the family's template under the run's
    --torque-limit; log: a line per search."""
    attack = Attack(OBJECTIVE, objective.controller, params, objective.settings)
    key, found = jax.random.PRNGKey(config.data.seed), {}
    for name, make in FAMILIES.items():
        family = make()
        base = limited(config, family.space.template)

        def line(probe, name=name):
            log(probe_line(name, probe))

        found[name] = margin_report(margin(attack, family, key, base=base, done=line), family)
    return found


def format_margins(name: str, before: dict, after: dict) -> str:
    """A method's margins, initial → returned, in one line (m/s; "≥" where the search
    found no divergence up to its largest ρ)."""

    def rho(report):
        return f"{'' if report['bounded'] else '≥ '}{report['rho']:.3g}"

    pairs = [f"{family} {rho(before[family])} → {rho(after[family])}" for family in before]
    return f"[{name}] margin ρ (m/s), initial → returned: " + ", ".join(pairs)
