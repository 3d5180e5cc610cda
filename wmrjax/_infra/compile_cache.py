"""JAX's persistent compilation cache: compiled rollouts kept on disk between runs.

Compiling a rollout takes seconds (most of a short run); with the cache on, a
second process with the same shapes, dtypes, flags and versions loads the
compiled code instead. The CLIs turn it on unless --no-compile-cache; library
users call `enable_compile_cache()` once, before the first rollout.
"""

import argparse
import os
from pathlib import Path

import jax

# store every program, the quick ones too: docs/performance.md, "Compile times, and the main job"
MIN_COMPILE_SECONDS = 0.0


def default_cache_dir() -> Path:
    """$WMRJAX_CACHE_DIR, else $XDG_CACHE_HOME/wmrjax/jax, else ~/.cache/wmrjax/jax."""
    if "WMRJAX_CACHE_DIR" in os.environ:
        return Path(os.environ["WMRJAX_CACHE_DIR"])
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "wmrjax" / "jax"


def enable_compile_cache(directory: str | os.PathLike | None = None) -> Path:
    """Store and reuse compiled programs in `directory` (default: `default_cache_dir()`).

    Returns the directory. Call it before the first compilation: JAX opens the
    cache once per process, and a later call with another directory has no
    effect. Entries are keyed by the program, the XLA flags and the jax
    version, so stale ones are never reused (delete the directory to reclaim
    the space).
    """
    path = Path(directory) if directory is not None else default_cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return path


def add_compile_cache_flag(parser: argparse.ArgumentParser) -> None:
    """Add --no-compile-cache (dest `compile_cache`, default True) to a CLI."""
    parser.add_argument(
        "--no-compile-cache",
        dest="compile_cache",
        action="store_false",
        help=f"do not keep compiled code on disk (default: kept in {default_cache_dir()}, "
        "which makes a repeated run start in seconds; WMRJAX_CACHE_DIR moves it)",
    )
