"""The printed report of a run: the FL baseline, each tuner's held-out loss, means, worst
scenarios, per-scenario table and dt/4 check, and the comparison of the tuners."""

import numpy as np

from tuning.evaluation import METRICS, mean_of_defined
from tuning.robust_choice import worst_change

STAR_LEGEND = "* a named scenario outside the ranges of wmrjax.SampleRanges()"


def format_baseline(fl: dict, names: list[str]) -> str:
    """The baseline, FL with the initial gains, on the held-out set, in one line.

    fl: its `tuning.evaluation.user_metrics`; names: the held-out scenarios'."""
    lost = int(np.sum(fl["diverged"]))
    torque, error = (mean_of_defined(fl[m]) for m in ("rms_torque", "whole_error"))
    return (
        f"baseline: feedback linearization (FL) with the initial gains diverges on {lost} of "
        f"{len(names)} held-out scenarios; over their healthy windows, RMS torque "
        f"{torque:.4g} N·m, ∫‖e‖²dt {error:.4g} m²·s"
    )


def format_loss(name: str, result: dict) -> str:
    """A method's held-out loss before and after, from its entry of result.json's "methods"."""
    return (
        f"[{name}] held-out loss {result['heldout_loss_before']:.4f} -> "
        f"{result['heldout_loss_after']:.4f} ({100 * result['heldout_loss_change']:+.1f} %)"
    )


def format_report(report: dict, label: str) -> str:
    """The means over the held-out scenarios of a `compare` report, a line per metric."""
    lines = [f"{label}: mean over the held-out scenarios (before -> after, change of the mean)"]
    for m, v in report["average"].items():
        lines.append(
            f"  {m:18s} {v['before']:10.4g} -> {v['after']:10.4g}  {100 * v['change']:+6.1f} %"
        )
    d = report["diverged"]
    lines.append(f"  {'diverged':18s} {d['before']:10d} -> {d['after']:10d}")
    return "\n".join(lines)


def format_worst(report: dict) -> str:
    """The worst scenario per metric of a `compare` report, one line each, then the
    diverged scenarios by name (a metric covers only a rollout's healthy window)."""
    worst = report["worst"]
    lines = [
        "worst scenario per metric (before -> after, change of the worst; "
        "[where the initial gains were worst: after])"
    ]
    for m in METRICS:
        w = worst[m]
        lines.append(
            f"  {m:18s} worst before {w['before']:.4g} ({w['before_scenario']}) -> after "
            f"{w['after']:.4g} ({w['after_scenario']})  {100 * w['change']:+.1f} %  "
            f"[{w['before_scenario']}: {w['after_on_before_scenario']:.4g}]"
        )
    d = worst["diverged"]
    lines.append(
        f"  {'diverged':18s} before: {', '.join(d['before']) or 'none'} -> "
        f"after: {', '.join(d['after']) or 'none'}"
    )
    return "\n".join(lines + star_legend(report["per_scenario"]))


def format_scenarios(report: dict) -> str:
    """Every metric per held-out scenario of a `compare` report, before -> after."""
    lines = [
        "per scenario, at dt/4 (before -> after):",
        f"  {'scenario':18s} " + " ".join(f"{m:^22s}" for m in METRICS),
    ]
    for name, row in report["per_scenario"].items():
        cells = " ".join(f"{row[m]['before']:10.4g}->{row[m]['after']:<10.4g}" for m in METRICS)
        lines.append(f"  {name:18s} {cells}{'  DIVERGED' if row['diverged']['after'] else ''}")
    return "\n".join(lines + star_legend(report["per_scenario"]))


def star_legend(names) -> list[str]:
    """The line that explains a * after a scenario name, where one has it."""
    return [f"  {STAR_LEGEND}"] if any(name.endswith("*") for name in names) else []


def format_dt_check(name: str, check: dict) -> str:
    """A method's `tuning.dt_check.dt_check` in one line."""
    worst = check["worst"]
    verdict = "WARNING: an integration artefact" if check["artefact"] else "ok"
    moved = f"{100 * check['relative_change'][worst]:.2f} % ({worst})" if worst else "n/a"
    return f"[{name}] dt/4 check: the averages move by at most {moved}: {verdict}"


def format_comparison(comparison: dict) -> str:
    """The comparison of the two tuners (`tuning.comparison.compare_tuners`) as lines of
    wall times to each best held-out loss."""
    best = comparison["best_heldout"]
    tol = f"{100 * comparison['reach_tolerance']:g} %"

    def times(reach: dict) -> str:
        def at(r):
            return "never" if r is None else f"{r['elapsed_s']:.1f} s (iteration {r['iteration']})"

        return f"within {tol}: {at(reach['within_tolerance'])}; reached: {at(reach['reached'])}"

    lines = [
        f"comparison: best held-out loss gradient {best['gradient']:.4f}, "
        f"cmaes {best['cmaes']:.4f}; wall time to reach"
    ]
    for who, key, whose in (
        ("gradient", "gradient_to_reach_cmaes_best", "cmaes's best"),
        ("cmaes", "own_best_at", "its own best"),
        ("cmaes", "cmaes_to_reach_gradient_best", "gradient's best"),
        ("gradient", "own_best_at", "its own best"),
    ):
        reach = comparison[key][who] if key == "own_best_at" else comparison[key]
        lines.append(f"  {who} to {whose}: {times(reach)}")
    return "\n".join(lines)


def format_robust_choice(name: str, selection: dict) -> str:
    """The candidates of --robust adversarial (`tuning.robust_choice.choose`), a line each:
    held-out loss, the largest nominal change, attacked worst ISE, f and the verdict."""
    check = selection["check"]
    lines = [
        f"[{name}] --robust adversarial's choice: {selection['criterion']}; cost_rate "
        f"{check['cost_rate']:g}; the attack: {check['restarts']} starts × "
        f"{check['steps']} steps over experiments.worst_case's paper box"
    ]
    for row in selection["candidates"]:
        attacked = ""
        if row["attacked"]:
            lost = " diverged" if row["attack_diverged"] else ""
            attacked = f", worst ISE {row['attacked_worst']:.4g}{lost}"
        f = f" f {row['improvement']:+.2f}" if "improvement" in row else ""
        lines.append(
            f"  it {row['iteration']:3d} held-out loss {row['heldout_loss']:.4f}, most worse "
            f"{worst_change(row)}{attacked}{f}: {row['verdict']}"
        )
    lines.append(f"  returned: {selection['returned']}")
    return "\n".join(lines)
