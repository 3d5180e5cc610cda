"""The held-out report on slip families the run does not train on (tuning.families)."""

import numpy as np
from helpers import assert_trees_equal

from tuning.config import TuneConfig
from tuning.evaluation import METRICS
from tuning.families import UNSEEN, family_reports, family_sets, worse_on_families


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
    # patches: the tracking mean rises and one more scenario diverges
    after = _metrics(
        {"peak_torque": [0.5, 3.3, 1.0, 3.0], "tracking_error": [1.0, 2.0, 1.5, 2.0]},
        [False, False, True, False],
    )
    reports = family_reports(sets, before, after)
    assert list(reports) == list(UNSEEN)
    assert list(reports["knots"]["per_scenario"]) == ["knots_0", "knots_1"]
    assert worse_on_families(reports) == {
        "knots": ["worst peak_torque"],
        "patches": ["mean tracking_error", "diverged"],
    }
    assert worse_on_families(family_reports(sets, before, before)) == {}
