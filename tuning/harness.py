"""The shared tuning loop: steps, periodic held-out evaluation, history, checkpoints."""

import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from tuning.tuner import Method, StepInfo
from wmrjax import ParamSpace

CHECKPOINT = "checkpoint_{}.pkl"


class Best(NamedTuple):
    """An evaluated iterate (iteration 0: the initial one); `Run.best` is the one with
    the lowest held-out loss."""

    iteration: int
    theta: Any
    heldout_loss: float


class Run(NamedTuple):
    """What `run` returns: the method's final theta, the history rows, the `Best`, and
    every evaluated iterate in order (`archive`, each a `Best` of its own: iteration,
    theta, held-out loss; the first is theta0)."""

    theta: Any
    history: list[dict]
    best: Best
    archive: list[Best]


def _legend_columns() -> tuple[str, ...]:
    """The history's own columns, besides the parameters' and the evaluation's."""
    return (*StepInfo._fields, "iteration", "elapsed_s", "eval_s", "heldout_loss")


def _legend(method: str) -> str:
    """What the columns of `_progress` mean, printed once before the first line."""
    loss = (
        "its best candidate's objective on this generation's training batch"
        if method in ("cmaes", "optuna")
        else "objective on this step's training batch, |g| = its gradient norm before "
        "clipping, skip = updates skipped so far for a non-finite gradient"
    )
    return (
        f"[{method}] each line: loss = {loss} (each term of the objective is about 1 for "
        "the initial gains); heldout = the held-out objective of the gains shown, every "
        "--eval-every; div = training scenarios that diverged; then the gains the method "
        "would return now (the gradient tuner: the running mean of its iterates once "
        "averaging starts; Optuna: its best trial so far), the time since the start and "
        "the time left at this pace"
    )


def _progress(method: str, row: dict, names, left_s: float) -> str:
    gains = " ".join(f"{n}={row[n]:.3g}" for n in names)
    held = f" heldout {row['heldout_loss']:.4f}" if "heldout_loss" in row else ""
    grad = "" if np.isnan(row["grad_norm"]) else f" |g| {row['grad_norm']:.2e}"
    return (
        f"[{method}] it {row['iteration']:3d} loss {row['loss']:.4f}{held}{grad} "
        f"div {row['diverged']} skip {row['skipped']} | {gains} | {row['elapsed_s']:.1f}s, "
        f"~{left_s:.0f}s left"
    )


def run(
    method: Method,
    theta0,
    *,
    space: ParamSpace,
    iterations: int,
    train_batch: Callable[[int], object],
    evaluate: Callable[[object], dict],
    eval_every: int,
    checkpoint_every: int,
    out_dir: Path,
    resume: bool = False,
    time_budget: float | None = None,
    log: Callable[[str], None] = print,
) -> Run:
    """Run `iterations` steps of `method`; returns its final theta, the history rows,
    the `Best` evaluated iterate and all of them (a `Run`).

    space: the parameters' space; the rows have a column per entry (`ParamSpace.columns`).
    Row 0 is the evaluation of theta0. Each row's elapsed_s is the time since the
    start (s), eval_s the part of it spent on held-out evaluations. time_budget (s): stop
    after the iteration during which the tuning time, elapsed_s - eval_s, passes it; that
    iteration is evaluated and checkpointed as a last one is. With `resume`, the latest
    checkpoint of this method in out_dir is restored and the run continues where it
    stopped.
    """
    reserved = set(_legend_columns()) & set(space.names())
    if reserved:
        raise ValueError(f"parameter names {sorted(reserved)} are columns of the history")
    path = out_dir / CHECKPOINT.format(method.name)
    if resume and path.exists():
        with open(path, "rb") as f:
            saved = pickle.load(f)
        state, start, history = saved["state"], saved["iteration"], saved["history"]
        best = saved["best"] if "best" in saved else _best_of(history, space)  # older
        archive = saved["archive"] if "archive" in saved else _archive_of(history, space)
        log(f"[{method.name}] resumed from {path} at iteration {start}")
    else:
        state, start = method.init(theta0), 0
        first = {
            "iteration": 0,
            "loss": float("nan"),
            "grad_norm": float("nan"),
            "skipped": 0,
            "diverged": 0,
            "rollouts": 0,
            "elapsed_s": 0.0,
            "eval_s": 0.0,
        }
        history = [{**first, **space.columns(theta0), **_scalars(evaluate(theta0))}]
        best = Best(0, theta0, history[0]["heldout_loss"])
        archive = [best]
    log(_legend(method.name))
    elapsed0 = history[-1]["elapsed_s"]
    eval_s = history[-1].get("eval_s", 0.0)  # a checkpoint from before the column: 0
    rollouts = history[-1]["rollouts"]
    if time_budget is not None and elapsed0 - eval_s >= time_budget:
        log(f"[{method.name}] its --time-budget {time_budget} s was spent before: nothing to run")
        iterations = start
    clock = time.perf_counter()
    for it in range(start, iterations):
        state, info = method.step(state, train_batch(it))
        rollouts += info.rollouts
        theta = method.params(state)
        row = {"iteration": it + 1, **info._asdict(), "rollouts": rollouts}
        tuning_s = elapsed0 + time.perf_counter() - clock - eval_s
        last = it + 1 == iterations or (time_budget is not None and tuning_s >= time_budget)
        if (it + 1) % eval_every == 0 or last:
            evaluated = time.perf_counter()
            row.update(_scalars(evaluate(theta)))
            eval_s += time.perf_counter() - evaluated
            archive.append(Best(it + 1, theta, row["heldout_loss"]))
            if row["heldout_loss"] < best.heldout_loss:
                best = archive[-1]
        row["elapsed_s"] = elapsed0 + time.perf_counter() - clock
        row["eval_s"] = eval_s
        row.update(space.columns(theta))
        history.append(row)
        pace = (time.perf_counter() - clock) / (it + 1 - start)  # s per iteration, this run
        left = pace * (iterations - it - 1)
        if time_budget is not None:
            left = min(left, max(0.0, time_budget - tuning_s))
        log(_progress(method.name, row, space.names(), left))
        if checkpoint_every and ((it + 1) % checkpoint_every == 0 or last):
            saved = {"state": state, "iteration": it + 1, "history": history}
            _save(path, {**saved, "best": best, "archive": archive})
        if last:
            if it + 1 < iterations:
                log(f"[{method.name}] stopped at iteration {it + 1}: --time-budget {time_budget} s")
            break
    return Run(method.params(state), history, best, archive)


def _archive_of(history: list[dict], space: ParamSpace) -> list[Best]:
    """The evaluated iterates of history rows (a checkpoint from before they were
    saved): theta from the parameter columns (`ParamSpace.from_columns`)."""
    return [
        Best(r["iteration"], space.from_columns(r), r["heldout_loss"])
        for r in history
        if "heldout_loss" in r
    ]


def _best_of(history: list[dict], space: ParamSpace) -> Best:
    """The `Best` of history rows (a checkpoint from before it was saved)."""
    return min(_archive_of(history, space), key=lambda entry: entry.heldout_loss)


def _scalars(evaluation: dict) -> dict:
    return {k: v for k, v in evaluation.items() if isinstance(v, int | float)}


def _save(path: Path, payload: dict) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(payload, f)
    tmp.replace(path)
