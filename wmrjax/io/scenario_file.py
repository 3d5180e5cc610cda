"""A single scenario as JSON: every leaf by field name, in the units of `wmrjax.Scenario`.

The format is the scenario's own nesting, {"slip": {"bias": [...], ...}, "disturbance":
{...}, "target": {...}, "pose0": [...], "robot": {"m_g": ..., ...}, "estimate": {...}},
with ±inf written as the strings "inf" and "-inf" (JSON has no infinity) and absent knots as null.
"""

import json
import math
import os
from pathlib import Path

import numpy as np

from wmrjax.model.checks import check_scenario
from wmrjax.model.robot import RobotParams
from wmrjax.model.scenario import Scenario, Sinusoid, SlipProfile, Target, float_array
from wmrjax.params.space import load_json

_PARTS = {"slip": SlipProfile, "disturbance": Sinusoid, "target": Target, "robot": RobotParams}
_PARTS["estimate"] = RobotParams
_OPTIONAL = {"slip": ("ramp", "knots", "knot_step"), "robot": ("torque_limit",)}
_OPTIONAL["estimate"] = _OPTIONAL["robot"]


def _plain(value):
    """A leaf as JSON: numbers and nested lists, inf as "inf", None as None."""
    if value is None:
        return None

    def entry(x):
        return x if isinstance(x, list) or math.isfinite(x) else str(x)  # "inf", "-inf"

    listed = np.asarray(value, dtype=float).tolist()
    if not isinstance(listed, list):
        return entry(listed)
    return [[entry(x) for x in row] if isinstance(row, list) else entry(row) for row in listed]


def _array(value, name: str):
    if value is None:
        return None
    try:
        return float_array(np.asarray(value, dtype=float))  # float("inf") reads "inf"
    except (TypeError, ValueError):
        raise ValueError(
            f"scenario.{name} must be a number or a list of numbers, got {value!r}"
        ) from None


def scenario_to_dict(scenario: Scenario) -> dict:
    """A single scenario (no batch axis) as a JSON-ready dict."""
    check_scenario(scenario)
    data = {}
    for field, value in zip(Scenario._fields, scenario, strict=True):
        if field in _PARTS:
            data[field] = {k: _plain(v) for k, v in value._asdict().items()}
        else:
            data[field] = _plain(value)
    return data


def scenario_from_dict(data: dict) -> Scenario:
    """Inverse of `scenario_to_dict`; a missing or unknown key, or a bad value, raises
    ValueError naming it. Optional: slip.ramp (0), slip.knots and slip.knot_step (none),
    robot.torque_limit and estimate.torque_limit (no limit)."""
    if not isinstance(data, dict):
        raise ValueError(f"a scenario file holds an object, got {type(data).__name__}")
    _check_keys(data, Scenario._fields, (), "scenario")
    parts = {}
    for field in Scenario._fields:
        value = data[field]
        if field not in _PARTS:
            parts[field] = _array(value, field)
            continue
        kind = _PARTS[field]
        if not isinstance(value, dict):
            raise ValueError(f"scenario.{field} must be an object of {list(kind._fields)}")
        _check_keys(value, kind._fields, _OPTIONAL.get(field, ()), f"scenario.{field}")
        parts[field] = kind(**{k: _array(v, f"{field}.{k}") for k, v in value.items()})
    scenario = Scenario(**parts)
    check_scenario(scenario)
    return scenario


def _check_keys(data: dict, fields, optional, where: str) -> None:
    missing = sorted(set(fields) - set(data) - set(optional))
    unknown = sorted(set(data) - set(fields))
    if missing or unknown:
        raise ValueError(f"{where}: missing keys {missing}, unknown keys {unknown}")


def save_scenario(scenario: Scenario, path: str | os.PathLike) -> None:
    """Write a single scenario as JSON (`scenario_to_dict`)."""
    Path(path).write_text(json.dumps(scenario_to_dict(scenario), indent=2) + "\n")


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read a scenario written by `save_scenario`, or its "scenario" entry if the file
    holds one (an identified.json of `wmrjax.identify`)."""

    def parse(data):
        if isinstance(data, dict) and "scenario" in data:
            data = data["scenario"]
        return scenario_from_dict(data)

    return load_json(path, parse)
