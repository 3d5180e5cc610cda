"""The statistical certificate: its sample size and bound, the spec's violations, the CLI."""

import json
import math

import jax
import numpy as np
import pytest

import wmrjax as w
from experiments import certify
from wmrjax.model.scenario import RANGE_FLOORS

SETTINGS = {"dt": 5e-3, "t_final": 2.0, "cost": w.CostConfig(settle=1.0)}


@pytest.fixture(scope="module")
def scenarios():
    return w.sample_scenarios(jax.random.PRNGKey(3), 4)


@pytest.fixture(scope="module")
def costs(scenarios):
    """Costs of 4 short rollouts in batches of 2 (chunk 3: two equal batches)."""
    costs, compile_s, run_s = certify.batch_costs(
        w.Robust(), w.Gains.paper(), scenarios, chunk=3, **SETTINGS
    )
    assert compile_s > 0 and run_s > 0
    return costs


def test_sample_size_of_the_issue():
    assert certify.sample_size(0.01, 1e-6) == 1382
    with pytest.raises(ValueError, match="epsilon"):
        certify.sample_size(0.0, 1e-6)


def test_bound_with_no_violation_is_exact_and_certifies_at_the_sample_size():
    for epsilon, beta in ((0.01, 1e-6), (0.05, 0.01)):
        n = certify.sample_size(epsilon, beta)
        bound = certify.violation_bound(0, n, beta)
        assert bound == pytest.approx(1 - beta ** (1 / n), rel=1e-9)
        assert bound <= math.log(1 / beta) / n <= epsilon
        assert certify.violation_bound(0, n // 2, beta) > epsilon
    bounds = [certify.violation_bound(k, 100, 1e-3) for k in (0, 1, 10, 99, 100)]
    assert np.all(np.diff(bounds) > 0) and bounds[-1] == 1.0


def test_widen_keeps_the_training_ranges_inside_and_respects_the_floors():
    ranges = w.SampleRanges()
    assert certify.widen(ranges, 1.0) == ranges
    wide = certify.widen(ranges, 3.0)
    for name, (low, high), (wide_low, wide_high) in zip(ranges._fields, ranges, wide, strict=True):
        assert wide_low <= low and high <= wide_high
        assert wide_high - high == pytest.approx(high - low)
        assert wide_low >= RANGE_FLOORS.get(name, -math.inf)
    assert wide.slip_ramp[0] == 0.0
    wide.check()
    with pytest.raises(ValueError, match="widen"):
        certify.widen(ranges, 0.5)


def test_chunks_match_one_batch(scenarios, costs):
    whole = w.rollout_batch(w.Robust(), w.Gains.paper(), scenarios, **SETTINGS)
    # the same rollouts compiled for other batch sizes: the signals' rotations round
    # differently in vector and remainder loops (8.7e-12 measured); a mixed-up chunk is O(1)
    for name in ("max_error_settled", "peak_torque", "diverged"):
        np.testing.assert_allclose(getattr(costs, name), getattr(whole, name), rtol=1e-10)


def test_violations_count_each_kind(costs):
    assert not any(
        v.any() for v in certify.violations(costs, certify.Spec(10.0, 1e4, 1.0)).values()
    )
    tight = certify.violations(costs, certify.Spec(10.0, 1e-3, 1.0))
    assert tight["peak_torque"].all() and not tight["max_error"].any()
    nan = np.asarray(costs.max_error_settled).copy()
    nan[0] = np.nan  # diverged before settling: no max ‖e‖, a divergence
    diverged = costs._replace(max_error_settled=nan, diverged=np.array([True, False, False, False]))
    kinds = certify.violations(diverged, certify.Spec(1e-9, 1e4, 1.0))
    assert kinds["diverged"].tolist() == [True, False, False, False]
    assert kinds["max_error"].tolist() == [False, True, True, True]


def test_cli_quick_writes_a_certificate(tmp_path):
    report = certify.main(
        ["--quick", "--peak-torque", "1e-3", "--out", str(tmp_path), "--no-compile-cache"]
    )
    with open(tmp_path / "certificate.json") as f:
        saved = json.load(f)
    for key in ("distribution", "spec", "n", "violations", "violating", "worst"):
        assert key in saved
    assert saved["p_violation_bound"] == 1.0 and not saved["holds"]
    assert saved["n"] == 8 and saved["violations"]["peak_torque"] == 8
    assert [v["index"] for v in saved["violating"]] == list(range(8))
    assert saved["distribution"]["ranges"]["long_amp"] == list(w.SampleRanges().long_amp)
    assert {"compile", "run", "total"} <= set(saved["wall_time_s"])
    assert saved["backend"] == report["backend"] and saved["device_count"] >= 1


@pytest.mark.parametrize(
    "flags",
    [
        ["--epsilon", "0"],
        ["--beta", "1"],
        ["--n", "0"],
        ["--max-error", "-1"],
        ["--peak-torque", "nan"],
        ["--widen", "0.5"],
        ["--settle", "20"],
        ["--controller", "nonesuch"],
    ],
)
def test_bad_flags_are_usage_errors(flags, tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        certify.main([*flags, "--out", str(tmp_path), "--no-compile-cache"])
    assert exit_info.value.code == 2


def test_the_worst_skips_nan_and_counts_inf():
    assert certify._worst(np.array([0.2, np.nan, 0.5, 0.5])) == {"value": 0.5, "index": 2}
    assert certify._worst(np.array([np.nan, np.inf, 3.0])) == {"value": np.inf, "index": 1}
    assert certify._worst(np.full(3, np.nan)) == {"value": None, "index": None}


def test_batch_costs_pad_the_last_batch_and_compile_once(scenarios, costs, monkeypatch):
    rollout_batch, traced = w.rollout_batch, []

    def counted(controller, params, batch, **options):  # runs once per compilation
        traced.append(jax.tree.leaves(batch)[0].shape[0])
        return rollout_batch(controller, params, batch, **options)

    monkeypatch.setattr(w, "rollout_batch", counted)
    three = jax.tree.map(lambda x: x[:3], scenarios)
    padded, _, _ = certify.batch_costs(w.Robust(), w.Gains.paper(), three, chunk=2, **SETTINGS)
    assert traced == [2]  # batches of 2: scenarios 0, 1 and 2 with a copy of 2
    for name in ("max_error_settled", "peak_torque", "diverged"):  # the same program as costs'
        np.testing.assert_allclose(getattr(padded, name), getattr(costs, name)[:3], rtol=1e-12)
