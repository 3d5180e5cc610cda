"""What the experiment scripts share: JAX's set-up, the command line (parser, controller,
parameters, output directory, steps after the run), and the notebooks' set-up."""

import argparse
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

import jax

from tuning.cli import AFTER_RUN_FAILED, EXIT_HELP, OutputDirError, output_dir, warn
from wmrjax._infra.compile_cache import enable_compile_cache
from wmrjax._infra.devices import configure_cpu


def start_jax(compile_cache: bool) -> None:
    """Every core a device, float64, and (unless switched off) the on-disk compile cache."""
    configure_cpu(strict=False)
    jax.config.update("jax_enable_x64", True)
    if compile_cache:
        enable_compile_cache()


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The description and epilog as written; "(default: X)" after a flag's help where
    the help does not say it and X is a value (not None, and not a switch's bool)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if (
            "default" in text
            or action.default in (None, argparse.SUPPRESS)
            or isinstance(action.default, bool)
        ):
            return text
        return f"{text} (default: %(default)s)"


def make_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """An experiment's parser: its description, each flag's default, and the exit
    statuses (`tuning.cli.EXIT_HELP`) as the epilog of --help."""
    return argparse.ArgumentParser(
        prog=prog, description=description, epilog=EXIT_HELP, formatter_class=_HelpFormatter
    )


def add_controller_flag(parser: argparse.ArgumentParser) -> None:
    """--controller NAME, FILE.py:CLASS or MODULE:CLASS (`controller_from_flag` reads it)."""
    parser.add_argument(
        "--controller",
        default="robust",
        metavar="SPEC",
        help="a name of wmrjax.registry.CONTROLLERS, or FILE.py:CLASS or MODULE:CLASS for a "
        "controller of your own (default: %(default)s)",
    )


def controller_from_flag(parser: argparse.ArgumentParser, spec: str, **options):
    """The controller `spec` names (`wmrjax.registry.build_controller`) with the options
    given (not None); a bad spec, or an option that is not a field of the controller,
    is a usage error naming its flag."""
    from tuning.preflight import check_settings_apply
    from wmrjax._infra.validation import check_component
    from wmrjax.control.protocol import Controller
    from wmrjax.registry import build_controller

    try:
        controller = build_controller(spec, **options)
        check_component("controller", controller, Controller)
        check_settings_apply(controller, options)
    except (ValueError, ImportError, TypeError) as exc:
        parser.error(f"--controller {spec}: {exc}")
    return controller


def checked_out(parser: argparse.ArgumentParser, args, name: str, writes: Iterable[str]) -> Path:
    """The run's output directory (`tuning.cli.output_dir` of --out and --overwrite;
    writes: glob patterns of the files the script writes there); a refused one is a
    usage error. Call it after every other check: it may remove files."""
    try:
        return output_dir(args.out, name, writes, overwrite=args.overwrite)
    except OutputDirError as exc:
        parser.error(str(exc))


def after_run(what: str, step: Callable, *args, **kwargs) -> None:
    """step(*args, **kwargs), a step after the results are written (a plot, an export): a
    failure is a WARNING naming `what`, and exit status `tuning.cli.AFTER_RUN_FAILED` (5)."""
    try:
        step(*args, **kwargs)
    except Exception as exc:  # any failure here leaves the written results valid
        warn(f"{what} failed after the results were written: {type(exc).__name__}: {exc}")
        raise SystemExit(AFTER_RUN_FAILED) from exc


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
