"""How the benchmark times a case: the sizes of a run, and the best of a few runs of a
program compiled ahead of time."""

import time

import jax

REPEATS = 3  # timed runs of a forward pass or a baseline rollout; the best counts

SIZES = {
    "full": dict(t_final=20.0, batches=(1, 64, 1024, 4096), grad_batch=1024, ivp_batch=2),
    "quick": dict(t_final=1.0, batches=(1, 1024), grad_batch=8, ivp_batch=1),
}


def best_of(repeats: int, fn, *args):
    """(best seconds of `repeats` calls, the last result)."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - start)
    return best, out


def timed(fn, *args, compiled_out=None, repeats=1):
    """(compile seconds, run seconds, result): compiled ahead of time, then the best of
    `repeats` runs.

    compiled_out: a list that receives the compiled function, for its memory analysis.
    """
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    if compiled_out is not None:
        compiled_out.append(compiled)
    run_s, out = best_of(repeats, lambda: jax.block_until_ready(compiled(*args)))
    return compile_s, run_s, out


def cast(tree, dtype):
    """Every leaf of `tree` as `dtype`."""
    return jax.tree.map(lambda x: x.astype(dtype), tree)
