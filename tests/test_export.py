"""Export: tuned parameters as JSON, YAML and a ROS 2 parameter file, read back exactly."""

import math
import re
import sys

import jax
import numpy as np
import pytest

from wmrjax.control.gains import Gains, gain_space
from wmrjax.io.export import FILE_NAMES, FORMATS, GAIN_UNITS, export, export_all, load_exported

yaml = pytest.importorskip("yaml")

AWKWARD = {
    "tiny": 1e-05,
    "huge": 1e300,
    "negative_zero": -0.0,
    "subnormal": 5e-324,
    "largest": 1.7976931348623157e308,
    "big_integer": 1e16,
    "third": 1 / 3,
    "neg_exponent": [-1e-300, 2.5e-10, 6.02214076e23],
    "infinities": [math.inf, -math.inf],
    "not_a_number": math.nan,
    "robot.r": 0.05,  # a nested leaf as ParamSpace.to_dict names it
    "on": 1.0,  # a YAML 1.1 bool word as a key
    "outer": {"kp": [1e-05, 2.0], "inner": {"ki": 1e-07}},  # a user's nested params
}


def _same(read, written):
    """Exactly equal, floats read as floats, -0.0 and nan included."""
    if isinstance(written, dict):
        assert isinstance(read, dict) and list(read) == list(written)
        for key in written:
            _same(read[key], written[key])
    elif isinstance(written, list):
        assert isinstance(read, list) and len(read) == len(written)
        for r, w in zip(read, written, strict=True):
            _same(r, w)
    else:
        assert type(read) is float, (read, written)
        assert repr(read) == repr(written), (read, written)


@pytest.mark.parametrize("format", FORMATS)
def test_paper_gains_round_trip_to_gains(tmp_path, format):
    gains = Gains.paper()
    path = tmp_path / FILE_NAMES[format]
    export(gains.to_dict(), path, format)
    assert load_exported(path) == gains.to_dict()
    jax.tree.map(np.testing.assert_array_equal, Gains.from_dict(load_exported(path)), gains)


@pytest.mark.parametrize("format", FORMATS)
def test_awkward_values_round_trip_exactly(tmp_path, format):
    path = tmp_path / FILE_NAMES[format]
    export(AWKWARD, path, format, node="/**")
    _same(load_exported(path), AWKWARD)
    if format != "json":
        text = path.read_text(encoding="utf-8")
        assert "tiny: 1.0e-05" in text and "huge: 1.0e+300" in text
        assert "[.inf, -.inf]" in text and "not_a_number: .nan" in text
        loaded = yaml.safe_load(text)
        _same(loaded if format == "yaml" else loaded["/**"]["ros__parameters"], AWKWARD)


def test_ints_are_written_as_floats(tmp_path):
    export({"count": 3, "m": [1, 2]}, tmp_path / "p.yaml", "yaml")
    assert (tmp_path / "p.yaml").read_text() == "count: 3.0\nm: [1.0, 2.0]\n"


def test_json_is_what_the_tuner_writes(tmp_path):
    gains = Gains.paper()
    gain_space().save(gains, tmp_path / "tuner.json")
    export(gains.to_dict(), tmp_path / "gains.json", "json", header="ignored")
    assert (tmp_path / "gains.json").read_text() == (tmp_path / "tuner.json").read_text()


def test_ros2_file_has_node_parameters_header_and_units(tmp_path):
    path = tmp_path / "gains_ros2.yaml"
    header = "tuned by wmrjax 0.1.0 on 2025-01-01\nobjective: tracking"
    export(Gains.paper().to_dict(), path, "ros2", node="/robot1/controller", header=header)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[:4] == [
        "# tuned by wmrjax 0.1.0 on 2025-01-01",
        "# objective: tracking",
        "/robot1/controller:",
        "  ros__parameters:",
    ]
    assert lines[4] == "    lam: [2.0, 2.0]  # " + GAIN_UNITS["lam"]
    for name in Gains._fields:
        (line,) = [x for x in lines if x.startswith(f"    {name}: ")]
        assert line.endswith(f"  # {GAIN_UNITS[name]}")
    assert yaml.safe_load(path.read_text(encoding="utf-8")) == {
        "/robot1/controller": {"ros__parameters": Gains.paper().to_dict()}
    }


def test_nested_params_are_nested_mappings_with_their_comments(tmp_path):
    params = {"outer": {"kp": [1.0, 2.0], "kd": 0.5}, "k": 3.0}
    comments = {"outer.kp": "proportional gain, 1/s", "k": "spring, N/m"}
    export(params, tmp_path / "p.yaml", "ros2", node="pid", comments=comments)
    assert (tmp_path / "p.yaml").read_text(encoding="utf-8") == (
        "pid:\n"
        "  ros__parameters:\n"
        "    outer:\n"
        "      kp: [1.0, 2.0]  # proportional gain, 1/s\n"
        "      kd: 0.5\n"
        "    k: 3.0  # spring, N/m\n"
    )
    export(params, tmp_path / "q.yaml", "yaml")  # not the gains: no GAIN_UNITS on "k"
    assert "#" not in (tmp_path / "q.yaml").read_text(encoding="utf-8")


def test_export_all_writes_each_format_under_its_file_name(tmp_path):
    paths = export_all(Gains.paper().to_dict(), tmp_path / "run", "json, ros2,yaml")
    assert paths == [tmp_path / "run" / FILE_NAMES[f] for f in ("json", "ros2", "yaml")]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == sorted(FILE_NAMES.values())
    assert all(load_exported(p) == Gains.paper().to_dict() for p in paths)


@pytest.mark.parametrize("key", ["1abc", "kp-1", "", "a..b", "gains.0", "Λ", 3])
def test_a_bad_key_is_refused_by_name(tmp_path, key):
    with pytest.raises(ValueError, match=re.escape(f"parameter name {str(key)!r} is not a ROS 2")):
        export({"ok": 1.0, key: 1.0}, tmp_path / "p.json", "json")
    assert not (tmp_path / "p.json").exists()


def test_a_bad_nested_key_is_named_by_its_path(tmp_path):
    with pytest.raises(ValueError, match="'outer.k p'"):
        export({"outer": {"k p": 1.0}}, tmp_path / "p.yaml", "yaml")


@pytest.mark.parametrize("node", ["1node", "my-node", "", "a//b", "node/", "/*"])
def test_a_bad_node_name_is_refused(tmp_path, node):
    with pytest.raises(ValueError, match=re.escape(f"node {node!r} is not a ROS 2 node name")):
        export({"k": 1.0}, tmp_path / "p.yaml", "ros2", node=node)
    assert not (tmp_path / "p.yaml").exists()


def test_an_unknown_format_is_refused_listing_the_formats(tmp_path):
    listing = r"the formats are \('json', 'yaml', 'ros2'\)"
    with pytest.raises(ValueError, match="unknown export format 'xml'; " + listing):
        export({"k": 1.0}, tmp_path / "p.xml", "xml")
    with pytest.raises(ValueError, match="unknown export format 'xml'"):
        export_all({"k": 1.0}, tmp_path, "json,xml")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "params, format, message",
    [
        ({"k": True}, "json", "k must be a float or a list of floats"),
        ({"k": "5.0"}, "yaml", "k must be a float"),
        ({"k": np.ones(2)}, "yaml", "k must be a float"),
        ({"m": [[1.0, 2.0]]}, "ros2", "m: a ROS 2 parameter is a number or a non-empty flat"),
        ({"m": []}, "ros2", "m: a ROS 2 parameter is a number"),
        ({"a": {}}, "ros2", "a: a ROS 2 parameter namespace cannot be empty"),
        ({"a.b": 1.0, "a": {"b": 2.0}}, "ros2", r"names \['a.b'\] occur twice"),
        ({}, "yaml", "params must be a non-empty dict"),
    ],
)
def test_a_bad_value_is_refused(tmp_path, params, format, message):
    with pytest.raises(ValueError, match=message):
        export(params, tmp_path / "p", format)


def test_bad_comments_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"comments name no parameter: \['kq'\]"):
        export({"kp": 1.0}, tmp_path / "p.yaml", "yaml", comments={"kq": "1/s"})
    with pytest.raises(ValueError, match="the comment on kp must be one line"):
        export({"kp": 1.0}, tmp_path / "p.yaml", "yaml", comments={"kp": "1/s\nfast"})


def test_a_matrix_is_a_nested_list_outside_ros2(tmp_path):
    params = {"m": [[1.0, 2.0], [3.0, 4.5e-08]]}
    export(params, tmp_path / "p.yaml", "yaml")
    _same(load_exported(tmp_path / "p.yaml"), params)


def test_load_exported_refuses_what_export_does_not_write(tmp_path):
    (tmp_path / "bad.yaml").write_text("k: [1.0\n")
    with pytest.raises(ValueError, match="bad.yaml is not valid YAML"):
        load_exported(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1.0\n")
    with pytest.raises(ValueError, match="list.yaml: expected a mapping of parameters"):
        load_exported(tmp_path / "list.yaml")
    (tmp_path / "list.json").write_text("[1.0]\n")
    with pytest.raises(ValueError, match="list.json: expected a mapping of parameters"):
        load_exported(tmp_path / "list.json")


def test_load_exported_without_pyyaml_reads_json_and_says_how_to_get_yaml(tmp_path, monkeypatch):
    export_all({"k": 1.0}, tmp_path)
    monkeypatch.setitem(sys.modules, "yaml", None)
    assert load_exported(tmp_path / "gains.json") == {"k": 1.0}
    with pytest.raises(ImportError, match="pip install pyyaml"):
        load_exported(tmp_path / "gains_ros2.yaml")
