"""The held-out report's worst cases: per metric, the worst scenario before and after."""

import json
import math

import numpy as np

from tuning.evaluation import METRICS, compare
from tuning.report import format_worst

NAMES = ["a", "b", "c"]


def _metrics(values, diverged=(False, False, False)) -> dict:
    """Every metric the same per-scenario values, as `user_metrics` gives them."""
    row = {m: np.array(values, dtype=float) for m in METRICS}
    row["diverged"] = np.array(diverged)
    return row


def test_worst_names_the_largest_before_and_after_and_its_change():
    before, after = _metrics([1.0, 4.0, 2.0]), _metrics([3.0, 2.0, 1.5])
    worst = compare(NAMES, before, after)["worst"]
    for m in METRICS:
        w = worst[m]
        assert (w["before_scenario"], w["before"]) == ("b", 4.0)
        assert (w["after_scenario"], w["after"]) == ("a", 3.0)
        assert w["change"] == 3.0 / 4.0 - 1
        assert w["after_on_before_scenario"] == 2.0  # b, where the initial gains were worst
    assert worst["diverged"] == {"before": [], "after": []}


def test_worst_skips_nan_and_is_nan_with_no_name_when_all_are():
    before, after = _metrics([1.0, 4.0, 2.0]), _metrics([1.0, 2.0, 1.5])
    after["peak_torque"] = np.array([1.0, np.nan, 3.0])  # b undefined after
    before["max_error_settled"] = np.full(3, np.nan)  # undefined everywhere before
    after["max_error_settled"] = np.full(3, np.nan)
    worst = compare(NAMES, before, after)["worst"]
    peak = worst["peak_torque"]
    assert (peak["after_scenario"], peak["after"]) == ("c", 3.0)
    assert peak["change"] == 3.0 / 4.0 - 1
    assert math.isnan(peak["after_on_before_scenario"])  # b, NaN after
    settled = worst["max_error_settled"]
    assert settled["before_scenario"] is None and settled["after_scenario"] is None
    for key in ("before", "after", "change", "after_on_before_scenario"):
        assert math.isnan(settled[key])


def test_worst_lists_the_diverged_scenarios_by_name():
    before = _metrics([1.0, 4.0, 2.0], diverged=(False, True, False))
    after = _metrics([0.1, 2.0, 1.5], diverged=(True, False, True))  # a diverged, "looks good"
    report = compare(NAMES, before, after)
    assert report["worst"]["diverged"] == {"before": ["b"], "after": ["a", "c"]}
    assert report["diverged"] == {"before": 1, "after": 2}


def test_worst_is_json_able():
    before, after = _metrics([1.0, 4.0, 2.0]), _metrics([1.0, 2.0, 1.5])
    before["tracking_error"] = np.full(3, np.nan)
    worst = compare(NAMES, before, after)["worst"]
    assert json.loads(json.dumps(worst))["diverged"] == {"before": [], "after": []}
    for m in METRICS:
        for key, value in worst[m].items():
            assert value is None or type(value) in (float, str), (m, key, value)


def test_format_worst_gives_a_line_per_metric_and_the_diverged():
    before = _metrics([1.0, 4.0, 2.0], diverged=(False, True, False))
    after = _metrics([3.0, 2.0, 1.5])
    after["rms_torque"] = np.full(3, np.nan)
    lines = format_worst(compare(NAMES, before, after)).splitlines()
    assert len(lines) == 1 + len(METRICS) + 1  # header, the metrics, the diverged
    for m, line in zip(METRICS, lines[1:-1], strict=True):
        assert line.split()[0] == m and "worst before" in line
    assert "4 (b) -> after 3 (a)  -25.0 %  [b: 2]" in lines[1]
    assert lines[-1].split() == ["diverged", "before:", "b", "->", "after:", "none"]
