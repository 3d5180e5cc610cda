"""The house in layers: every import in wmrjax, tuning and experiments runs one way,
from a higher layer to its own or a lower one (docs/architecture.md)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
# lowest first; a module may import from its own layer or one listed before it
LAYERS = (
    "wmrjax._infra",
    "wmrjax.params",
    "wmrjax.model",
    "wmrjax.control",
    "wmrjax.sim",
    "wmrjax.io",
    "wmrjax.search",
    "wmrjax.identification",
    "wmrjax.registry",
    "wmrjax.shorthands",
    "wmrjax",
    "tuning",
    "experiments",
)


def layer_of(module: str) -> int:
    """The rank of the layer that holds `module` (its longest matching prefix)."""
    matches = [
        i for i, layer in enumerate(LAYERS) if module == layer or module.startswith(layer + ".")
    ]
    return max(matches, key=lambda i: len(LAYERS[i]))


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import of our packages in the file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
            if node.module in ("wmrjax", "experiments", "tuning"):  # from wmrjax import x
                names += [f"{node.module}.{alias.name}" for alias in node.names]
            found += [(node.lineno, name) for name in names]
        elif isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
    return [(line, name) for line, name in found if name.split(".")[0] in LAYERS]


SOURCES = sorted(
    path
    for package in ("wmrjax", "tuning", "experiments")
    for path in (ROOT / package).rglob("*.py")
    if "notebooks" not in path.parts
)


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_run_one_way(path):
    here = module_name(path)
    upward = [
        f"line {line}: {name} ({LAYERS[layer_of(name)]})"
        for line, name in imports(path)
        if layer_of(name) > layer_of(here)
        and not (here == "wmrjax" and name.startswith("wmrjax."))  # the re-exports
    ]
    assert not upward, f"{here} ({LAYERS[layer_of(here)]}) imports upward: {upward}"


def test_no_module_imports_a_private_name_of_another_module():
    """`from wmrjax.x import _y` across modules: a private helper used elsewhere is public."""
    private = [
        f"{path.relative_to(ROOT)}:{node.lineno} {node.module}.{alias.name}"
        for path in SOURCES
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("wmrjax")
        for alias in node.names
        if alias.name.startswith("_")
    ]
    assert not private, private
