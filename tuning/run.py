"""One tuning run end to end: set up, tune, evaluate, check, write outputs."""

import time
from pathlib import Path

import jax
import jaxlib
import numpy as np
import optax

from tuning.cmaes import cmaes_method
from tuning.evaluation import evaluate, evaluate_theta, heldout_batch, paper_run
from tuning.gradient import gradient_method
from tuning.harness import run
from tuning.objective import Horizon, batch_loss
from tuning.outputs import plot_losses, plot_paper_tracking, write_history, write_json
from tuning.params import Bounds, project, to_gains, to_vector
from wmrjax import CostConfig, Gains, SampleRanges, sample_scenarios
from wmrjax.devices import replicate

DT_CHECK_TOLERANCE = 0.02  # relative change of the held-out loss at dt/4 that flags an artefact
REACH_TOLERANCE = 0.02  # "reached the other's best" means within 2 % of it


def _methods(args, cost, horizon, bounds):
    gradient = gradient_method(
        cost,
        horizon,
        learning_rate=args.learning_rate,
        clip_norm=args.clip_norm,
        bounds=bounds,
        grad_mode=args.grad_mode,
    )
    cmaes = cmaes_method(
        cost,
        horizon,
        sigma0=args.cmaes_sigma,
        popsize=args.cmaes_popsize,
        bounds=bounds,
        seed=args.seed,
    )
    iterations = {"gradient": args.iterations, "cmaes": args.cmaes_generations}
    chosen = ["gradient", "cmaes"] if args.method == "both" else [args.method]
    return [(m, iterations[m.name]) for m in (gradient, cmaes) if m.name in chosen]


def _reach(history: list[dict], target: float) -> dict | None:
    """Rollouts and seconds at the first held-out evaluation within 2 % of target."""
    for row in history:
        if "heldout_loss" in row and row["heldout_loss"] <= target * (1 + REACH_TOLERANCE):
            return {
                "rollouts": row["rollouts"],
                "elapsed_s": row["elapsed_s"],
                "iteration": row["iteration"],
            }
    return None


def _best_heldout(history: list[dict]) -> float:
    return min(row["heldout_loss"] for row in history if "heldout_loss" in row)


def tune(args, out: Path, versions: dict, gains0: Gains) -> dict:
    """Tune from gains0 with the settings `args` (those of `tuning.optimize`); write to out."""
    started = time.perf_counter()
    cost = CostConfig(
        effort_weight=args.effort_weight,
        error_start=args.error_start,
        divergence_penalty=args.divergence_penalty,
        barrier_width=args.barrier_width,
    )
    horizon = Horizon(args.dt, args.t_final)
    bounds = Bounds() if args.bounds else None
    ranges = SampleRanges(**{k: tuple(v) for k, v in args.ranges.items()})
    theta0 = replicate(project(to_vector(gains0), bounds))  # one placement: compile once
    heldout_seed = args.seed + 1000 if args.heldout_seed is None else args.heldout_seed
    heldout = heldout_batch(heldout_seed, args.heldout_size, ranges)
    key = jax.random.PRNGKey(args.seed)
    first_batch = sample_scenarios(key, args.batch_size, ranges)

    def train_batch(iteration):
        if args.fixed_batch:
            return first_batch
        return sample_scenarios(jax.random.fold_in(key, iteration), args.batch_size, ranges)

    evaluations = {}  # theta bytes -> evaluation: the harness and the report ask for the same ones

    def heldout_eval(theta):
        key = np.asarray(theta).tobytes()
        if key not in evaluations:
            evaluations[key] = evaluate_theta(theta, heldout, cost, horizon)
        return evaluations[key]

    train_loss = jax.jit(lambda th: batch_loss(th, first_batch, cost, horizon)[0])
    before = {
        "robust": heldout_eval(theta0),
        "fl": evaluate(to_gains(theta0), heldout, cost, horizon, controller="fl"),
        "train_loss": float(train_loss(theta0)),
    }
    paper_before, paper_max_e_before = paper_run(to_gains(theta0), args.dt)
    print(
        f"before: held-out {before['robust']['heldout_loss']:.4f} "
        f"(FL {before['fl']['heldout_loss']:.4f}), paper {before['robust']['paper_loss']:.4f}, "
        f"max ‖e‖ after 10 s on the paper scenario {paper_max_e_before:.4f} m",
        flush=True,
    )

    histories, finals = {}, {}
    for method, iterations in _methods(args, cost, horizon, bounds):
        theta, history = run(
            method,
            theta0,
            iterations=iterations,
            train_batch=train_batch,
            evaluate=heldout_eval,
            eval_every=args.eval_every,
            checkpoint_every=args.checkpoint_every,
            out_dir=out,
            resume=args.resume,
        )
        histories[method.name], finals[method.name] = history, theta

    results = {}
    for name, theta in finals.items():
        gains = to_gains(theta)
        after = heldout_eval(theta)
        fine = evaluate(gains, heldout, cost, Horizon(args.dt / 4, args.t_final))
        shift = abs(fine["heldout_loss"] - after["heldout_loss"]) / after["heldout_loss"]
        paper_after, paper_max_e_after = paper_run(gains, args.dt)
        last = histories[name][-1]
        results[name] = {
            "final_gains": gains.to_dict(),
            "train_loss_after": float(train_loss(theta)),
            "heldout_after": after,
            "fl_heldout_after": evaluate(gains, heldout, cost, horizon, controller="fl"),
            "paper_max_error_after_10s": paper_max_e_after,
            "heldout_loss_change": after["heldout_loss"] / before["robust"]["heldout_loss"] - 1,
            "dt_check": {
                "dt": args.dt / 4,
                "heldout_loss": fine["heldout_loss"],
                "relative_change": shift,
                "artefact": bool(shift > DT_CHECK_TOLERANCE),
            },
            "rollouts": last["rollouts"],
            "wall_time_s": last["elapsed_s"],
            "skipped_updates": last["skipped"],
        }
        gains.save(out / ("gains.json" if name == _primary(finals) else f"gains_{name}.json"))
        if args.plots:
            plot_paper_tracking(out / f"paper_tracking_{name}.png", paper_before, paper_after)
        print(
            f"[{name}] held-out {before['robust']['heldout_loss']:.4f} -> "
            f"{after['heldout_loss']:.4f} ({100 * results[name]['heldout_loss_change']:+.1f} %), "
            f"RMS torque {before['robust']['heldout_rms_torque']:.1f} -> "
            f"{after['heldout_rms_torque']:.1f} N·m, diverged {after['heldout_diverged']}, "
            f"paper {before['robust']['paper_loss']:.4f} -> {after['paper_loss']:.4f}, "
            f"max ‖e‖ after 10 s {paper_max_e_before:.4f} -> {paper_max_e_after:.4f} m"
        )
        if shift > DT_CHECK_TOLERANCE:
            print(
                f"[{name}] WARNING: at dt/4 the held-out loss moves by {100 * shift:.1f} % "
                f"(> {100 * DT_CHECK_TOLERANCE:.0f} %): the tuned gains exploit an integration "
                f"artefact, not a better controller"
            )
        else:
            print(f"[{name}] dt/4 check: held-out loss moves by {100 * shift:.2f} % (ok)")

    comparison = None
    if len(finals) == 2:
        best = {name: _best_heldout(h) for name, h in histories.items()}
        comparison = {
            "best_heldout": best,
            "gradient_to_reach_cmaes_best": _reach(histories["gradient"], best["cmaes"]),
            "cmaes_to_reach_gradient_best": _reach(histories["cmaes"], best["gradient"]),
            "own_best_at": {name: _reach(h, best[name]) for name, h in histories.items()},
        }
        print("comparison:", comparison)

    result = {
        "initial_gains": to_gains(theta0).to_dict(),
        "train_loss_before": before["train_loss"],
        "heldout_before": before["robust"],
        "fl_heldout_before": before["fl"],
        "paper_max_error_after_10s_before": paper_max_e_before,
        "methods": results,
        "comparison": comparison,
        "wall_time_s": time.perf_counter() - started,
        "versions": {**versions, "jaxlib": jaxlib.__version__, "optax": optax.__version__},
        "x64": bool(jax.config.jax_enable_x64),
        "seed": args.seed,
        "heldout_seed": heldout_seed,
        "backend": jax.default_backend(),
    }
    write_json(out / "result.json", result)
    write_history(out / "history.csv", histories)
    if args.plots:
        plot_losses(out / "loss_curves.png", histories)
    return result


def _primary(finals: dict) -> str:
    """The method whose gains go to gains.json: the gradient tuner when it ran."""
    return "gradient" if "gradient" in finals else next(iter(finals))
