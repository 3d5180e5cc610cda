"""Section 4 of the paper: both controllers with `Gains.paper()`, metrics and timing.

    python -m experiments.paper_scenario [--dt 1e-3] [--t-final 20]

Prints, for the robust controller and the FL baseline: divergence (time, reason),
max ‖e‖ after 10 s, ∫‖e‖²dt, RMS torque, and the wall time of one rollout after
compilation (median of 5, this machine).
"""

import argparse
import time

import jax
import numpy as np

from wmrjax.devices import configure_cpu


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.paper_scenario",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--dt", type=float, default=1e-3, help="s (default: %(default)s)")
    parser.add_argument("--t-final", type=float, default=20.0, help="s (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs (default: %(default)s)")
    args = parser.parse_args(argv)
    configure_cpu(strict=False)
    jax.config.update("jax_enable_x64", True)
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
        t = np.asarray(traj.t)
        norm_e = np.linalg.norm(np.asarray(traj.error), axis=1)
        healthy = t < float(traj.t_diverged)
        late = norm_e[(t > 10.0) & healthy]
        row = {
            "diverged": bool(traj.diverged),
            "t_diverged_s": float(traj.t_diverged),
            "reason": w.Reason(int(traj.reason)).name,
            "max_error_after_10s_m": float(late.max()) if late.size else float("nan"),
            "integral_error_sq_m2s": float(costs.error),
            "rms_torque_Nm": float(np.sqrt(costs.torque / args.t_final)),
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
