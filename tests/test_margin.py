"""Robustness margins: slip families scaled by ρ, the bisection, the command line."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from helpers import assert_trees_equal, exit_status, paper_gains_file, read_json

from experiments import worst_case
from wmrjax import (
    CostConfig,
    Gains,
    Positive,
    Robust,
    ScenarioSpace,
    Settings,
    paper_scenario,
    rollout,
)
from wmrjax.registry import SPACES
from wmrjax.search.margin import (
    ASCENT_COST,
    FAMILIES,
    Searcher,
    SlipFamily,
    ascent_steps,
    bisect,
    margin,
    probe,
)
from wmrjax.search.worst_case import Attack


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_a_family_at_its_reference_is_its_space_and_scales_only_its_slip(name):
    family = FAMILIES[name]()
    family.check()
    theta = family.space.sample(jax.random.PRNGKey(3), 1)[0]
    assert_trees_equal(family.scenario(theta, family.reference), family.space.scenario(theta))
    at, twice = (family.leaves(theta, f * family.reference) for f in (1.0, 2.0))
    for leaf in family.space.leaf_names:
        factor = 2.0 if leaf in family.scaled else 1.0
        np.testing.assert_allclose(twice[leaf], factor * np.asarray(at[leaf]), rtol=1e-15)
    assert SPACES[name if name != "sinusoids" else "paper_box"]().names() == family.space.names()


def test_a_family_scales_real_leaves_only():
    space = FAMILIES["sinusoids"]().space
    with pytest.raises(ValueError, match="Real leaves"):
        SlipFamily("bad", space, ("slip.nothing",), 2.0).check()
    with pytest.raises(ValueError, match="reference"):
        SlipFamily("bad", space, ("slip.amp",), 0.0).check()
    with pytest.raises(ValueError, match="must hold 0"):
        SlipFamily("bad", FAMILIES["patches"]().space, ("slip.t_on",), 2.0).check()
    positive = ScenarioSpace(paper_scenario(), {"estimate.m_g": Positive(1.0, 20.0)})
    with pytest.raises(ValueError, match="Real leaves"):
        SlipFamily("bad", positive, ("estimate.m_g",), 2.0).check()


@pytest.mark.parametrize("threshold", [0.0, 1.234, 7.99, math.inf])
def test_the_bisection_brackets_the_first_divergence_within_its_resolution(threshold):
    asked = []

    def diverges(rho):
        asked.append(rho)
        return rho > threshold

    low, high = bisect(diverges, rho_max=8.0, resolution=0.05)
    assert asked[0] == 8.0
    if threshold >= 8.0:
        assert (low, high, asked) == (8.0, None, [8.0])
        return
    assert len(asked) == 1 + math.ceil(math.log2(8.0 / 0.05))
    assert low <= threshold < high and high - low <= 0.05
    assert diverges(high) and (low == 0.0 or not diverges(low))


def test_a_probe_counts_its_rollouts_stops_at_a_divergence_and_shows_it():
    def evaluate(thetas, rho):  # value = surrogate = θ₀; θ₀ above 1.55 / ρ diverges
        return thetas[:, 0], thetas[:, 0], rho * thetas[:, 0] > 1.55

    def step(thetas, opt_state, rho):  # every restart climbs 0.1 a step
        value, _, lost = evaluate(thetas, rho)
        return thetas + 0.1, opt_state, value, lost

    search = Searcher(evaluate, step, optax.adam(0.1))
    draws = np.array([[0.1, 7.0], [0.5, 8.0], [0.2, 9.0], [0.4, 6.0]])
    # at ρ = 1 no draw diverges; the ascents start at the draws of θ₀ 0.5 and 0.4, and
    # the first reaches 1.6 before its 12th step, where it diverges
    found = probe(search, 1.0, draws, restarts=2, steps=20)
    assert found.diverged and found.rollouts == 4 + 12 * 2 * ASCENT_COST
    np.testing.assert_allclose(found.theta, [1.6, 9.1], rtol=1e-12)
    assert found.worst == pytest.approx(1.5)  # the healthy values seen: up to 1.5
    short = probe(search, 1.0, draws, restarts=2, steps=5)
    assert not short.diverged and short.rollouts == 4 + 5 * 2 * ASCENT_COST
    assert short.worst == pytest.approx(0.9) and short.theta == pytest.approx([0.9, 8.4])
    drawn = probe(search, 4.0, draws, restarts=2, steps=20)  # θ₀ > 0.3875 diverges at once
    assert drawn.diverged and drawn.rollouts == 4 and drawn.theta.tolist() == [0.5, 8.0]
    assert drawn.worst == 0.2


def test_margin_refuses_a_budget_that_buys_no_ascent_step():
    assert ascent_steps(2048, 4) == 64 and ascent_steps(31, 4) == 1 and ascent_steps(30, 4) == 0
    attack = Attack("ise", Robust(), Gains.paper())
    with pytest.raises(ValueError, match="buys no ascent step"):
        margin(attack, FAMILIES["knots"](), jax.random.PRNGKey(0), budget=30, restarts=4)
    with pytest.raises(ValueError, match="resolution"):
        margin(attack, FAMILIES["knots"](), jax.random.PRNGKey(0), resolution=9.0)


def test_the_command_line_margin_brackets_a_divergence_it_can_show(tmp_path):
    argv = ["--margin", "--quick", "--families", "patches", "--margin-resolution", "1"]
    argv += ["--gains", str(paper_gains_file(tmp_path / "gains.json")), "--quiet"]
    worst_case.main([*argv, "--out", str(tmp_path / "run"), "--no-compile-cache"])
    saved = read_json(tmp_path / "run" / "margin.json")
    found = saved["margins"]["patches"]
    probes = {p["rho"]: p for p in found["probes"]}
    assert len(found["probes"]) == 1 + 3  # 8 m/s, then halved to a bracket of 1 m/s
    for p in found["probes"]:  # --quick's budget: 32 draws, 4 steps of 2 restarts
        assert p["rollouts"] == 64 if not p["diverged"] else 32 <= p["rollouts"] <= 64
    assert found["bounded"] and 0 < found["diverged_at"] - found["rho"] <= 1.0
    assert probes[found["diverged_at"]]["diverged"]
    assert found["rho"] == 0.0 or not probes[found["rho"]]["diverged"]
    # the divergence reported at the bracket's top is one: rolled out again, alone
    family = FAMILIES["patches"]()
    slip = probes[found["diverged_at"]]["theta"]
    theta = family.space.to_vector(family.space.from_dict(slip))
    settings = Settings(dt=5e-3, t_final=4.0, cost=CostConfig(error_start=1.0, settle=3.0))
    scenario = family.space.scenario(jnp.asarray(theta))
    assert bool(rollout(Robust(), Gains.paper(), scenario, settings).costs.diverged)


def test_the_command_line_checks_the_margins_settings(capsys, tmp_path):
    for flags, message in [
        (["--families", "knots,waves"], "--families"),
        (["--budget", "6", "--restarts", "4"], "--budget"),
        (["--margin-max", "1", "--margin-resolution", "2"], "--margin-resolution"),
    ]:
        argv = ["--margin", *flags, "--out", str(tmp_path)]
        assert exit_status(worst_case.main, argv) == 2
        assert message in capsys.readouterr().err


def test_the_tuners_margin_is_refused_for_an_identified_robot():
    from tuning.config import TuneConfig

    TuneConfig.of(margin=True).checked()
    with pytest.raises(ValueError, match="--margin searches slips of the paper's scenario"):
        TuneConfig.of(margin=True, scenario="identified.json").checked()
