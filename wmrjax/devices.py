"""Scenario batches spread over every device, and the XLA:CPU settings for fast rollouts.

`over_devices` is how every batch entry point (`simulate_batch`,
`tracking_cost_batch`, the tuner) runs: the batch axis is split over a `Mesh`
of all devices (`jax.devices()`), so the same code uses the cores of a CPU
(exposed as host devices by `configure_cpu`), several GPUs, or the devices of a
multi-host run started with `jax.distributed.initialize`: then every process
passes the same whole batch and gets the whole result back (docs/performance.md,
"Several processes, a cluster, several GPUs").

`configure_cpu` sets XLA flags, so it must run before JAX creates its backends
(before the first array); the command-line tools call it first.
"""

import os

import jax
import jax.numpy as jnp
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"
WHOLE_LOOP_THRESHOLD = 1_000_000_000  # bytes: compile any while loop up to this size as one kernel


def configure_cpu(
    host_devices: int | None = None, whole_loops: bool = True, *, strict: bool = True
) -> bool:
    """Expose the CPU as `host_devices` devices and compile whole rollout loops as one kernel.

    host_devices: CPU devices for `over_devices` (default: one per core,
    `os.cpu_count()`); whole_loops: raise XLA:CPU's small-while-loop threshold
    so that a rollout's `lax.scan` runs as one compiled kernel rather than one
    runtime dispatch per operation (this is what makes batch 1 fast). Flags
    already present in XLA_FLAGS are kept. Returns whether the flags were set:
    once JAX's backends exist XLA no longer reads them, and configure_cpu raises
    RuntimeError (strict) or returns False (strict=False, for code that may run
    inside a larger program, such as a CLI's main() called from a test).
    """
    if jax._src.xla_bridge.backends_are_initialized():
        if not strict:
            return False
        raise RuntimeError(
            "configure_cpu must run before JAX creates its backends (before the first array)"
        )
    flags = os.environ.get("XLA_FLAGS", "").split()
    count = host_devices or os.cpu_count() or 1
    if not any(f.startswith("--xla_force_host_platform_device_count") for f in flags):
        flags.append(f"--xla_force_host_platform_device_count={count}")
    if whole_loops and not any("xla_cpu_small_while_loop_byte_threshold" in f for f in flags):
        threshold = f"xla_cpu_small_while_loop_byte_threshold={WHOLE_LOOP_THRESHOLD}"
        flags.append(f"--xla_backend_extra_options={threshold}")
    os.environ["XLA_FLAGS"] = " ".join(flags)
    return True


def batch_sharding() -> NamedSharding:
    """Leading axis split over all devices, everything else replicated."""
    return NamedSharding(Mesh(jax.devices(), (BATCH_AXIS,)), PartitionSpec(BATCH_AXIS))


def replicate(tree):
    """`tree` copied onto every device: the placement jit gives the outputs of a sharded step.

    Parameters and optimiser state that start this way keep one placement from
    the first step on, so the step compiles once.
    """
    sharding = NamedSharding(Mesh(jax.devices(), (BATCH_AXIS,)), PartitionSpec())
    return jax.device_put(tree, sharding)


def whole(tree):
    """Every leaf of `tree` as this process's own array: leaves spread over the devices of
    other processes too (a `jax.distributed` run) are gathered from all of them.

    A leaf this process holds entirely (every leaf of a single-process run) is returned
    as it is; a gathered one lands on this process's default device.
    """

    def gathered(x):
        if getattr(x, "is_fully_addressable", True):
            return x
        return jnp.asarray(multihost_utils.process_allgather(x, tiled=True))

    return jax.tree.map(gathered, tree)


def over_devices(fn, batch):
    """fn(batch) with the batch's leading axis split over all devices.

    fn must map a batch (a pytree with a common leading axis) to a pytree with
    the same leading axis, each entry depending on its own scenario only. The
    batch is padded with copies of its last entry to a multiple of the device
    count, and the padding is cut from the result. Inside jit it places a
    sharding constraint; outside, it moves the batch onto the devices. A batch
    smaller than the device count runs unsplit. In a multi-process run every process
    passes the same whole batch; outside jit each gets the whole result (`whole`), inside
    jit the result stays one global array split over the processes.
    """
    n_devices = len(jax.devices())
    n = jax.tree.leaves(batch)[0].shape[0]
    if n < n_devices:
        return fn(batch)
    pad = -n % n_devices
    if pad:
        batch = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), batch)
    sharding = batch_sharding()
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(batch))
    if traced:
        batch = jax.lax.with_sharding_constraint(batch, sharding)
    else:
        batch = jax.device_put(batch, sharding)
    out = fn(batch)
    if not traced and jax.process_count() > 1:
        out = whole(out)
    return jax.tree.map(lambda x: x[:n], out) if pad else out
