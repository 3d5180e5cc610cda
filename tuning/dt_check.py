"""The dt/4 check: how far the tuned gains' held-out averages move when the step is
quartered; more than DT_CHECK_TOLERANCE flags an integration artefact."""

import math

from tuning.evaluation import METRICS

DT_CHECK_TOLERANCE = 0.02  # relative change of an average metric at dt/4 that flags an artefact


def dt_check(coarse: dict, fine: dict) -> dict:
    """Relative change of each average metric of the tuned gains from dt to dt/4
    (NaN for a metric undefined on every scenario, e.g. when all diverged).

    coarse, fine: the "average" of a `tuning.evaluation.compare` report at dt and at dt/4.
    """
    change = {m: _relative_change(fine[m]["after"], coarse[m]["after"]) for m in METRICS}
    defined = {m: c for m, c in change.items() if not math.isnan(c)}
    worst = max(defined, key=defined.get) if defined else None
    return {
        "relative_change": change,
        "worst": worst,
        "artefact": bool(worst is not None and change[worst] > DT_CHECK_TOLERANCE),
    }


def _relative_change(fine: float, coarse: float) -> float:
    """|fine/coarse - 1|; NaN if either is NaN, 0 when both are 0, inf when only coarse is."""
    if math.isnan(fine) or math.isnan(coarse):
        return math.nan
    if coarse == 0:
        return 0.0 if fine == 0 else math.inf
    return abs(fine / coarse - 1)
