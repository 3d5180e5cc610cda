"""What the experiment scripts share: JAX's set-up, the output directory, a gains file."""

import argparse
import datetime
from pathlib import Path

import jax

from wmrjax.compile_cache import enable_compile_cache
from wmrjax.devices import configure_cpu


def start_jax(compile_cache: bool) -> None:
    """Every core a device, float64, and (unless switched off) the on-disk compile cache."""
    configure_cpu(strict=False)
    jax.config.update("jax_enable_x64", True)
    if compile_cache:
        enable_compile_cache()


def output_dir(given: str | None, name: str) -> Path:
    """--out, or a fresh ./wmrjax-runs/<name>-<time>; created."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(given) if given else Path("wmrjax-runs") / f"{name}-{stamp}"
    out.mkdir(parents=True, exist_ok=True)
    return out


def load_gains(parser: argparse.ArgumentParser, path: str | None, option: str = "--gains"):
    """The `Gains` of a JSON file (None for None); a bad file is a usage error that
    names `option`, the flag that gave the path."""
    if path is None:
        return None
    from wmrjax import Gains

    try:
        return Gains.load(path)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        parser.error(f"{option} {path}: {exc}")
