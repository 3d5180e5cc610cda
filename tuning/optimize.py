"""Auto-tune the robust controller's gains over a distribution of slip scenarios.

    python -m tuning.optimize            # the default run (gradient tuner, ~3 min on 2 cores)
    python -m tuning.optimize --help     # every option and its default

Tunes Λ, K, H, Ψ, ς, κ (the logs of the eight entries) to minimise the mean of
`wmrjax.tracking_cost` over batches drawn by `wmrjax.sample_scenarios`, then
reports held-out and paper-scenario results before and after, and checks the
tuned gains at dt/4. Everything is written to --out.
"""

import argparse
import datetime
import json
import math
import platform
import sys
import time
from pathlib import Path

import jax

from wmrjax.devices import configure_cpu

DEFAULTS = dict(
    method="gradient",  # the differentiable tuner; "cmaes" or "both" for the baseline
    iterations=40,  # Adam steps
    batch_size=8,  # training scenarios per step
    heldout_size=16,  # held-out scenarios (plus the paper's)
    seed=0,  # training batches and CMA-ES
    heldout_seed=None,  # None: seed + 1000, so held-out never overlaps training
    learning_rate=0.05,  # Adam step in log-gain units (≈ 5 % per step)
    clip_norm=1.0,  # global-norm clip of the gradient
    effort_weight=1e-6,  # per (N·m)²: ∫‖τ‖²dt against ∫‖e‖²dt; stops wins by brute torque
    error_start=3.0,  # s: tracking error counts from here (the start transient is skipped)
    divergence_penalty=25.0,  # m² per second of horizon lost to divergence
    t_final=8.0,  # s: horizon of training and held-out rollouts
    dt=1e-3,  # s: RK4 step
    fixed_batch=False,  # True: the same training batch every step
    grad_mode="fwd",  # forward mode, 8 tangents: no memory for the horizon; at this batch, with
    # whole loops as one kernel (wmrjax.devices.configure_cpu), 0.21 s a step against 2.6-19.6 s
    # for "rev" (README, Performance)
    init_gains=None,  # JSON path; None: Gains.paper()
    bounds=True,  # clip log-gains into tuning.params.Bounds()
    eval_every=5,  # held-out evaluation every k iterations
    checkpoint_every=10,  # checkpoint every k iterations (0: never)
    cmaes_generations=30,  # CMA-ES generations
    cmaes_sigma=0.3,  # CMA-ES initial step in log-gain units
    cmaes_popsize=None,  # None: cma's default, 4 + 3 ln 8 = 10
    float32=False,  # default float64: gradients through long horizons need it
    plots=True,
)


def build_parser() -> argparse.ArgumentParser:
    d = DEFAULTS
    p = argparse.ArgumentParser(
        prog="python -m tuning.optimize",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--method",
        choices=["gradient", "cmaes", "both"],
        default=d["method"],
        help="tuner: optax gradient descent, CMA-ES, or both compared (default: %(default)s)",
    )
    p.add_argument(
        "--iterations",
        type=int,
        default=d["iterations"],
        help="gradient steps (default: %(default)s)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=d["batch_size"],
        help="training scenarios per step (default: %(default)s)",
    )
    p.add_argument(
        "--heldout-size",
        type=int,
        default=d["heldout_size"],
        help="held-out scenarios, evaluated with the paper scenario (default: %(default)s)",
    )
    p.add_argument("--seed", type=int, default=d["seed"], help="seed (default: %(default)s)")
    p.add_argument(
        "--heldout-seed",
        type=int,
        default=d["heldout_seed"],
        help="held-out seed (default: seed + 1000)",
    )
    p.add_argument(
        "--lr",
        dest="learning_rate",
        type=float,
        default=d["learning_rate"],
        help="Adam learning rate on log-gains (default: %(default)s)",
    )
    p.add_argument(
        "--clip-norm",
        type=float,
        default=d["clip_norm"],
        help="gradient global-norm clip (default: %(default)s)",
    )
    p.add_argument(
        "--effort-weight",
        type=float,
        default=d["effort_weight"],
        help="weight of ∫‖τ‖²dt per (N·m)²·s (default: %(default)s)",
    )
    p.add_argument(
        "--error-start",
        type=float,
        default=d["error_start"],
        help="s; ∫‖e‖²dt counts from this time (default: %(default)s)",
    )
    p.add_argument(
        "--divergence-penalty",
        type=float,
        default=d["divergence_penalty"],
        help="m²; loss per second of horizon lost to divergence (default: %(default)s)",
    )
    p.add_argument(
        "--t-final",
        type=float,
        default=d["t_final"],
        help="s; rollout horizon (default: %(default)s)",
    )
    p.add_argument("--dt", type=float, default=d["dt"], help="s; RK4 step (default: %(default)s)")
    p.add_argument(
        "--fixed-batch",
        action="store_true",
        default=d["fixed_batch"],
        help="reuse one training batch instead of drawing a fresh one per step",
    )
    p.add_argument(
        "--grad-mode",
        choices=["rev", "fwd"],
        default=d["grad_mode"],
        help="reverse or forward-mode gradient (default: %(default)s)",
    )
    p.add_argument(
        "--init-gains",
        default=d["init_gains"],
        help="JSON file of initial gains (default: Gains.paper())",
    )
    p.add_argument(
        "--no-bounds",
        dest="bounds",
        action="store_false",
        help="do not clip the gains into tuning.params.Bounds()",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=d["eval_every"],
        help="held-out evaluation every k iterations (default: %(default)s)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=d["checkpoint_every"],
        help="checkpoint every k iterations, 0 for never (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-generations",
        type=int,
        default=d["cmaes_generations"],
        help="CMA-ES generations (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-sigma",
        type=float,
        default=d["cmaes_sigma"],
        help="CMA-ES initial sigma in log-gain units (default: %(default)s)",
    )
    p.add_argument(
        "--cmaes-popsize",
        type=int,
        default=d["cmaes_popsize"],
        help="CMA-ES population (default: cma's, 10 for 8 parameters)",
    )
    p.add_argument(
        "--float32",
        action="store_true",
        default=d["float32"],
        help="run in float32 instead of float64",
    )
    p.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG plots")
    p.add_argument(
        "--out", default=None, help="output directory (default: a fresh ./wmrjax-runs/<timestamp>)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint, with its config.json",
    )
    return p


def _check_args(args) -> None:
    positive = [
        "iterations",
        "batch_size",
        "heldout_size",
        "learning_rate",
        "clip_norm",
        "t_final",
        "dt",
        "eval_every",
        "cmaes_generations",
        "cmaes_sigma",
    ]
    for name in positive:
        value = getattr(args, name)
        if not (value > 0 and math.isfinite(value)):
            raise SystemExit(f"error: --{name.replace('_', '-')} must be > 0, got {value}")
    for name in ["effort_weight", "error_start", "divergence_penalty", "checkpoint_every"]:
        if getattr(args, name) < 0:
            raise SystemExit(f"error: --{name.replace('_', '-')} must be >= 0")


def _out_dir(args) -> Path:
    if args.out:
        return Path(args.out)
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("wmrjax-runs") / stamp


def main(argv=None) -> dict:
    args = build_parser().parse_args(argv)
    if args.resume and not args.out:
        raise SystemExit("error: --resume needs --out DIR of the run to continue")
    out = _out_dir(args)
    if args.resume:
        saved = json.loads((out / "config.json").read_text())
        args = argparse.Namespace(**{**saved, "resume": True, "out": str(out)})
    _check_args(args)
    configure_cpu(strict=False)  # every core a device, whole loops as one kernel; before any array
    jax.config.update("jax_enable_x64", not args.float32)
    from tuning.run import tune  # after the precision is set

    out.mkdir(parents=True, exist_ok=True)
    print(f"output directory: {out.resolve()}", flush=True)
    config = {k: v for k, v in vars(args).items() if k not in ("resume",)}
    config["out"] = str(out)
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    versions = {"python": platform.python_version(), "jax": jax.__version__}
    started = time.perf_counter()
    result = tune(args, out, versions)
    print(f"done in {time.perf_counter() - started:.1f} s; results in {out.resolve()}")
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
