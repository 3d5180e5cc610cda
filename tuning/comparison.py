"""The race between the two tuners (--method both): each one's best held-out loss, and
when (wall time, rollouts, iteration) each reaches the other's best and its own."""

REACH_TOLERANCE = 0.02  # the comparison also times "within 2 % of the other's best"


def compare_tuners(histories: dict[str, list[dict]]) -> dict:
    """Each tuner's best held-out loss, and the wall time (rollouts, iteration) at which
    each tuner first reaches the other's best and its own: within REACH_TOLERANCE, and
    at or below it. histories: the "gradient" and "cmaes" rows of `tuning.harness.run`."""
    best = {name: _best_heldout(h) for name, h in histories.items()}
    return {
        "best_heldout": best,
        "reach_tolerance": REACH_TOLERANCE,
        "gradient_to_reach_cmaes_best": _reach_both(histories["gradient"], best["cmaes"]),
        "cmaes_to_reach_gradient_best": _reach_both(histories["cmaes"], best["gradient"]),
        "own_best_at": {name: _reach_both(h, best[name]) for name, h in histories.items()},
    }


def _reach(history: list[dict], target: float, tolerance: float) -> dict | None:
    """Rollouts, seconds and iteration at the first held-out evaluation at or below
    target·(1 + tolerance); None if there is none."""
    for row in history:
        if "heldout_loss" in row and row["heldout_loss"] <= target * (1 + tolerance):
            return {
                "rollouts": row["rollouts"],
                "elapsed_s": row["elapsed_s"],
                "iteration": row["iteration"],
            }
    return None


def _reach_both(history: list[dict], target: float) -> dict:
    """`_reach` within REACH_TOLERANCE of target, and at or below it ("reached")."""
    return {
        "within_tolerance": _reach(history, target, REACH_TOLERANCE),
        "reached": _reach(history, target, 0.0),
    }


def _best_heldout(history: list[dict]) -> float:
    return min(row["heldout_loss"] for row in history if "heldout_loss" in row)
