"""A controller that wmrjax does not have, defined in a user's own file: simulated,
swept over slip amplitudes and tuned by the package's tuner (docs/extending.md).

The law: the tracked point P is driven with a PID law on the body-frame error
e = R(θ)(p_D - P) plus a feedforward of the target's velocity, and each wheel's
torque is a damping -kd·(v - v_c) on its speed error. The outer law asks for a
velocity of P, w = R ṗ_D + kp·e + ki·z with z = ∫e dt (the controller's state),
and turns it into wheel speeds through the velocity of P in the body frame,
(forward speed, c·yaw rate), which is invertible for c ≠ 0. It uses no model of
the robot's inertia and knows nothing of the slips.

    python docs/examples/pid_feedforward.py --out DIR           # simulate, sweep, tune
    python docs/examples/pid_feedforward.py --quick --out DIR   # the same, tiny (CI)
"""

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import wmrjax as w


class PIDGains(NamedTuple):
    """The parameters of `PIDFeedforward`.

    Attributes:
        kp: (2,) 1/s, proportional gains on e (forward, lateral).
        ki: (2,) 1/s², integral gains on e.
        kd: () N·m·s/rad, wheel-speed damping.
    """

    kp: jax.Array
    ki: jax.Array
    kd: jax.Array


@dataclasses.dataclass(frozen=True)
class PIDFeedforward(w.Controller):
    """PID on the tracked point's error with target-velocity feedforward; state z = ∫e dt (m·s)."""

    def space(self) -> w.ParamSpace:
        default = PIDGains(kp=jnp.array([1.0, 1.0]), ki=jnp.array([0.1, 0.1]), kd=jnp.asarray(5.0))
        bounds = PIDGains(
            kp=w.Positive(0.05, 20.0), ki=w.Positive(1e-3, 10.0), kd=w.Positive(0.1, 100.0)
        )
        return w.ParamSpace(default, bounds)

    def init_state(self, params: PIDGains, model: w.RobotParams) -> jax.Array:
        return jnp.zeros(2, jnp.result_type(model.r))

    def __call__(self, target, pose, wheel_speed, state, params, model) -> w.ControlOutput:
        cos, sin = jnp.cos(pose[2]), jnp.sin(pose[2])
        rotate = jnp.array([[cos, sin], [-sin, cos]])  # world → body
        point = pose[:2] + model.c * jnp.stack([cos, sin])
        error = rotate @ (target.pos - point)
        wanted = rotate @ target.vel + params.kp * error + params.ki * state  # m/s, of P
        forward, yaw_rate = wanted[0], wanted[1] / model.c
        v_c = jnp.stack([forward + model.b * yaw_rate, forward - model.b * yaw_rate]) / model.r
        s = wheel_speed - v_c
        return w.ControlOutput(torque=-params.kd * s, state_rate=error, error=error, s=s)

    def inner_gain(self, params, state, model) -> jax.Array:
        """G = kd·I, N·m·s/rad: the torque is -kd·s (the sign: `Controller.inner_gain`)."""
        return params.kd * jnp.eye(2)


def simulate(controller, params) -> None:
    """One rollout of the paper's scenario: the error at the end and the torque used."""
    traj = w.rollout(controller, params, w.paper_scenario(), save=w.SaveAt(steps=True))
    costs = w.rollout(controller, params, w.paper_scenario(), cost=w.CostConfig(error_start=3.0))
    print(
        f"simulate: paper scenario, ‖e‖ at 20 s {float(jnp.linalg.norm(traj.error[-1])):.3f} m, "
        f"∫‖e‖²dt after 3 s {float(costs.error):.4f} m²·s, RMS torque "
        f"{float(costs.rms_torque):.2f} N·m, diverged {bool(traj.diverged)}; "
        f"state z(20 s) = {np.round(np.asarray(traj.controller_state[-1]), 3)} m·s"
    )


def sweep(controller, params, amplitudes) -> None:
    """The paper scenario with its slips scaled, in one batch; the robust law beside it."""
    base = w.paper_scenario()
    batch = w.stack_scenarios(
        [
            base._replace(slip=base.slip._replace(amp=a * base.slip.amp, bias=a * base.slip.bias))
            for a in amplitudes
        ]
    )
    cost = w.CostConfig(error_start=3.0)
    ours = w.rollout_batch(controller, params, batch, cost=cost)
    robust = w.rollout_batch(w.Robust(), w.Gains.paper(), batch, cost=cost)
    print("sweep: slip amplitude ×   ∫‖e‖²dt after 3 s (this law | robust, Gains.paper())")
    for a, e_ours, e_robust, lost in zip(
        amplitudes, ours.error, robust.error, ours.diverged, strict=True
    ):
        print(
            f"  {a:4.1f}                   {float(e_ours):10.4f} | {float(e_robust):.4f}"
            + ("  DIVERGED" if lost else "")
        )


def tune(controller, out: Path, quick: bool) -> dict:
    """The package's tuner on this controller's own parameters (`tuning.optimize.main`)."""
    from tuning import optimize

    size = (
        [
            "--iterations",
            "3",
            "--batch-size",
            "2",
            "--pool-size",
            "4",
            "--heldout-size",
            "1",
            "--t-final",
            "4",
            "--error-start",
            "2",
            "--settle",
            "3",
        ]
        if quick
        else []
    )
    return optimize.main([*size, "--no-plots", "--out", str(out)], controller=controller)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", required=True, help="output directory of the tuning run")
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for CI")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # here, not on import: the tuner sets its own
    controller = PIDFeedforward()
    params = controller.default_params()
    simulate(controller, params)
    sweep(controller, params, (0.0, 1.0, 2.0) if args.quick else (0.0, 0.5, 1.0, 1.5, 2.0, 3.0))
    result = tune(controller, Path(args.out), args.quick)
    print(f"tuned: {result['methods']['gradient']['final_gains']}")
    return result


if __name__ == "__main__":
    from tuning.optimize import exit_status

    sys.exit(exit_status(main()))
