"""What every command-line tool shares: its exit statuses, the rules of its output
directory, and its progress display.

The exit statuses are one table (`EXIT_HELP`, printed by every tool's --help):
0 done; 1 an unexpected error; 2 a usage error, with nothing written; 3 the tuner
ended worse than it started and returned a fallback; 4 a failed identification;
5 the run finished, but a step after it (export, plots) failed.
"""

import argparse
import datetime
import sys
from collections.abc import Iterable
from pathlib import Path

from tqdm import tqdm

DONE = 0
ERROR = 1  # an unexpected error: Python's own status for an uncaught exception
USAGE = 2  # argparse's own status for parser.error
FALLBACK = 3
FAILED_IDENTIFICATION = 4
AFTER_RUN_FAILED = 5

EXIT_HELP = """\
exit status (every wmrjax command):
  0  done
  1  an unexpected error
  2  a usage error: a bad option or input, found before anything ran; nothing written
  3  tuning.optimize: the tuner ended worse than it started on the held-out loss and
     returned a fallback (the best evaluated iterate, or the initial gains), or it
     returned the initial gains unchanged (nothing it tried scored below them); with
     --robust adversarial: no evaluated iterate met its criterion, the initial gains
  4  tuning.identify: a failed identification (the fit does not explain its log);
     identified.json is written, marked failed
  5  the run finished and its results are written, but a step after it (an export,
     a plot) failed: a WARNING says which"""


class OutputDirError(ValueError):
    """A --out that a run may not write into (a usage error)."""


def add_out_flags(parser: argparse.ArgumentParser, default_text: str) -> None:
    """--out DIR and --overwrite, with their help; default_text: where a run writes
    without --out."""
    parser.add_argument(
        "--out", metavar="DIR", default=None, help=f"output directory (default: {default_text})"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a --out that is not empty: first remove the files that a run of this "
        "command writes there (nothing else); without it a non-empty --out is refused",
    )


def add_quiet_flag(parser: argparse.ArgumentParser) -> None:
    """--quiet: no progress display."""
    parser.add_argument(
        "--quiet", action="store_true", help="no progress display (results are still printed)"
    )


def params_from_flag(parser: argparse.ArgumentParser, controller, path, option: str = "--gains"):
    """The controller's parameters in the JSON file at path, read with its space
    (`space().load`, `check_params`); its `default_params()` for None. A bad file is a
    usage error naming `option`, the flag that gave the path, and so is a controller
    that cannot be rolled out with them (`tuning.preflight.check_controller`)."""
    from tuning.preflight import check_controller

    if path is None:
        params = controller.default_params()
    else:
        try:
            params = controller.space().load(path)
            controller.check_params(params)
        except OSError as exc:
            parser.error(f"{option} {path}: {exc.strerror}")
        except ValueError as exc:  # the space's message starts with the path: said once
            parser.error(f"{option} {path}: {str(exc).removeprefix(f'{path}: ')}")
    try:
        check_controller(controller, params)
    except ValueError as exc:
        parser.error(f"--controller: {exc}")
    return params


def fresh_name(name: str) -> Path:
    """./wmrjax-runs/<name>-<time>: a new run's default directory."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("wmrjax-runs") / f"{name}-{stamp}"


def output_dir(
    given: str | Path | None,
    name: str,
    writes: Iterable[str],
    *,
    overwrite: bool = False,
    resume: bool = False,
) -> Path:
    """The directory a run writes to, created: given, or `fresh_name(name)`.

    writes: glob patterns of the files the command writes there (e.g. "gains*.json").
    A directory that holds anything is refused (`OutputDirError`, nothing touched),
    so that its files never mix with another run's, unless resume (the run continues
    there) or overwrite: then the files matching `writes` are removed first, and
    nothing else.
    """
    out = Path(given) if given is not None else fresh_name(name)
    if out.exists() and not out.is_dir():
        raise OutputDirError(f"--out {out} is a file, not a directory")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held and not resume:
        if not overwrite:
            shown = ", ".join(held[:5]) + (f" and {len(held) - 5} more" if len(held) > 5 else "")
            raise OutputDirError(
                f"--out {out} is not empty (it holds {shown}): choose a new directory, or "
                "--overwrite to replace this command's files there (nothing else is removed)"
            )
        for pattern in writes:
            for path in out.glob(pattern):
                if path.is_file():
                    path.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"--out {out}: cannot create the directory ({exc.strerror})") from None
    return out


def progress(total: int | None, what: str, *, quiet: bool = False, unit: str = "it") -> tqdm:
    """A progress display on stderr (tqdm): count done, elapsed time, and the time
    left where `total` is known; quiet: none. Update with `.update(n)` and
    `.set_postfix_str(...)`; close it (or use it as a context manager)."""
    return tqdm(
        total=total,
        desc=what,
        unit=unit,
        disable=quiet,
        file=sys.stderr,
        mininterval=1.0,
        dynamic_ncols=True,
        leave=True,
    )


def warn(message: str) -> None:
    """A WARNING line on stderr, flushed."""
    print(f"WARNING: {message}", file=sys.stderr, flush=True)
