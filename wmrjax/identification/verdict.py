"""The verdict on an identification: a fit can be wrong while its solver succeeds.

`verdict` says whether a fit explains its log (residuals near the noise, predictions
better than the base's, no entry on its box, a solver that converged) and, if not, why
and what to try; `failure_causes` reads it back from an identified.json.
"""

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from wmrjax.identification.prediction import PREDICTION_HORIZON
from wmrjax.identification.windows import STATE

if TYPE_CHECKING:  # the result holds its verdict: imported for the annotation only
    from wmrjax.identification.result import Identification

RESIDUAL_LIMIT = 1.5  # noise levels: a channel whose residual RMS is above it is not explained
PREDICTION_GAIN = 0.5  # the fit's prediction error must be at most this fraction of the base's


class Verdict(NamedTuple):
    """Whether an identification explains its log (`verdict`).

    Attributes:
        failed: True where any cause holds: the fit must not be used as the robot.
        causes: one sentence per reason it failed (empty if it did not).
        advice: what to try, by cause ("residuals: ...; solver: ..."; "" if none), in
            tuning.identify's flags.
        notes: what could not be judged (a log too short for a prediction).
    """

    failed: bool
    causes: tuple[str, ...]
    advice: str
    notes: tuple[str, ...]


_ADVICE = {
    "residuals": "knots for slips of a shape the sinusoids cannot hold (--knots COUNT), "
    "another --plant, and check the log's units (s, m, rad, rad/s, N·m) and noise levels "
    "(--pose-noise, --heading-noise, --wheel-speed-noise)",
    "prediction": "knots (--knots), another --plant, or a --base nearer the robot",
    "box": "a --base nearer the robot (a mass or inertia may move from 1/100 to 100 times "
    "the base's), or a model that can explain the log (--knots, --plant)",
    "solver": "more --max-evaluations, or a --base nearer the robot",
}  # what to try, by cause (tuning.identify's flags)


def verdict(fit: "Identification") -> Verdict:
    """Whether `fit` explains its log. It is failed, with a cause for each, where:
    a channel's residual RMS is above `RESIDUAL_LIMIT` noise levels; its
    `PREDICTION_HORIZON` s prediction error is not at most `PREDICTION_GAIN` × the
    base's (unless the base's residuals are all within `RESIDUAL_LIMIT`: the base
    already explains the log); an identifiable entry is on its box; or the solver
    stopped at its evaluation limit. A log without a prediction is judged on the rest."""
    causes, kinds, notes = [], [], []
    high = [
        f"{name} {value:.3g}"
        for name, value in zip(STATE, fit.residual_rms_sigma, strict=True)
        if not value <= RESIDUAL_LIMIT  # NaN too
    ]
    if high:
        causes.append(f"residual RMS above {RESIDUAL_LIMIT} noise levels: {', '.join(high)}")
        kinds.append("residuals")
    base_explains = bool(np.all(fit.base_residual_rms_sigma <= RESIDUAL_LIMIT))
    p = fit.prediction
    if p is None:
        notes.append(
            f"no {PREDICTION_HORIZON:g} s prediction: the log holds no {PREDICTION_HORIZON:g} s "
            "segment whose torques it resolves; judged on the rest"
        )
    elif not base_explains and not p.identified_m <= PREDICTION_GAIN * p.base_m:
        worst = float(np.max(fit.base_residual_rms_sigma))
        causes.append(
            f"{p.horizon_s:g} s prediction error {p.identified_m:.4g} m, not at most "
            f"{PREDICTION_GAIN:g} of the base's {p.base_m:.4g} m (whose residuals reach "
            f"{worst:.3g} noise levels)"
        )
        kinds.append("prediction")
    bounded = [
        f"{name} = {value:.4g}"
        for name, value, on, seen in zip(
            fit.names, fit.estimate, fit.at_bound, fit.identifiable, strict=True
        )
        if on and seen
    ]
    if bounded:
        causes.append(f"on the box: {', '.join(bounded)}")
        kinds.append("box")
    if not fit.converged:
        causes.append(
            f"the solver stopped at its evaluation limit ({fit.evaluations}) before converging"
        )
        kinds.append("solver")
    advice = "; ".join(f"{kind}: {_ADVICE[kind]}" for kind in kinds)
    return Verdict(bool(causes), tuple(causes), advice, tuple(notes))


def failure_causes(data) -> list[str]:
    """The causes of an identified.json's failed verdict (data: its JSON value); [] where
    it passed, or holds no verdict (a plain scenario file)."""
    judged = (data.get("verdict") if isinstance(data, dict) else None) or {}
    return list(judged.get("causes") or ["failed"]) if judged.get("failed") else []
