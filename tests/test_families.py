"""The held-out report on slip families the run does not train on (tuning.families)."""

import jax
import numpy as np
import pytest
from helpers import assert_trees_equal

from tuning.config import TuneConfig
from tuning.datasets import family_sets, training_pool
from tuning.evaluation import METRICS
from tuning.families import UNSEEN, check_mixture, family_reports, mixture, worse_on_families
from wmrjax import SampleRanges, sample_scenarios


def test_the_family_sets_are_each_familys_draws_at_its_magnitude():
    config = TuneConfig.of(family_size=3, torque_limit=20.0, seed=4)
    sets = family_sets(config)
    assert sets.names == {name: [f"{name}_{i}" for i in range(3)] for name in UNSEEN}
    knots, bias = np.asarray(sets.batch.slip.knots), np.asarray(sets.batch.slip.bias)
    assert knots.shape == (6, 13, 3) and np.all(sets.batch.slip.knot_step == 1.0)
    assert 0 < np.abs(knots[:3]).max() <= UNSEEN["knots"] and np.all(bias[:3] == 0)
    assert np.all(knots[3:] == 0) and 0 < np.abs(bias[3:]).max() <= UNSEEN["patches"]
    assert np.all(sets.batch.robot.torque_limit == 20.0)
    assert_trees_equal(family_sets(config).batch, sets.batch)  # drawn from the run's seed
    other = family_sets(config.replace(seed=5)).batch.slip.knots
    assert not np.array_equal(np.asarray(other), knots)
    assert family_sets(config.replace(family_size=0)) is None
    assert family_sets(config.replace(scenario="identified.json")) is None


def _metrics(values: dict, diverged) -> dict:
    rows = {m: np.asarray(values.get(m, [1.0, 2.0, 1.0, 2.0]), dtype=float) for m in METRICS}
    return {**rows, "diverged": np.asarray(diverged)}


def test_the_promise_is_read_per_family_on_means_worst_cases_and_divergences():
    sets = family_sets(TuneConfig.of(family_size=2))
    before = _metrics({"peak_torque": [1.0, 3.0, 1.0, 3.0]}, [False] * 4)
    # knots: peak torque's mean falls (1.9 < 2) while its worst rises (3.3 > 3);
    # patches: patches_0 diverges (its peak torque, over a shorter window, is left out
    # of the means and worst cases), and patches_1's tracking rises
    after = _metrics(
        {"peak_torque": [0.5, 3.3, 9.0, 3.0], "tracking_error": [1.0, 2.0, 1.0, 2.5]},
        [False, False, True, False],
    )
    reports = family_reports(sets, before, after)
    assert list(reports) == list(UNSEEN)
    assert list(reports["knots"]["per_scenario"]) == ["knots_0", "knots_1"]
    assert list(reports["patches"]["per_scenario"]) == ["patches_1"]
    assert reports["patches"]["diverged"] == {"before": 0, "after": 1}
    assert reports["patches"]["worst"]["diverged"] == {"before": [], "after": ["patches_0"]}
    assert worse_on_families(reports) == {
        "knots": ["worst peak_torque"],
        "patches": ["mean tracking_error", "diverged"],
    }
    assert not any(report["trained_on"] for report in reports.values())
    assert worse_on_families(family_reports(sets, before, before)) == {}


def test_a_mixture_is_read_and_checked_up_front():
    assert mixture(None) == mixture("") == {}
    assert mixture("knots=0.25,patches=0.5") == {"knots": 0.25, "patches": 0.5}
    for spec in ("waves=0.5", "knots", "knots=0", "knots=1", "knots=0.2,knots=0.3", "knots=x"):
        with pytest.raises(ValueError, match="FAMILY=FRACTION"):
            mixture(spec)
    with pytest.raises(ValueError, match="sum to < 1"):
        mixture("knots=0.5,patches=0.5")
    config = TuneConfig.of(train_families="knots=0.25")
    check_mixture(config)
    for bad in (config.replace(robust="adversarial"), config.replace(scenario="x.json")):
        with pytest.raises(ValueError, match="not with --scenario or --robust"):
            check_mixture(bad)
    with pytest.raises(ValueError, match="no scenario of --pool-size 1"):
        check_mixture(config.replace(pool_size=1))


def test_a_mixed_pool_holds_each_familys_share_and_the_default_pool_is_the_ranges():
    key, ranges = jax.random.PRNGKey(0), SampleRanges()
    config = TuneConfig.of(pool_size=8)
    assert_trees_equal(training_pool(config, key, ranges), sample_scenarios(key, 8, ranges))
    pool = training_pool(config.replace(train_families="knots=0.25,patches=0.25"), key, ranges)
    knots, bias = np.asarray(pool.slip.knots), np.asarray(pool.slip.bias)
    amp = np.asarray(pool.slip.amp)
    assert knots.shape == (8, 13, 3)
    assert np.all(knots[:4] == 0) and np.all(amp[:4, :2] > 0)  # 4 from the ranges
    assert 0 < np.abs(knots[4:6]).max() <= UNSEEN["knots"] and np.all(amp[4:6] == 0)
    assert np.all(knots[6:] == 0) and 0 < np.abs(bias[6:]).max() <= UNSEEN["patches"]
    sets = family_sets(config.replace(train_families="patches=0.25"))
    assert sets.trained == {"patches"}
