"""Scenario batches spread over every device, and the XLA:CPU settings for fast rollouts.

`over_devices` is how every batch entry point (`simulate_batch`,
`tracking_cost_batch`, the tuner) runs: the batch axis is split over a `Mesh`
of all devices (`jax.devices()`), so the same code uses the cores of a CPU
(exposed as host devices by `configure_cpu`), several GPUs, or the devices of a
multi-host run started with `jax.distributed.initialize`: then every process
passes the same whole batch and gets the whole result back (docs/performance.md,
"Several processes, a cluster, several GPUs").

On a CPU, a batch of more than `CPU_CHUNK` scenarios per device runs in chunks of at
most that many per device, one after the other, so that a chunk's working set stays in
the caches (docs/performance.md, "2026-12-21: a checkpoint per step, and large batches
in chunks").

`map_chunks` runs a batch too large for one call (memory) a chunk at a time, every
chunk of one shape (the last padded), so that it compiles once.

`configure_cpu` sets XLA flags, so it must run before JAX creates its backends
(before the first array); the command-line tools call it first.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"
CPU_CHUNK = 64  # scenarios per CPU device in one pass of over_devices (measured, see above)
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


def _mesh() -> Mesh:
    """All devices along the batch axis."""
    return Mesh(jax.devices(), (BATCH_AXIS,))


def batch_sharding() -> NamedSharding:
    """Leading axis split over all devices, everything else replicated."""
    return NamedSharding(_mesh(), PartitionSpec(BATCH_AXIS))


def replicated() -> NamedSharding:
    """Every device holds the whole array."""
    return NamedSharding(_mesh(), PartitionSpec())


def replicate(tree):
    """`tree` copied onto every device: the placement jit gives the outputs of a sharded step.

    Parameters and optimiser state that start this way keep one placement from
    the first step on, so the step compiles once (a step whose carried values have a
    batch axis, which XLA would split over the devices, declares its outputs
    `replicated()`).
    """
    return jax.device_put(tree, replicated())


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


def _size(batch) -> int:
    return jax.tree.leaves(batch)[0].shape[0]


def padded(batch, size: int):
    """batch (a pytree with a common leading axis of n ≤ size entries) padded to `size`
    entries with copies of its last entry; the batch itself when n = size."""
    pad = size - _size(batch)
    if not pad:
        return batch
    return jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), batch)


def chunk_size(n: int, most: int) -> int:
    """Entries per chunk when n entries run at most `most` at a time: as few chunks as
    `most` allows, as equal as possible (`map_chunks` pads the last one to this size)."""
    if most < 1:
        raise ValueError(f"a chunk must hold at least 1 entry, got {most}")
    return -(-n // -(-n // most))


def map_chunks(fn, batch, most: int, *, done=None):
    """fn over `batch` a chunk at a time: the results as NumPy arrays, in the batch's order.

    fn must map a batch (a pytree with a common leading axis) to a pytree with the same
    leading axis, each entry depending on its own entry only (as for `over_devices`). The
    batch runs in consecutive chunks of `chunk_size(n, most)` entries, the last padded
    with copies of the batch's last entry (`padded`), so that fn sees one shape: a jitted
    fn compiles once. The padding is cut from the results. done: called with the count
    of entries of each chunk once it is done (a progress display).
    """
    n = _size(batch)
    if n < 1:
        raise ValueError("map_chunks needs a batch of at least 1 entry")
    size = chunk_size(n, most)
    batch = jax.tree.map(jnp.asarray, batch)  # every chunk a JAX array, padded or not
    parts = []
    for start in range(0, n, size):
        count = min(size, n - start)
        chunk = jax.tree.map(lambda x, start=start, count=count: x[start : start + count], batch)
        out = fn(padded(chunk, size))
        parts.append(jax.tree.map(lambda x, count=count: np.asarray(x)[:count], out))
        if done is not None:
            done(count)
    return jax.tree.map(lambda *xs: np.concatenate(xs), *parts)


def over_devices(fn, batch, shared=()):
    """fn(batch, *shared) with the batch's leading axis split over all devices.

    fn must map a batch (a pytree with a common leading axis) to a pytree with
    the same leading axis, each entry depending on its own scenario only. shared: a
    tuple of what every entry uses whole (the parameters): every device gets all of
    it. Pass such values here rather than closing fn over them: inside a
    transformation a closed-over value keeps its placement on the devices, and an
    operation that copies it (`jnp.zeros_like`, the transpose of a product in reverse
    mode) then fails inside the `shard_map`. The
    batch is padded with copies of its last entry to a multiple of the device
    count, and the padding is cut from the result. Inside any JAX transformation each
    device runs fn on its own share (`jax.shard_map`); outside, it moves the batch onto
    the devices. A batch smaller than the device count runs unsplit. On CPU devices, a
    batch of more than `CPU_CHUNK` entries per device runs in equal chunks of at most
    that many per device, the last padded: inside jit each device maps fn over its own
    chunks in turn (a `lax.map` in the `shard_map`), outside jit each chunk is one call. In a
    multi-process run every process passes the same whole batch; outside jit each gets
    the whole result (`whole`), inside jit the result stays one global array split over
    the processes. fn must not call `over_devices` itself.
    """
    n_devices = len(jax.devices())
    n = _size(batch)
    if n < n_devices:
        return fn(batch, *shared)
    if jax.default_backend() == "cpu" and n > CPU_CHUNK * n_devices:
        return _in_chunks(fn, batch, CPU_CHUNK * n_devices, shared)
    pad = -n % n_devices
    if pad:
        batch = padded(batch, n + pad)
    if _tracing(batch):  # on one device there is nothing to split
        share = (n + pad) // n_devices
        out = (
            fn(batch, *shared) if n_devices == 1 else _device_local_chunks(fn, batch, share, shared)
        )
    else:
        out = fn(jax.device_put(batch, batch_sharding()), *shared)
        if jax.process_count() > 1:
            out = whole(out)
    return jax.tree.map(lambda x: x[:n], out) if pad else out


def _in_chunks(fn, batch, most: int, shared):
    """`over_devices`' fn(batch) in equal chunks of at most `most` entries (a multiple of
    the device count), each split over all devices."""
    n, n_devices = _size(batch), len(jax.devices())
    size = chunk_size(n, most)
    size += -size % n_devices
    count = -(-n // size)
    batch = padded(batch, count * size)
    if _tracing(batch):
        out = _device_local_chunks(fn, batch, size // n_devices, shared)
    else:
        parts = [
            over_devices(
                fn, jax.tree.map(lambda x, i=i: x[i * size : (i + 1) * size], batch), shared
            )
            for i in range(count)
        ]
        out = jax.tree.map(lambda *xs: jnp.concatenate(xs), *parts)
    return jax.tree.map(lambda x: x[:n], out)


def _tracing(batch) -> bool:
    """Whether this runs inside a JAX transformation (jit, grad, vmap): a traced batch, or
    a concrete one closed over by a traced function, whose chunks must then be one loop
    in the program rather than one copy of fn per chunk."""
    traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(batch))
    return traced or not jax._src.core.trace_state_clean()


def _device_local_chunks(fn, batch, per_device: int, shared):
    """fn(·, *shared) over `batch`, each device mapping it over its own share in chunks of
    `per_device` entries (fn on the whole share where it is one chunk), `shared` an input
    of the `shard_map` that every device gets whole. Under
    `shard_map` a device's loop is its own. The same loop split over the devices by
    XLA's partitioner sums the cotangent of a value fn closes over (the gains) across
    the devices at every step of reverse mode: 2-6x slower at batch 1024, 131x the
    forward pass at batch 8 (docs/performance.md). check_vma=False: with the check,
    tracing fails on the rollout's scan, whose carries start from constants
    (unvarying) and come out varying. Without
    it, the cotangent of `shared` (the gains) is summed over the devices, as it must
    be: every output keeps the batch axis (tests/test_devices.py checks the
    gradient on three devices)."""

    def local(share, shared):
        if _size(share) == per_device:
            return fn(share, *shared)
        chunks = jax.tree.map(lambda x: x.reshape(-1, per_device, *x.shape[1:]), share)
        out = jax.lax.map(lambda chunk: fn(chunk, *shared), chunks)
        return jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), out)

    spec = PartitionSpec(BATCH_AXIS)
    in_specs = (spec, PartitionSpec())
    return jax.shard_map(local, mesh=_mesh(), in_specs=in_specs, out_specs=spec, check_vma=False)(
        batch, tuple(shared)
    )
