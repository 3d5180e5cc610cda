"""Which gains `--robust adversarial` returns (`choose`): the most robust evaluated
iterate whose nominal cost its robustness pays for.

Every iterate the run evaluated (iteration 0: the initial gains) is a candidate,
judged two ways:
- **attacked**: the same fixed search against every candidate (`check_search`:
  projected Adam ascent from the same uniform points, over `experiments.worst_case`'s
  default box, the paper's scenario with its slips free, under the run's settings, on
  ISE, ∫‖e‖²dt from error_start). w, the largest ISE it found in a rollout that did
  not diverge, gives the improvement f = 1 − w / w₀ over the initial gains' w₀;
- **nominal**: the relative change of each held-out mean (`tuning.evaluation.METRICS`,
  at dt) against the initial gains'.

A candidate qualifies (`CRITERION`) when its attack found no divergence and some
healthy rollout, no more held-out scenarios diverge, f > 0, and every nominal change
is defined and at most `cost_rate` × f: the nominal cost accepted per unit of
attacked improvement, the mode's one knob. The returned gains are the qualifying
candidate with the lowest w; where none qualifies, the initial gains, a fallback,
with the reason. Candidates that could not qualify even at f = 1 are not attacked.
w₀ is the initial gains' worst healthy ISE, whether or not their attack also
diverged (f = 1 where every rollout of theirs diverged). w is a lower bound on the
true worst case, as good as the attack: the verdict "no divergence" is optimistic.
Where the choice is made on the held-out means, the held-out set serves as a
validation set.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from tuning.evaluation import compare
from tuning.harness import Best
from tuning.objective import Objective
from wmrjax.search.scenario_space import paper_box
from wmrjax.search.worst_case import Attack, ascent_of_each, worst_of_each

CRITERION = (
    "the lowest attacked worst case w among the iterates whose attack found no divergence, "
    "with no more held-out scenarios diverged and every held-out mean at most cost_rate × f "
    "worse than the initial gains', f = 1 - w / w0 > 0 the attacked improvement"
)


class Check(NamedTuple):
    """The search that attacks every candidate, and the knob.

    Attributes:
        cost_rate: the nominal cost accepted per unit of attacked improvement.
        restarts: the search's uniform starting points (the same for every candidate).
        steps: its ascent steps from each.
        learning_rate: its Adam step in the box's coordinates (`experiments.worst_case`'s
            default).
        seed: of the starting points.
    """

    cost_rate: float
    restarts: int
    steps: int
    seed: int
    learning_rate: float = 0.2


def check_search(objective: Objective, check: Check):
    """params (m candidates stacked) -> (worst healthy ISE (m,), diverged (m,)):
    `check`'s search against each (`wmrjax.search.worst_case.worst_of_each`), over
    `paper_box()`, under the objective's settings."""
    space = paper_box()
    attack = Attack("ise", objective.controller, None, objective.settings)
    optimizer = optax.adam(check.learning_rate)
    step = ascent_of_each(attack, space, optimizer)
    key = jax.random.PRNGKey(check.seed)

    def search(params):
        return worst_of_each(step, optimizer, space, params, key, check.restarts, check.steps)

    return search


def nominal_changes(evaluation: dict, initial: dict) -> dict[str, float]:
    """Relative change of each held-out mean of an `evaluate` row against the initial
    gains' row, as the held-out report computes it (`tuning.evaluation.compare`: over
    the scenarios where both are defined; NaN where none is, or the mean was 0)."""
    names = [str(i) for i in range(len(initial["per_scenario"]["diverged"]))]
    report = compare(names, initial["per_scenario"], evaluation["per_scenario"])
    return {m: v["change"] for m, v in report["average"].items()}


def improvement(worst: float, initial_worst: float) -> float:
    """f = 1 − w / w₀: the fraction of the initial gains' attacked worst healthy ISE
    removed (1 where every rollout of theirs diverged, w₀ = -inf; 0 where w₀ = 0)."""
    if not np.isfinite(initial_worst):
        return 1.0
    return 1.0 - worst / initial_worst if initial_worst > 0 else 0.0


def choose(archive: list[Best], evaluate, space, search, check: Check, final_iteration: int):
    """(selection, θ): the candidate of `archive` that `--robust adversarial` returns.

    archive: the run's evaluated iterates, iteration 0 first; evaluate: θ -> the
    `tuning.evaluation.evaluate` row (cached); space: the parameters' `ParamSpace`;
    search: `check_search`'s;
    final_iteration: the run's last. selection is what result.json records: per
    candidate its held-out loss, nominal changes, attacked worst case, improvement
    and verdict ("candidates"), the criterion, and which was returned.
    """
    initial = evaluate(archive[0].theta)
    rows = []
    for entry in archive:
        row = evaluate(entry.theta)
        changes = nominal_changes(row, initial)
        rows.append(
            {
                "iteration": entry.iteration,
                "heldout_loss": entry.heldout_loss,
                "nominal_changes": changes,
                "heldout_diverged": row["heldout_diverged"],
                "attacked": entry.iteration == 0 or _may_qualify(row, changes, initial, check),
            }
        )
    attacked = [i for i, r in enumerate(rows) if r["attacked"]]
    params = jax.tree.map(
        lambda *x: jnp.stack(x), *[space.to_params(archive[i].theta) for i in attacked]
    )
    worst, diverged = search(params)
    for i, w, lost in zip(attacked, worst, diverged, strict=True):
        rows[i].update(attacked_worst=float(w), attack_diverged=bool(lost))
    initial_worst = rows[0]["attacked_worst"]
    for row in rows:
        row["verdict"] = _verdict(row, initial, initial_worst, check)
    qualified = [i for i, r in enumerate(rows) if r["verdict"] == "qualifies"]
    chosen = min(qualified, key=lambda i: rows[i]["attacked_worst"]) if qualified else 0
    iteration = rows[chosen]["iteration"]
    selection = {
        "criterion": CRITERION,
        "check": check._asdict(),
        "candidates": rows,
        "returned": "final" if iteration == final_iteration else f"iteration {iteration}",
        "iteration": iteration,
        "fallback": not qualified,
        "initial_heldout_loss": rows[0]["heldout_loss"],
        "final_heldout_loss": rows[-1]["heldout_loss"],
        "returned_heldout_loss": rows[chosen]["heldout_loss"],
    }
    if not qualified:
        selection["returned"] = "initial gains"
        selection["why"] = _why_none(rows, check)
    return selection, archive[chosen].theta


def _may_qualify(row: dict, changes: dict, initial: dict, check: Check) -> bool:
    """Whether a candidate could qualify at the largest improvement, f = 1 (a NaN
    change never does)."""
    cheap = all(c <= check.cost_rate for c in changes.values())
    return cheap and row["heldout_diverged"] <= initial["heldout_diverged"]


def _verdict(row: dict, initial: dict, initial_worst: float, check: Check) -> str:
    if row["iteration"] == 0:
        return "the initial gains"
    if row["heldout_diverged"] > initial["heldout_diverged"]:
        return "more held-out scenarios diverge"
    undefined = [m for m, c in row["nominal_changes"].items() if np.isnan(c)]
    if undefined:
        return f"held-out means undefined (NaN): {', '.join(undefined)}"
    if not row["attacked"]:
        return f"not attacked: a held-out mean worse by more than cost_rate = {check.cost_rate:g}"
    if row["attack_diverged"]:
        return "the attack found a divergence"
    if not np.isfinite(row["attacked_worst"]):
        return "the attack found no healthy rollout"
    f = improvement(row["attacked_worst"], initial_worst)
    row["improvement"] = f
    if not f > 0:
        return "no attacked improvement"
    over = {m: c for m, c in row["nominal_changes"].items() if c > check.cost_rate * f}
    if over:
        named = ", ".join(f"{m} {100 * c:+.1f} %" for m, c in over.items())
        return f"nominal cost above {100 * check.cost_rate * f:.2f} % (cost_rate × f): {named}"
    return "qualifies"


def _why_none(rows: list[dict], check: Check) -> str:
    """The reason no candidate qualified: the verdict of the most robust candidate that
    the attack left healthy, or where there is none, of the least costly one."""
    healthy = [r for r in rows[1:] if "improvement" in r]
    if healthy:
        best = min(healthy, key=lambda r: r["attacked_worst"])
        return (
            f"no evaluated iterate qualified; the most robust, iteration {best['iteration']} "
            f"(attacked worst ISE {best['attacked_worst']:.4g}, improvement "
            f"{best['improvement']:.2f}), was rejected: {best['verdict']}"
        )
    cheapest = min(rows[1:], key=lambda r: _largest(r["nominal_changes"]))
    return (
        "no evaluated iterate qualified; the one of least nominal cost, iteration "
        f"{cheapest['iteration']} ({worst_change(cheapest)}), was rejected: {cheapest['verdict']}"
    )


def _largest(changes: dict[str, float]) -> float:
    """The largest change, NaN counting as +inf (an undefined mean is the worst)."""
    return max(np.inf if np.isnan(c) else c for c in changes.values())


def worst_change(row: dict) -> str:
    """The held-out mean a candidate makes most worse, and by how much."""
    changes = row["nominal_changes"]
    metric = max(changes, key=lambda m: np.inf if np.isnan(changes[m]) else changes[m])
    return f"{metric} {100 * changes[metric]:+.1f} %"
