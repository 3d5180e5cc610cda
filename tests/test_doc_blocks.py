"""Every python block of docs/*.md runs as written.

The convention, in a fence's info string:
- ```python: the block runs. The blocks of one file run in order, in one namespace, in
  a fresh Python process (so a block's `jax.config.update` or compile cache stays there)
  whose working directory is a temporary one, with warnings as errors and strict rank
  promotion, as the tests run.
- ```python excerpt: a fragment (names it does not define) or minutes of work; not run.
- ```python continues=FILE: the block continues FILE's example (a path from the
  repository root): FILE's python blocks run first, in the same namespace.
A block in any other fence (```, an indented block) is not run: those are shell
commands and printed output.
"""

import builtins
import json
import os
import re
import subprocess
import symtable
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
_FENCE = re.compile(r"^```(py\S*)([^\n]*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
_RUN = """
import json, sys
namespace = {"__name__": "__main__"}
for where, source in json.load(sys.stdin):
    exec(compile(source, where, "exec"), namespace)
"""


def python_blocks(path: Path) -> list[tuple[str, str, list[str], str]]:
    """(where, language, info words after it, source) of each ```py... block of a file;
    where is "FILE:LINE", the fence's line, FILE from the repository root."""
    text = path.read_text()
    return [
        (
            f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, m.start()) + 1}",
            m.group(1),
            m.group(2).split(),
            m.group(3),
        )
        for m in _FENCE.finditer(text)
    ]


def runnable(path: Path) -> list[tuple[str, str]]:
    """(where, source) of the blocks that run for `path`, in order, with what they continue."""
    blocks = []
    for where, _, info, source in python_blocks(path):
        continued = [word.removeprefix("continues=") for word in info if word != "excerpt"]
        blocks += [block for name in continued for block in runnable(ROOT / name)]
        if "excerpt" not in info:
            blocks.append((where, source))
    return blocks


def _globals(source: str) -> tuple[set[str], set[str]]:
    """The global names that a block reads (in any scope) and those it defines."""
    top = symtable.symtable(source, "<block>", "exec")
    tables, read = [top], set()
    while tables:
        table = tables.pop()
        tables += table.get_children()
        read |= {s.get_name() for s in table.get_symbols() if s.is_global() and s.is_referenced()}
    return read, {s.get_name() for s in top.get_symbols() if s.is_assigned() or s.is_imported()}


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_python_block_is_marked_or_reads_only_what_is_defined_before_it(path):
    """Fast, without running: the info words are known, and a block that runs reads no
    name that neither it, an earlier block nor the builtins define."""
    for where, language, info, source in python_blocks(path):
        assert language == "python", f"{where}: write ```python, not ```{language}"
        compile(source, where, "exec")  # an excerpt too is Python
        for word in info:
            continued = ROOT / word.removeprefix("continues=")
            assert word == "excerpt" or (word.startswith("continues=") and continued.is_file()), (
                f"{where}: {word!r} is neither excerpt nor continues=FILE of an existing file"
            )
    defined = set(dir(builtins))
    for where, source in runnable(path):
        read, assigned = _globals(source)
        assert read <= defined | assigned, (
            f"{where} reads undefined {sorted(read - defined - assigned)}"
        )
        defined |= assigned


@pytest.mark.slow  # rollouts at the sizes the docs show: 20 s horizons, batches of 64
@pytest.mark.parametrize("path", [p for p in DOCS if runnable(p)], ids=lambda p: p.name)
def test_the_python_blocks_of_a_doc_run_as_written(path, tmp_path):
    env = {
        **os.environ,
        "JAX_NUMPY_RANK_PROMOTION": "raise",
        "WMRJAX_CACHE_DIR": str(tmp_path / "cache"),
    }
    proc = subprocess.run(
        [sys.executable, "-W", "error", "-c", _RUN],
        input=json.dumps(runnable(path)),
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
