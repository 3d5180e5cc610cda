"""What the experiment scripts share: JAX's set-up, the output directory, a gains file,
and the notebooks' set-up."""

import argparse
import datetime
import os
import sys
from collections.abc import Callable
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


def start_notebook(name: str) -> Callable:
    """A research notebook's set-up: float64 and the on-disk compile cache (so a second
    run loads its compiled code); returns `show(figure, stem)`.

    show: figure is a matplotlib figure (closed after) or the path of a PNG that a
    plotting function wrote. In a Jupyter kernel it is displayed; in a plain
    `python NAME.py` run it is saved as $WMRJAX_NOTEBOOK_OUT/<stem>.png (default
    ./wmrjax-runs/notebook-<name>/) and the path printed.
    """
    import shutil

    import matplotlib.pyplot as plt

    jax.config.update("jax_enable_x64", True)
    enable_compile_cache()
    in_kernel = "ipykernel" in sys.modules
    out = Path(os.environ.get("WMRJAX_NOTEBOOK_OUT", Path("wmrjax-runs") / f"notebook-{name}"))

    def show(figure, stem: str) -> None:
        is_file = isinstance(figure, str | os.PathLike)
        if in_kernel:
            from IPython.display import Image, display

            display(Image(filename=str(figure)) if is_file else figure)
        else:
            out.mkdir(parents=True, exist_ok=True)
            path = out / f"{stem}.png"
            if is_file:
                shutil.copyfile(figure, path)
            else:
                figure.savefig(path, dpi=120)
            print(f"figure: {path}")
        if not is_file:
            plt.close(figure)

    return show
