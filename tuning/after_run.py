"""The steps after a run's results are written: the export of the returned gains and
the plots, each tried even if another failed."""

import time
from pathlib import Path

from tuning.config import TuneConfig
from tuning.evaluation import METRICS, paper_run
from tuning.outputs import plot_losses, plot_metric_changes, plot_paper_tracking
from tuning.selection import primary
from wmrjax import Robust, scenario_at
from wmrjax.io.export import export_all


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
    """The export of the primary method's gains and the plots; [(what, exception or None)].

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
        header = f"tuned by wmrjax ({chosen}) on {time.strftime('%Y-%m-%d')}; {output.out}"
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
