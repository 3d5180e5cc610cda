"""The steps after a run's results are written: the export of the returned gains and
the plots, each tried even if another failed."""

import time
from pathlib import Path

from tuning.config import TuneConfig
from tuning.evaluation import METRICS, paper_run
from tuning.outputs import plot_losses, plot_metric_changes, plot_paper_tracking
from tuning.selection import primary
from wmrjax import Robust, scenario_at
from wmrjax.identification.task import estimate_source
from wmrjax.io.export import export_all
from wmrjax.params.space import load_json

# the units of the controller model's fields (`wmrjax.RobotParams`), in the exports' header
MODEL_UNITS = {"m_g": "kg", "i_g": "kg·m²", "a": "m", "c": "m", "m_w": "kg", "i_w": "kg·m²"}
MODEL_UNITS |= {"i_d": "kg·m²", "b": "m", "r": "m", "torque_limit": "N·m"}


def controller_model(config: TuneConfig, heldout) -> dict:
    """The controller model the gains were tuned with (result.json's "controller_model"):
    {"source": in words, "estimate": {`RobotParams` field: value} or None where it is
    drawn per scenario (the ranges' estimate_factor, without --scenario)}."""
    path = config.data.scenario
    if path is None:
        low, high = config.data.ranges["estimate_factor"]
        source = (
            f"the default: drawn per scenario, each mass and inertia {low:g}-{high:g} x the "
            "nominal robot's (ranges.estimate_factor), its geometry nominal"
        )
        return {"source": source, "estimate": None}
    estimate = scenario_at(heldout, 0).estimate  # the scenario's; draws vary its spread only
    source = estimate_source(load_json(path, lambda data: data), path)
    return {"source": source, "estimate": {k: float(v) for k, v in estimate._asdict().items()}}


def model_header(model: dict) -> str:
    """The exports' header lines that name the controller model (`controller_model`)."""
    lines = [f"tuned with the controller model (scenario.estimate): {model['source']}"]
    if model["estimate"] is not None:
        values = [f"{k} {v:.6g} {MODEL_UNITS[k]}" for k, v in model["estimate"].items()]
        lines.append("  " + ", ".join(values))
    return "\n".join(lines)


def after_run(
    config: TuneConfig,
    out: Path,
    controller,
    objective,
    heldout,
    params0,
    returned,
    reports,
    histories,
) -> list[tuple[str, Exception | None]]:
    """The export of the primary method's gains (the YAML files' header names the
    controller model they were tuned with: `model_header`) and the plots; [(what,
    exception or None)].

    returned: each method's returned parameters; reports: each method's `compare`
    report at dt/4; histories: each method's history rows.
    """
    steps = []

    def attempt(what: str, step) -> None:
        try:
            step()
            steps.append((what, None))
        except Exception as exc:  # the results are written: report the step, lose nothing
            steps.append((what, exc))

    space, chosen, output = objective.space, primary(returned), config.output
    if output.export:
        header = f"tuned by wmrjax ({chosen}) on {time.strftime('%Y-%m-%d')}; {output.out}\n"
        header += model_header(controller_model(config, heldout))
        units = None if isinstance(controller, Robust) else {}  # Gains' units: robust only
        attempt(
            f"--export {output.export}",
            lambda: export_all(
                space.to_dict(returned[chosen]),
                out,
                output.export,
                node=output.ros_node,
                header=header,
                comments=units,
            ),
        )
    if output.plots:
        attempt(
            "the plots",
            lambda: plots(config, out, objective, heldout, params0, returned, reports, histories),
        )
    return steps


def plots(config: TuneConfig, out: Path, objective, heldout, params0, returned, reports, histories):
    """The loss curves; the paper scenario tracked before and after, and the metric
    changes, per method."""
    plot_losses(out / "loss_curves.png", histories)
    paper = scenario_at(heldout, 0)  # the paper's, or --scenario's
    title = "paper scenario (Section 4)" if config.data.scenario is None else config.data.scenario
    before = paper_run(params0, paper, objective)
    for name, params in returned.items():
        after = paper_run(params, paper, objective)
        plot_paper_tracking(out / f"paper_tracking_{name}.png", before, after, title)
        plot_metric_changes(out / f"metric_changes_{name}.png", reports[name], METRICS)
