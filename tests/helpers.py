"""What the tests repeat, written once: pytrees compared leaf by leaf, central differences,
the independent reference solution (scipy's DOP853), the rollouts a tuner's loss runs, a
command line's exit status, its
files (an output directory filled beforehand, a gains file, JSON results), scenarios (the
paper's with a part changed, the logs' robot), and Python subprocesses that choose their
own devices."""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from scipy.integrate import solve_ivp

import wmrjax as w
from wmrjax.model.signals import signals_at
from wmrjax.sim.rollout import LoopState, closed_loop

# `python -m experiments.paper_figures`'s runs, in order, before the tuned or custom ones
PAPER_FIGURES_RUNS = ("robust, smooth layers", "robust, paper layers", "FL", "FL, guard only")


def flat(tree) -> np.ndarray:
    """Every leaf of a pytree, raveled and concatenated in leaf order."""
    return np.concatenate([np.ravel(np.asarray(leaf)) for leaf in jax.tree.leaves(tree)])


def assert_finite(tree) -> None:
    """Every entry of every leaf of a pytree is finite; a failure names the leaves."""
    leaves = jax.tree_util.tree_leaves_with_path(tree)
    bad = [jax.tree_util.keystr(path) for path, leaf in leaves if not np.all(np.isfinite(leaf))]
    assert not bad, f"not finite: {bad}"


def _leaf_pairs(actual, desired):
    """(path, actual leaf, desired leaf) of two pytrees of one structure and leaf shapes."""
    assert jax.tree.structure(actual) == jax.tree.structure(desired)
    pairs = zip(jax.tree_util.tree_leaves_with_path(actual), jax.tree.leaves(desired), strict=True)
    for (path, a), b in pairs:
        name = jax.tree_util.keystr(path)
        assert np.shape(a) == np.shape(b), (name, np.shape(a), np.shape(b))
        yield name, a, b


def assert_trees_equal(actual, desired) -> None:
    """The same structure and shapes, and each leaf equal to the bit (NaN equal to NaN)."""
    for name, a, b in _leaf_pairs(actual, desired):
        np.testing.assert_array_equal(a, b, err_msg=name)


def assert_trees_close(actual, desired, rtol: float = 1e-12, atol: float = 0.0) -> None:
    """The same structure and shapes, and each leaf within rtol and atol
    (`np.testing.assert_allclose`, NaN equal to NaN)."""
    for name, a, b in _leaf_pairs(actual, desired):
        np.testing.assert_allclose(a, b, rtol=rtol, atol=atol, err_msg=name)


def central_difference(f, x, h: float):
    """(f(x + h) - f(x - h)) / 2h: the derivative of f at x to O(h²)."""
    return (f(x + h) - f(x - h)) / (2 * h)


def directional_difference(f, tree, direction, h: float) -> float:
    """The central difference of a scalar f along `direction` (a pytree like `tree`):
    the derivative that ⟨∇f(tree), direction⟩ must equal."""

    def along(step):
        return float(f(jax.tree.map(lambda x, d: x + step * d, tree, direction)))

    return central_difference(along, 0.0, h)


def dop853(controller, params, scenario, settings, event=None):
    """The closed loop that `wmrjax.rollout` steps with RK4, solved instead by scipy's
    adaptive DOP853 (rtol 1e-10, atol 1e-12) from the rollout's initial state, over
    [0, settings.t_final] s: the independent reference.

    settings: a `wmrjax.Settings` (its plant, saturation and cost; its dt is not used).
    event: None, or g(t, LoopState) -> a scalar; the solve stops where it falls through 0.
    Returns (scipy's solution, a function from one of its flat states to the `LoopState`).
    """
    zero = jnp.zeros(())
    state0 = controller.init_state(params, scenario.estimate)
    start, unravel = ravel_pytree(LoopState(scenario.pose0, jnp.zeros(2), state0, zero, zero, zero))
    field = closed_loop(controller, settings.plant, settings.saturation)
    args = (params, scenario, settings.cost)
    rate = jax.jit(
        lambda t, y: ravel_pytree(field(signals_at(scenario, t), unravel(y), args)[0])[0]
    )
    options = {}
    if event is not None:
        crossing = jax.jit(lambda t, y: event(t, unravel(y)))

        def stop(t, y):
            return float(crossing(t, jnp.asarray(y)))

        stop.terminal, stop.direction = True, -1
        options["events"] = stop
    solution = solve_ivp(
        lambda t, y: np.asarray(rate(t, jnp.asarray(y))),
        (0.0, settings.t_final),
        np.asarray(start),
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        **options,
    )
    assert solution.success, solution.message
    return solution, lambda y: unravel(jnp.asarray(y))


def count_rollouts(monkeypatch) -> list[int]:
    """Count the scenario-rollouts that `tuning.objective.batch_loss` runs, as the compiled
    program runs them (a black-box tuner's population calls it): each call appends its
    batch size to the list returned."""
    import tuning.objective

    ran, loss_of = [], tuning.objective.batch_loss

    def counted(theta, scenarios, reference, objective):
        loss, (terms, costs) = loss_of(theta, scenarios, reference, objective)
        jax.debug.callback(lambda diverged: ran.append(np.size(diverged)), costs.diverged)
        return loss, (terms, costs)

    monkeypatch.setattr(tuning.objective, "batch_loss", counted)
    return ran


def exit_status(main, argv) -> int:
    """The code of the SystemExit that main(argv) raises (the test fails if none is)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return exit_info.value.code


def read_json(path):
    """The JSON document in a file."""
    return json.loads(Path(path).read_text())


def write_files(directory, contents: dict) -> Path:
    """Each {relative path: text} written below directory, folders made as needed (an
    output directory that earlier runs or the user filled); returns the directory."""
    directory = Path(directory)
    for name, text in contents.items():
        (directory / name).parent.mkdir(parents=True, exist_ok=True)
        (directory / name).write_text(text)
    return directory


def paper_gains_file(path) -> Path:
    """`Gains.paper()` saved as JSON at path; returns the path."""
    w.Gains.paper().save(path)
    return Path(path)


def logged_scenario():
    """The scenario of the project's own logs: the paper's robot 1.3 times as heavy, on a
    figure eight (turning excites B(v)), under the paper's slips."""
    paper = w.figure_eight(w.paper_scenario())
    return paper._replace(robot=paper.robot.scaled_inertia(1.3))


def with_slip(scenario, **fields):
    """The scenario with those fields of its slip replaced."""
    return scenario._replace(slip=scenario.slip._replace(**fields))


def with_target(scenario, **fields):
    """The scenario with those fields of its target replaced."""
    return scenario._replace(target=scenario.target._replace(**fields))


def python_env() -> dict:
    """This process's environment without XLA_FLAGS: a child process sets its own devices."""
    return {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}


def run_python(*args: str, **options) -> subprocess.CompletedProcess:
    """`python *args` in `python_env()`, its output captured as text; options go to
    `subprocess.run`."""
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, env=python_env(), **options
    )


def run_optimize(args, out) -> tuple[subprocess.CompletedProcess, dict]:
    """(the finished process, its result.json) of `python -m tuning.optimize *args --out
    out`, run as a user runs it: in its own process, where `configure_cpu` makes every
    core a device and each rollout loop one kernel (a test's process, whose JAX backend
    has started, keeps one device and dispatches loops an operation at a time)."""
    proc = run_python("-m", "tuning.optimize", *args, "--out", str(out), timeout=900)
    result_file = Path(out) / "result.json"
    assert result_file.exists(), proc.stderr[-3000:]
    return proc, read_json(result_file)
