"""A sweep and a tuner step over the devices of several processes (`jax.distributed`).

    python -m experiments.distributed --out FILE.npz                # under a cluster launcher
    python -m experiments.distributed --coordinator HOST:PORT --num-processes N \\
        --process-id I --out FILE.npz                               # one worker, by hand
    python -m experiments.distributed --launch N --out FILE.npz     # N workers on this machine
    python -m experiments.distributed --single --out FILE.npz       # alone, no jax.distributed

A worker calls `jax.distributed.initialize` with the --coordinator, --num-processes
and --process-id it is given; what it is not given JAX reads from the environment:
JAX_COORDINATOR_ADDRESS, or a cluster launcher's variables (SLURM: SLURM_JOB_ID,
SLURM_STEP_NODELIST, SLURM_NTASKS, SLURM_PROCID, SLURM_LOCALID; Open MPI's mpirun:
OMPI_MCA_orte_hnp_uri, OMPI_COMM_WORLD_SIZE, OMPI_COMM_WORLD_RANK,
OMPI_COMM_WORLD_LOCAL_RANK; Kubernetes, Cloud TPU). Every worker then computes, in
float64, over all devices of all processes (`wmrjax._infra.devices.over_devices`):

* sweep: `tracking_cost_batch(Gains.paper(), sample_scenarios(PRNGKey(0), --scenarios),
  t_final=--t-final)`, every field of the `Costs`;
* what a step of the default gradient tuner computes before its optimiser update: the
  batch objective and its gradient in the search coordinates at the initial gains θ0
  (the controller's default parameters), `tuning.gradient.loss_and_grad` jitted as the
  update jits it, on those scenarios with their references, the initial gains' costs at
  dt/4, as in `tuning.run`.

Process 0 writes them to --out (.npz: the sweep's fields as sweep_<field>, and
loss, gradient, theta0, processes, devices). --launch starts N workers on
localhost (a free port, CPU collectives over gloo) and waits for them;
--single computes the same in this process alone, the reference.
"""

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

from wmrjax._infra.devices import configure_cpu

LAUNCH_TIMEOUT = 600.0  # s, the default wait for the workers of --launch
POLL_INTERVAL = 0.2  # s between two looks at the workers of --launch


def free_port() -> int:
    """A TCP port on localhost that was free a moment ago, for the coordinator."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def start_jax(args) -> None:
    """--devices-per-process CPU devices, jax.distributed unless --single, float64."""
    configure_cpu(host_devices=args.devices_per_process, whole_loops=args.whole_loops)
    if not args.single:
        jax.distributed.initialize(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
    jax.config.update("jax_enable_x64", True)


def sweep(scenarios, t_final: float) -> dict[str, np.ndarray]:
    """Every field of the paper gains' `Costs` on `scenarios` over t_final s, by name."""
    import wmrjax as w

    costs = w.tracking_cost_batch(w.Gains.paper(), scenarios, t_final=t_final)
    return {f"sweep_{name}": np.asarray(value) for name, value in costs._asdict().items()}


def tuner_step(scenarios, t_final: float) -> dict[str, np.ndarray]:
    """The default gradient tuner's loss and gradient at the initial gains θ0 on
    `scenarios` over t_final s, compiled as its update is (`tuning.gradient`)."""
    import jax.numpy as jnp

    from tuning.assembly import objective_of
    from tuning.config import TuneConfig
    from tuning.gradient import loss_and_grad
    from tuning.objective import Batch, batch_costs, reference_settings
    from tuning.preflight import controller_of
    from wmrjax._infra.devices import replicate, whole

    config = TuneConfig(t_final=t_final, error_start=t_final / 2).checked()
    objective = objective_of(config, controller_of(config))
    space = objective.space
    vector = space.to_vector(objective.controller.default_params())
    theta0 = replicate(jnp.clip(vector, *space.box()) if config.bounds else vector)
    params0 = space.to_params(theta0)
    settings = reference_settings(objective.settings)
    controller = objective.controller
    reference = jax.jit(lambda sc: batch_costs(params0, sc, controller, settings))(scenarios)
    value_and_grad = jax.jit(loss_and_grad(objective, config.optimizer.grad_mode))
    (loss, _), gradient = value_and_grad(theta0, Batch(scenarios, reference))
    loss, gradient, theta0 = whole((loss, gradient, theta0))
    return {
        "loss": np.asarray(loss),
        "gradient": np.asarray(gradient),
        "theta0": np.asarray(theta0),
    }


def work(args) -> None:
    """One worker: the sweep and the tuner step; process 0 writes them to --out."""
    start_jax(args)
    import wmrjax as w

    scenarios = w.sample_scenarios(jax.random.PRNGKey(0), args.scenarios)
    results = {**sweep(scenarios, args.t_final), **tuner_step(scenarios, args.t_final)}
    results["processes"] = np.asarray(jax.process_count())
    results["devices"] = np.asarray(jax.device_count())
    if jax.process_index() == 0:
        np.savez(args.out, **results)
        print(
            f"{jax.process_count()} process(es), {jax.device_count()} device(s): "
            f"sweep loss mean {results['sweep_loss'].mean():.12g}, "
            f"tuner loss {float(results['loss']):.12g}; wrote {args.out}",
            flush=True,
        )


def worker_command(args, port: int, process_id: int) -> list[str]:
    """The command line of worker `process_id` of --launch, coordinated on localhost:port."""
    out = str(Path(args.out).resolve())  # the workers run in the repository root
    command = [sys.executable, "-m", "experiments.distributed", "--out", out]
    command += ["--coordinator", f"localhost:{port}", "--num-processes", str(args.launch)]
    command += ["--process-id", str(process_id), "--scenarios", str(args.scenarios)]
    command += ["--t-final", str(args.t_final)]
    command += ["--devices-per-process", str(args.devices_per_process)]
    return command + (["--whole-loops"] if args.whole_loops else [])


def wait_all(workers: list[subprocess.Popen], deadline: float) -> int:
    """0 once every worker has exited with 0; else the first failure's status as soon as
    there is one, or 124 at time.monotonic() = deadline (s)."""
    while True:
        statuses = [worker.poll() for worker in workers]
        failed = [status for status in statuses if status not in (None, 0)]
        if failed:
            return failed[0]
        if None not in statuses:
            return 0
        if time.monotonic() > deadline:
            return 124
        time.sleep(POLL_INTERVAL)


def launch(args) -> int:
    """Start --launch workers on localhost and wait for them, at most --timeout s in all;
    returns 0 if all succeeded, else the first failure's status (124: timed out).

    When one fails or the time is up, the others are killed: they would wait for it at
    the next collective.
    """
    port, deadline = free_port(), time.monotonic() + args.timeout
    root = Path(__file__).resolve().parent.parent  # `-m experiments.distributed` runs from here
    workers = [
        subprocess.Popen(worker_command(args, port, i), cwd=root) for i in range(args.launch)
    ]
    try:
        return wait_all(workers, deadline)
    finally:
        for worker in workers:
            if worker.poll() is None:
                worker.kill()
                worker.wait()


def parser() -> argparse.ArgumentParser:
    """The command line (see the module's docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.distributed",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, help="the results' .npz file (written by process 0)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--launch", type=int, metavar="N", help="start N workers on localhost")
    mode.add_argument(
        "--single", action="store_true", help="run alone, without jax.distributed (the reference)"
    )
    p.add_argument("--coordinator", help="HOST:PORT of process 0 (default: from the environment)")
    p.add_argument("--num-processes", type=int, help="default: from the environment")
    p.add_argument("--process-id", type=int, help="default: from the environment")
    p.add_argument("--scenarios", type=int, default=8, help="batch size (default: %(default)s)")
    p.add_argument(
        "--t-final", type=float, default=0.5, help="rollout horizon, s (default: %(default)s)"
    )
    p.add_argument(
        "--devices-per-process",
        type=int,
        default=1,
        help="CPU devices of each process (default: %(default)s; kept if XLA_FLAGS sets it)",
    )
    p.add_argument(
        "--whole-loops",
        action="store_true",
        help="compile each rollout loop as one kernel, as the tools do (slower to compile)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=LAUNCH_TIMEOUT,
        help="--launch: s to wait for the workers (default: %(default)s)",
    )
    return p


def main(argv=None) -> int:
    """Run as the arguments say; returns the exit status."""
    cli = parser()
    args = cli.parse_args(argv)
    explicit = (args.coordinator, args.num_processes, args.process_id)
    if (args.single or args.launch is not None) and explicit != (None, None, None):
        cli.error("--coordinator, --num-processes and --process-id are for a worker only")
    if args.launch is not None:
        if args.launch < 1:
            cli.error(f"--launch must be >= 1, got {args.launch}")
        return launch(args)
    work(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
