"""Tuned parameters out, in the formats a robot reads: JSON, YAML, and a ROS 2 parameter file.

The parameters are the plain dict of `Gains.to_dict()` or `ParamSpace.to_dict(params)`:
{name: float or list of floats}, names possibly dotted ("outer.kp") or nested dicts.
Each format's default file name is in `FILE_NAMES`:

    json  gains.json       json.dumps(params, indent=2), as the tuner's gains.json
    yaml  gains.yaml       name: value  # comment
    ros2  gains_ros2.yaml  <node>: ros__parameters: name: value  # comment

The YAML text is written here (PyYAML writes no comments) so that PyYAML (YAML 1.1)
and ROS 2's parser both read every float back as the same float: repr precision,
always with a dot ("1.0e-05", not "1e-05", which YAML 1.1 reads as a string), inf
and nan as .inf, -.inf and .nan, lists as flow sequences; ints are written as
floats (a ROS 2 double). `load_exported` reads any of the three back.
"""

import json
import math
import os
import re
from collections.abc import Iterable
from pathlib import Path

from wmrjax.params.space import load_json

FORMATS = ("json", "yaml", "ros2")
FILE_NAMES = {"json": "gains.json", "yaml": "gains.yaml", "ros2": "gains_ros2.yaml"}

# the robust controller's gains (`wmrjax.Gains`); FL reads the same fields with K in 1/s
GAIN_UNITS = {
    "lam": "Λ diagonal, outer-loop error decay rates, 1/s",
    "k": "K diagonal, inner-loop damping of s = v - v_c, N·m·s/rad",
    "h": "H, adaptation rate of the kinematic robust gain Γ̂, 1/s",
    "psi": "Ψ, adaptation rate of the dynamic robust gain Ŷ, N·m·s/rad per s",
    "varsigma": "ς, boundary layer of the kinematic robust term, m",
    "kappa": "κ, boundary layer of the dynamic robust term, rad/s",
}

_TOKEN = "[A-Za-z_][A-Za-z0-9_]*"
_KEY = re.compile(rf"{_TOKEN}(?:\.{_TOKEN})*")  # a parameter name, dots separating namespaces
_NODE = re.compile(rf"/\*\*|/?(?:{_TOKEN}/)*{_TOKEN}")  # node, /namespace/node, or /** (all)
_YAML_WORDS = {"y", "n", "yes", "no", "true", "false", "on", "off", "null"}  # quoted as keys


def export(
    params: dict,
    path: str | os.PathLike,
    format: str,
    *,
    node: str = "wmrjax_controller",
    comments: dict[str, str] | None = None,
    header: str | None = None,
) -> None:
    """Write params to path in format ("json", "yaml" or "ros2").

    node: the ROS 2 node the ros2 file configures: a name, "/namespace/name", or
    "/**" for every node. comments: {parameter name: text} written after the
    parameter's value (dotted names for nested entries); None: `GAIN_UNITS` when
    params are exactly `Gains`' fields, else none. header: text written as "#"
    lines at the top of the YAML files. JSON holds neither comments nor header.
    A bad name, value, node, comment or format raises ValueError, and nothing is written.
    """
    text = _text(params, format, node=node, comments=comments, header=header)
    Path(path).write_text(text, encoding="utf-8")


def check_exportable(
    params: dict, formats: str | Iterable[str] = FORMATS, *, node: str = "wmrjax_controller"
) -> None:
    """Raise the ValueError that `export` would raise for params in any of formats
    (a name, value or node that the format cannot hold), and write nothing: a tool
    checks its export before a long run rather than after it."""
    for format in _formats(formats):
        _text(params, format, node=node)


def _text(
    params, format: str, *, node: str = "wmrjax_controller", comments=None, header=None
) -> str:
    """The file's text, or a ValueError naming what the format cannot hold."""
    _check_format(format)
    if not isinstance(params, dict) or not params:
        raise ValueError(f"params must be a non-empty dict (as to_dict gives), got {params!r}")
    names = _names(params, ros2=format == "ros2")
    if format == "json":
        text = json.dumps(params, indent=2) + "\n"
    else:
        if comments is None:
            comments = GAIN_UNITS if params.keys() == GAIN_UNITS.keys() else {}
        unknown = sorted(set(comments) - set(names))
        if unknown:
            raise ValueError(f"comments name no parameter: {unknown}; the parameters are {names}")
        for name, comment in comments.items():
            if "\n" in comment:
                raise ValueError(f"the comment on {name} must be one line, got {comment!r}")
        lines = [f"# {line}".rstrip() for line in (header or "").splitlines()]
        if format == "yaml":
            lines += _lines(params, 0, comments)
        else:
            if not _NODE.fullmatch(node):
                raise ValueError(
                    f"node {node!r} is not a ROS 2 node name: letters, digits and underscores, "
                    'not starting with a digit, optionally after a "/namespace/", or "/**"'
                )
            lines += [f"{_key(node)}:", "  ros__parameters:", *_lines(params, 4, comments)]
        text = "\n".join(lines) + "\n"
    return text


def export_all(
    params: dict, out_dir: str | os.PathLike, formats: str | Iterable[str] = FORMATS, **kw
) -> list[Path]:
    """Write params into out_dir (created if missing) under `FILE_NAMES`; the paths written.

    formats: format names, or one comma-separated string ("json,yaml,ros2");
    kw: `export`'s node, comments and header. Every file's text is made before the
    first is written, so a ValueError leaves none behind.
    """
    formats = _formats(formats)
    texts = [_text(params, format, **kw) for format in formats]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / FILE_NAMES[format] for format in formats]
    for text, path in zip(texts, paths, strict=True):
        path.write_text(text, encoding="utf-8")
    return paths


def load_exported(path: str | os.PathLike) -> dict:
    """The parameters in a file written by `export` (e.g. for `Gains.from_dict`).

    A .json file is read as JSON, any other as YAML (needs PyYAML); of a ROS 2
    parameter file for one node, the mapping under ros__parameters. A file that
    does not parse, or holds no mapping, raises ValueError naming it.
    """
    path = Path(path)
    if path.suffix == ".json":
        return load_json(path, _mapping)
    try:
        import yaml
    except ImportError:
        raise ImportError(f"reading {path} needs PyYAML: pip install pyyaml") from None
    try:
        data = _mapping(yaml.safe_load(path.read_text(encoding="utf-8")))
        node = next(iter(data.values())) if len(data) == 1 else None
        if isinstance(node, dict) and list(node) == ["ros__parameters"]:
            data = _mapping(node["ros__parameters"])
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not valid YAML: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return data


def _formats(formats: str | Iterable[str]) -> list[str]:
    """Format names, without repeats, from a list or one comma-separated string; checked."""
    if isinstance(formats, str):
        formats = [f.strip() for f in formats.split(",")]
    formats = list(dict.fromkeys(formats))
    for format in formats:
        _check_format(format)
    return formats


def _check_format(format: str) -> None:
    if format not in FORMATS:
        raise ValueError(f"unknown export format {format!r}; the formats are {FORMATS}")


def _mapping(data) -> dict:
    if not isinstance(data, dict):
        raise ValueError(f"expected a mapping of parameters, got {data!r}")
    return data


def _names(params: dict, ros2: bool, prefix: str = "") -> list[str]:
    """The dotted names of params' entries, nested ones too; ValueError naming a bad one."""
    names = []
    for key, value in params.items():
        name = f"{prefix}{key}"
        if not isinstance(key, str) or not _KEY.fullmatch(key):
            raise ValueError(
                f"parameter name {name!r} is not a ROS 2 parameter name: letters, digits and "
                "underscores, not starting with a digit (dots separate namespaces)"
            )
        names.append(name)
        if isinstance(value, dict):
            if ros2 and not value:
                raise ValueError(f"{name}: a ROS 2 parameter namespace cannot be empty")
            names += _names(value, ros2, f"{name}.")
        else:
            _check_value(name, value, ros2)
    if ros2 and len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"the ROS 2 parameter names {twice} occur twice")
    return names


def _check_value(name: str, value, ros2: bool) -> None:
    if isinstance(value, list):
        if ros2 and (not value or any(isinstance(v, list) for v in value)):
            raise ValueError(
                f"{name}: a ROS 2 parameter is a number or a non-empty flat list of numbers, "
                f"got {value!r}"
            )
        for v in value:
            _check_value(name, v, ros2)
    elif isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(
            f"{name} must be a float or a list of floats (as to_dict gives), got {value!r}"
        )


def _lines(params: dict, indent: int, comments: dict[str, str], prefix: str = "") -> list[str]:
    """`name: value  # comment` lines of params, nested dicts as indented mappings."""
    lines = []
    for key, value in params.items():
        name = f"{prefix}{key}"
        comment = f"  # {comments[name]}" if name in comments else ""
        head = f"{' ' * indent}{_key(key)}:"
        if isinstance(value, dict) and value:
            lines.append(head + comment)
            lines += _lines(value, indent + 2, comments, f"{name}.")
        else:
            lines.append(f"{head} {_value(value)}{comment}")
    return lines


def _key(key: str) -> str:
    """key, quoted where YAML 1.1 would read it as a bool or null."""
    return f'"{key}"' if key.lower() in _YAML_WORDS else key


def _value(value) -> str:
    """A float, list or empty dict as YAML that reads back exactly (and as floats)."""
    if isinstance(value, dict):
        return "{}"
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    x = float(value)
    if math.isnan(x):
        return ".nan"
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = repr(x)
    return text if "." in text else text.replace("e", ".0e")
