"""The statistical certificate's library: sample size, the Clopper–Pearson bound, the
widened ranges, the spec's violations and the chunked batch."""

import math

import jax
import numpy as np
import pytest
from scipy import stats

import wmrjax as w
from wmrjax.model.scenario import RANGE_FLOORS
from wmrjax.search import certificate
from wmrjax.search.certificate import Spec, sample_size, violation_bound, violations, widen

SETTINGS = w.Settings(dt=5e-3, t_final=2.0, cost=w.CostConfig(settle=1.0))


@pytest.fixture(scope="module")
def scenarios():
    return w.sample_scenarios(jax.random.PRNGKey(3), 4)


@pytest.fixture(scope="module")
def costs(scenarios):
    """Costs of 4 short rollouts in batches of 2 (chunk 3: two equal batches)."""
    costs, compile_s, run_s = certificate.batch_costs(
        w.Robust(), w.Gains.paper(), scenarios, SETTINGS, chunk=3
    )
    assert compile_s > 0 and run_s > 0
    return costs


def test_sample_size_of_the_issue():
    assert sample_size(0.01, 1e-6) == 1382
    with pytest.raises(ValueError, match="epsilon"):
        sample_size(0.0, 1e-6)


def test_bound_with_no_violation_is_exact_and_certifies_at_the_sample_size():
    for epsilon, beta in ((0.01, 1e-6), (0.05, 0.01)):
        n = sample_size(epsilon, beta)
        bound = violation_bound(0, n, beta)
        assert bound == pytest.approx(1 - beta ** (1 / n), rel=1e-9)
        assert bound <= math.log(1 / beta) / n <= epsilon
        assert violation_bound(0, n // 2, beta) > epsilon


CASES = [(1, 10, 0.05), (3, 100, 1e-3), (10, 100, 1e-6), (50, 1382, 1e-6), (7, 8, 0.1)]


@pytest.mark.parametrize(("k", "n", "beta"), CASES)
def test_bound_with_violations_is_the_clopper_pearson_quantile(k, n, beta):
    bound = violation_bound(k, n, beta)
    assert bound == stats.beta.ppf(1 - beta, k + 1, n - k)
    # its definition: the p at which k or fewer violations in n draws have probability β
    assert stats.binom.cdf(k, n, bound) == pytest.approx(beta, rel=1e-8)
    assert k / n < bound < 1


def test_bound_with_one_success_has_its_closed_form():
    # k = n - 1: P(X ≤ n - 1) = 1 - p^n = β, so p = (1 - β)^(1/n)
    for n, beta in ((2, 0.05), (10, 1e-3), (100, 1e-6)):
        assert violation_bound(n - 1, n, beta) == pytest.approx((1 - beta) ** (1 / n), rel=1e-12)


def test_bound_grows_with_violations_and_confidence_and_falls_with_draws():
    by_k = [violation_bound(k, 100, 1e-3) for k in range(101)]
    assert np.all(np.diff(by_k) > 0) and by_k[-1] == 1.0
    by_n = [violation_bound(5, n, 1e-3) for n in (10, 20, 50, 100, 1000)]
    assert np.all(np.diff(by_n) < 0)
    by_beta = [violation_bound(5, 100, beta) for beta in (0.1, 1e-2, 1e-3, 1e-6)]
    assert np.all(np.diff(by_beta) > 0)
    for k, n in ((-1, 10), (11, 10), (0, 0)):
        with pytest.raises(ValueError, match="k <= n"):
            violation_bound(k, n, 0.1)


def test_widen_keeps_the_training_ranges_inside_and_respects_the_floors():
    ranges = w.SampleRanges()
    assert widen(ranges, 1.0) == ranges
    wide = widen(ranges, 3.0)
    for name, (low, high), (wide_low, wide_high) in zip(ranges._fields, ranges, wide, strict=True):
        assert wide_low <= low and high <= wide_high
        assert wide_high - high == pytest.approx(high - low)
        assert wide_low >= RANGE_FLOORS.get(name, -math.inf)
    assert wide.slip_ramp[0] == 0.0
    wide.check()
    with pytest.raises(ValueError, match="widen"):
        widen(ranges, 0.5)


def test_chunks_match_one_batch(scenarios, costs):
    whole = w.rollout_batch(w.Robust(), w.Gains.paper(), scenarios, SETTINGS).costs
    # the same rollouts compiled for other batch sizes: the signals' rotations round
    # differently in vector and remainder loops (8.7e-12 measured); a mixed-up chunk is O(1)
    for name in ("max_error_settled", "peak_torque", "diverged"):
        np.testing.assert_allclose(getattr(costs, name), getattr(whole, name), rtol=1e-10)


def test_violations_count_each_kind(costs):
    assert not any(v.any() for v in violations(costs, Spec(10.0, 1e4, 1.0)).values())
    tight = violations(costs, Spec(10.0, 1e-3, 1.0))
    assert tight["peak_torque"].all() and not tight["max_error"].any()
    nan = np.asarray(costs.max_error_settled).copy()
    nan[0] = np.nan  # diverged before settling: no max ‖e‖, a divergence
    diverged = costs._replace(max_error_settled=nan, diverged=np.array([True, False, False, False]))
    kinds = violations(diverged, Spec(1e-9, 1e4, 1.0))
    assert kinds["diverged"].tolist() == [True, False, False, False]
    assert kinds["max_error"].tolist() == [False, True, True, True]


def test_the_worst_skips_nan_and_counts_inf():
    assert certificate._worst(np.array([0.2, np.nan, 0.5, 0.5])) == {"value": 0.5, "index": 2}
    assert certificate._worst(np.array([np.nan, np.inf, 3.0])) == {"value": np.inf, "index": 1}
    assert certificate._worst(np.full(3, np.nan)) == {"value": None, "index": None}


def test_batch_costs_pad_the_last_batch_and_compile_once(scenarios, costs, monkeypatch):
    rollout_batch, traced = certificate.rollout_batch, []

    def counted(controller, params, batch, settings):  # runs once per compilation
        traced.append(jax.tree.leaves(batch)[0].shape[0])
        return rollout_batch(controller, params, batch, settings)

    monkeypatch.setattr(certificate, "rollout_batch", counted)
    three = jax.tree.map(lambda x: x[:3], scenarios)
    done = []

    class Display:  # a progress display: opened with the count, updated per batch
        def __init__(self, total):
            done.append(total)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def update(self, count):
            done.append(count)

    padded, _, _ = certificate.batch_costs(
        w.Robust(), w.Gains.paper(), three, SETTINGS, chunk=2, progress=Display
    )
    assert traced == [2]  # batches of 2: scenarios 0, 1 and 2 with a copy of 2
    assert done == [3, 2, 1]  # the count, then each batch's scenarios without the padding
    for name in ("max_error_settled", "peak_torque", "diverged"):  # the same program as costs'
        np.testing.assert_allclose(getattr(padded, name), getattr(costs, name)[:3], rtol=1e-12)


def test_certify_scores_with_the_spec_settle_and_checks_it(scenarios, costs):
    spec = Spec(max_error=10.0, peak_torque=1e4, settle=1.0)
    unscored = SETTINGS.replace(cost=w.CostConfig())  # settle 10 s: past the horizon
    report = w.certify(
        w.Robust(), w.Gains.paper(), scenarios, spec, unscored, epsilon=0.5, beta=0.5
    )
    assert report["worst"]["max_error_m"]["value"] == pytest.approx(
        float(np.max(costs.max_error_settled)), rel=1e-10
    )
    assert report["n"] == 4 and report["violations"]["any"] == 0 and report["holds"]
    with pytest.raises(ValueError, match="spec.settle"):
        w.certify(w.Robust(), w.Gains.paper(), scenarios, spec._replace(settle=2.0), SETTINGS)
