"""The verdict on an identification: a fit can be wrong while its solver succeeds.

`verdict` says whether a fit explains its log (residuals near the noise, predictions
better than the base's, no entry on its box, a solver that converged), whether the log
determines the robot (no two local solves equally good with other dynamics; standard
errors of the dynamics within a few per cent), and whether it carries to windows it was
not fitted on (held-out residuals near the fitted ones); and, if not, why and what to
try; `failure_causes` reads it back from an identified.json.
"""

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from wmrjax.identification.dynamics import DYNAMICS
from wmrjax.identification.prediction import PREDICTION_HORIZON
from wmrjax.identification.windows import STATE

if TYPE_CHECKING:  # the result holds its verdict: imported for the annotation only
    from wmrjax.identification.result import Identification

RESIDUAL_LIMIT = 1.5  # noise levels: a channel whose residual RMS is above it is not explained
PREDICTION_GAIN = 0.5  # the fit's prediction error must be at most this fraction of the base's
# two local solves whose costs ½‖r‖² differ by less than this many residual variances
# are indistinguishable (Δχ² < 4: two standard deviations); if their dynamics differ by
# more than AMBIGUITY_SPREAD (relative), the log does not determine the robot
AMBIGUITY_COST = 2.0
AMBIGUITY_SPREAD = 0.05
HELD_OUT_RATIO = 1.25  # a held-out channel's residual RMS above this × the fitted ones': overfit
DYNAMICS_PRECISION = 0.025  # relative standard error of M's entries and B's: 1.96 σ ≈ 5 %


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
    "ambiguous": "a log that excites the robot more (turning, speed changes, torques that "
    "vary), or fewer leaves (--params), or a --base whose robot is known to be near",
    "held out": "fewer knots (--knots COUNT), fewer leaves (--params), or a longer log",
    "imprecise": "a longer log, one that excites the robot more, or less noise; the "
    "standard errors say how far the robot may be",
}  # what to try, by cause (tuning.identify's flags)


def verdict(fit: "Identification") -> Verdict:
    """Whether `fit` explains its log. It is failed, with a cause for each, where:
    a channel's residual RMS is above `RESIDUAL_LIMIT` noise levels; its
    `PREDICTION_HORIZON` s prediction error is not at most `PREDICTION_GAIN` × the
    base's (unless the base's residuals are all within `RESIDUAL_LIMIT`: the base
    already explains the log); an identifiable entry is on its box; two local solves
    are within `AMBIGUITY_COST` residual variances of each other with dynamics more than
    `AMBIGUITY_SPREAD` apart; a held-out window's channel is above `HELD_OUT_RATIO` × the
    fitted ones' (or 1); a dynamics entry's relative standard error is above
    `DYNAMICS_PRECISION`; or the solver stopped at its evaluation limit. A log without a
    prediction is judged on the rest; a fit without starts or held-out windows, on the
    rest too."""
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
    ambiguous = _ambiguity(fit)
    if ambiguous:
        causes.append(ambiguous)
        kinds.append("ambiguous")
    held = getattr(fit, "held_out_rms_sigma", None)
    fitted = getattr(fit, "fitted_rms_sigma", None)
    if held is not None and fitted is not None:
        over = [
            f"{name} {h:.3g} against {f:.3g}"
            for name, h, f in zip(STATE, held, fitted, strict=True)
            if not h <= HELD_OUT_RATIO * max(f, 1.0)  # NaN too
        ]
        if over:
            causes.append(
                f"held-out windows' residual RMS above {HELD_OUT_RATIO:g} × the fitted "
                f"windows' (noise levels): {', '.join(over)}: the fit does not carry to "
                "windows it did not see (overfit)"
            )
            kinds.append("held out")
    loose = _imprecise(fit)
    if loose:
        causes.append(loose)
        kinds.append("imprecise")
    if not fit.converged:
        causes.append(
            f"the solver stopped at its evaluation limit before converging ({fit.evaluations} "
            "evaluations in all)"
        )
        kinds.append("solver")
    advice = "; ".join(f"{kind}: {_ADVICE[kind]}" for kind in kinds)
    return Verdict(bool(causes), tuple(causes), advice, tuple(notes))


def _ambiguity(fit) -> str:
    """The cause where two local solves are indistinguishable in cost but not in
    dynamics ("" where not, or with fewer than two)."""
    starts = [s for s in getattr(fit, "starts", ()) if np.isfinite(s.cost)]
    if len(starts) < 2:
        return ""
    dof = max(int(getattr(fit, "degrees_of_freedom", 0)), 1)
    best = min(starts, key=lambda s: s.cost)
    variance = max(2 * best.cost / dof, 1.0)  # of a residual over noise, at least 1
    for other in starts:
        if other is best or other.cost - best.cost > AMBIGUITY_COST * variance:
            continue
        spread = np.abs(np.asarray(other.dynamics) / np.asarray(best.dynamics) - 1)
        if np.nanmax(spread) > AMBIGUITY_SPREAD:
            worst = int(np.nanargmax(spread))
            return (
                f"the log does not determine the robot: local solves from "
                f"'{best.label}' and '{other.label}' fit it equally well (costs "
                f"{best.cost:.6g} and {other.cost:.6g}) with {DYNAMICS[worst]} "
                f"{best.dynamics[worst]:.4g} and {other.dynamics[worst]:.4g} "
                f"({100 * spread[worst]:.0f} % apart)"
            )
    return ""


def _imprecise(fit) -> str:
    """The cause where an identifiable dynamics entry's relative standard error is above
    `DYNAMICS_PRECISION` ("" where none is, or where the fit holds no dynamics)."""
    values = getattr(fit, "dynamics", None)
    errors = getattr(fit, "dynamics_stderr", None)
    if values is None or errors is None:
        return ""
    loose = [
        f"{name} {100 * e / abs(v):.3g} %"
        for name, v, e in zip(DYNAMICS, values, errors, strict=True)
        if np.isfinite(e) and v != 0 and e > DYNAMICS_PRECISION * abs(v)
    ]
    if not loose:
        return ""
    return (
        f"the log does not pin the robot to 5 %: relative standard errors above "
        f"{100 * DYNAMICS_PRECISION:g} % (1.96 σ ≈ 5 %): {', '.join(loose)}"
    )


def failure_causes(data) -> list[str]:
    """The causes of an identified.json's failed verdict (data: its JSON value); [] where
    it passed, or holds no verdict (a plain scenario file)."""
    judged = (data.get("verdict") if isinstance(data, dict) else None) or {}
    return list(judged.get("causes") or ["failed"]) if judged.get("failed") else []
