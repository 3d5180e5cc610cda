"""The experiment scripts run at small sizes and report comparable rows."""

import pytest

from experiments import paper_scenario


def test_paper_scenario_rows_state_their_window():
    report = paper_scenario.main(["--t-final", "3.0", "--repeats", "1", "--no-compile-cache"])
    robust, fl = report["robust"], report["fl"]
    assert not robust["diverged"] and robust["t_end_s"] == pytest.approx(3.0)
    assert fl["diverged"] and fl["t_end_s"] == fl["t_diverged_s"] < 3.0
    assert "max_error_after_1.5s_m" in robust  # the default settle: half a short horizon
    assert fl["loss_whole_horizon"] > robust["loss_whole_horizon"]


def test_settle_outside_the_horizon_is_a_usage_error():
    with pytest.raises(SystemExit) as exit_info:
        paper_scenario.main(["--t-final", "3.0", "--settle", "5", "--no-compile-cache"])
    assert exit_info.value.code == 2
