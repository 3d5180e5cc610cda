"""Scenarios as JSON: exact round trips, and errors that name the key."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_trees_equal

from wmrjax import paper_scenario, with_knots
from wmrjax.io.scenario_file import (
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
)


@pytest.mark.parametrize("knots", [False, True])
def test_round_trip_is_exact(tmp_path, knots):
    scenario = paper_scenario()
    if knots:
        scenario = with_knots(scenario, 4, 0.7, jnp.arange(12.0).reshape(4, 3) / 7)
    save_scenario(scenario, tmp_path / "s.json")
    text = (tmp_path / "s.json").read_text()
    assert "Infinity" not in text  # strict JSON: t_off = +inf is written "inf"
    assert_trees_equal(load_scenario(tmp_path / "s.json"), scenario)


def test_optional_fields_take_their_defaults():
    data = scenario_to_dict(paper_scenario())
    for key in ("ramp", "knots", "knot_step"):
        del data["slip"][key]
    del data["robot"]["torque_limit"]
    scenario = scenario_from_dict(json.loads(json.dumps(data)))
    assert float(scenario.slip.ramp) == 0.0 and scenario.slip.knots is None
    assert float(scenario.robot.torque_limit) == np.inf


def test_errors_name_the_key():
    data = scenario_to_dict(paper_scenario())
    del data["slip"]["amp"]
    with pytest.raises(ValueError, match=r"scenario.slip: missing keys \['amp'\]"):
        scenario_from_dict(data)
    data = scenario_to_dict(paper_scenario())
    data["robot"]["m_g"] = "heavy"
    with pytest.raises(ValueError, match="scenario.robot.m_g must be a number"):
        scenario_from_dict(data)
    data = scenario_to_dict(paper_scenario())
    data["robot"]["m_g"] = -1.0
    with pytest.raises(ValueError, match="robot.m_g must be positive"):
        scenario_from_dict(data)
    with pytest.raises(ValueError, match="unknown keys"):
        scenario_from_dict({**scenario_to_dict(paper_scenario()), "wind": 1.0})
