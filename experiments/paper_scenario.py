"""Section 4 of the paper: both controllers with `Gains.paper()`, metrics and timing.

    python -m experiments.paper_scenario [--dt 1e-3] [--t-final 20]

Prints, for the robust controller and the FL baseline: divergence (time,
reason), and over the healthy window [0, t_end] (t_end = t_diverged for a
rollout that diverged, else t_final): RMS ‖e‖, max ‖e‖ after --settle,
∫‖e‖²dt, RMS and peak torque; then the loss over the whole horizon (which
charges the horizon lost to divergence) and the wall time of one rollout after
compilation (median of --repeats, this machine). Compiled code is cached on
disk (see `wmrjax._infra.compile_cache`) unless --no-compile-cache.
"""

import time

import jax
import numpy as np

from experiments.common import make_parser
from wmrjax._infra.compile_cache import add_compile_cache_flag, enable_compile_cache
from wmrjax._infra.devices import configure_cpu


def main(argv=None) -> dict:
    parser = make_parser("python -m experiments.paper_scenario", __doc__)
    parser.add_argument("--dt", type=float, default=1e-3, help="s (default: %(default)s)")
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument(
        "--settle",
        type=float,
        default=None,
        help="s; max ‖e‖ from here (default: 10, or half of --t-final if that is shorter)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (default: %(default)s)")
    add_compile_cache_flag(parser)
    args = parser.parse_args(argv)
    if args.settle is None:
        args.settle = min(10.0, args.t_final / 2)
    if not 0 <= args.settle < args.t_final:
        parser.error(f"--settle must be in [0, --t-final) = [0, {args.t_final:g}) s")
    configure_cpu(strict=False)
    jax.config.update("jax_enable_x64", True)
    if args.compile_cache:
        enable_compile_cache()
    import wmrjax as w

    gains, scenario = w.Gains.paper(), w.paper_scenario()
    report = {}
    for controller in ("robust", "fl"):
        traj = jax.block_until_ready(
            w.simulate(gains, scenario, controller=controller, dt=args.dt, t_final=args.t_final)
        )
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            jax.block_until_ready(
                w.simulate(gains, scenario, controller=controller, dt=args.dt, t_final=args.t_final)
            )
            times.append(time.perf_counter() - start)
        costs = w.tracking_cost(
            gains, scenario, controller=controller, dt=args.dt, t_final=args.t_final
        )
        metrics = w.trajectory_metrics(traj, settle=args.settle)
        row = {
            "diverged": bool(traj.diverged),
            "t_diverged_s": float(traj.t_diverged),
            "reason": w.Reason(int(traj.reason)).name,
            "t_end_s": float(metrics.t_end),
            "rms_error_m": float(metrics.rms_error),
            f"max_error_after_{args.settle:g}s_m": float(metrics.max_error_settled),
            "integral_error_sq_m2s": float(costs.error),
            "rms_torque_Nm": float(metrics.rms_torque),
            "peak_torque_Nm": float(metrics.peak_torque),
            "loss_whole_horizon": float(costs.loss),
            "rollout_wall_time_s": float(np.median(times)),
        }
        report[controller] = row
        print(
            controller,
            " ".join(
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()
            ),
        )
    return report


if __name__ == "__main__":
    main()
