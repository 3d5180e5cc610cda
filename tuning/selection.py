"""Which gains a run returns: per tuner its final gains, or a fallback where those end
worse than the start (`select`); the held-out means they make worse and the warnings
that say so; and which tuner's gains are gains.json (`primary`)."""

from tuning.cli import FALLBACK
from tuning.harness import Best

WORSE_THAN_START = FALLBACK  # exit status of a run whose tuner ended worse than it started


def select(final_loss: float, initial_loss: float, best: Best) -> dict:
    """Which gains a method returns, as result.json's "selection" records it.

    Its final iterate, unless that is worse than the initial gains on the held-out
    loss (or not finite): then the `Best` evaluated iterate, the one with the lowest
    held-out loss (iteration 0 is the initial gains), a fallback. Where the fallback
    chose, the held-out set served as a validation set.
    """
    fallback = not final_loss <= initial_loss
    if not fallback:
        returned, iteration, loss = "final", None, final_loss
    else:
        returned = "initial gains" if best.iteration == 0 else "best evaluated iterate"
        iteration, loss = best.iteration, best.heldout_loss
    return {
        "returned": returned,
        "iteration": iteration,
        "fallback": fallback,
        "initial_heldout_loss": initial_loss,
        "final_heldout_loss": final_loss,
        "returned_heldout_loss": loss,
    }


def worse_metrics(report: dict) -> dict[str, float]:
    """The metrics whose held-out mean rose (relative change), and "diverged" (the
    number more) if more scenarios diverged, from a `compare` report."""
    worse = {m: v["change"] for m, v in report["average"].items() if v["change"] > 0}
    more = report["diverged"]["after"] - report["diverged"]["before"]
    return {**worse, "diverged": more} if more > 0 else worse


def warning_lines(name: str, selection: dict, worse: dict[str, float]) -> list[str]:
    """The lines that tell a user the returned gains are a fallback, or worse somewhere.

    name: the method; selection: its `select`, with "final_worse_metrics" after a
    fallback; worse: the `worse_metrics` of the returned gains at dt/4.
    """
    lines = []
    if selection["fallback"] and "why" in selection:  # --robust adversarial's own criterion
        lines.append(
            f"[{name}] WARNING: --robust adversarial returns the initial gains: "
            f"{selection['why']}; `python -m tuning.optimize` exits with status {WORSE_THAN_START}"
        )
    elif selection["fallback"]:
        final_worse = selection["final_worse_metrics"]
        lines.append(
            f"[{name}] WARNING: the tuner ended worse than it started: held-out loss "
            f"{selection['final_heldout_loss']:.4f} against {selection['initial_heldout_loss']:.4f}"
            + (f", worse at dt on {_named(final_worse)}" if final_worse else "")
            + f"; returned instead: the {selection['returned']} (iteration "
            f"{selection['iteration']}, held-out loss {selection['returned_heldout_loss']:.4f}); "
            f"`python -m tuning.optimize` exits with status {WORSE_THAN_START}"
        )
    if selection.get("unchanged"):
        why = (
            "no trial beat its first one, the initial gains, on its own batch"
            if name == "optuna"
            else "none of its steps moved them"
        )
        lines.append(
            f"[{name}] WARNING: the tuner returns the initial gains unchanged ({why}); "
            f"`python -m tuning.optimize` exits with status {WORSE_THAN_START}"
        )
    if worse:
        lines.append(f"[{name}] WARNING: the returned gains are worse at dt/4 on: {_named(worse)}")
    return lines


def _named(worse: dict[str, float]) -> str:
    return ", ".join(
        f"{m} (+{v} scenarios)" if m == "diverged" else f"{m} ({100 * v:+.1f} %)"
        for m, v in worse.items()
    )


def primary(methods: dict) -> str:
    """The method whose gains go to gains.json: the gradient tuner when it ran.

    methods: a dict keyed by the names of the methods that ran."""
    return "gradient" if "gradient" in methods else next(iter(methods))


def stem(name: str, methods: dict) -> str:
    """The file stem of a method's gains: gains for the primary method, else gains_<name>."""
    return "gains" if name == primary(methods) else f"gains_{name}"
