"""topomod.study.tolerance.intervals: Wilson and Clopper-Pearson intervals and the one-sided Wilson upper bound,
against scipy.stats.binomtest(k, n).proportion_ci (an implementation that shares no code with ours), their
defining equations and exact binomial coverage."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.optimize import brentq

from topomod.study.tolerance.intervals import clopper_pearson_interval, wilson_interval, wilson_upper


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
@pytest.mark.parametrize("k, n", [(0, 1), (1, 1), (0, 10), (10, 10), (3, 7), (17, 50), (1, 100_000), (4999, 10_000)])
def test_intervals_equal_scipy_binomtest(k, n, confidence):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    np.testing.assert_allclose(wilson_interval(k, n, confidence), (ci.low, ci.high), rtol=1e-12, atol=1e-15)
    # scipy's 'exact' ends are roots found by brentq to its absolute xtol of 2e-12; ours are Beta quantiles
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    np.testing.assert_allclose(clopper_pearson_interval(k, n, confidence), (ci.low, ci.high), rtol=1e-10, atol=2e-12)


@pytest.mark.parametrize("k, n", [(0, 10), (3, 7), (10, 10), (37, 512)])
def test_one_sided_upper_bound_is_the_two_sided_90_percent_upper_end(k, n):
    """The one-sided 95 % bound is the upper end of the two-sided 90 % interval (same z); also for a fractional p."""
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.90, method="wilson")
    assert wilson_upper(k / n, n) == pytest.approx(ci.high, rel=1e-12)



def test_upper_bound_of_a_smoothed_proportion_solves_the_wilson_equation():
    """For a fractional p (the allocation's smoothed indicator) the bound u > p solves (p - u)^2 = z^2 u (1 - u) / n."""
    p, n, z = np.array([0.0, 0.0125, 0.3333, 0.97]), 512, stats.norm.ppf(0.95)
    u = wilson_upper(p, n)
    assert u.shape == (4,) and np.all(u > p) and np.all(u <= 1.0)
    np.testing.assert_allclose((p - u) ** 2, z * z * u * (1 - u) / n, rtol=1e-10, atol=1e-16)


# --------------------------------------------------------------------------------------------
# Binomial intervals
# --------------------------------------------------------------------------------------------
def test_known_values_at_k_0_of_100():
    """Oracle: Clopper-Pearson upper 1 - 0.025^(1/100) = 0.03622; Wilson upper z^2/(n + z^2) =
    0.03699; both lower 0 exactly.  Tolerance 1e-12 on the closed forms, 5e-5 on the 4 digits."""
    z = stats.norm.ppf(0.975)
    low, high = clopper_pearson_interval(0, 100)
    assert low == 0.0 and high == pytest.approx(1 - 0.025 ** (1 / 100), abs=1e-12)
    assert high == pytest.approx(0.0362, abs=5e-5)
    low, high = wilson_interval(0, 100)
    assert low == 0.0 and high == pytest.approx(z**2 / (100 + z**2), abs=1e-12)
    assert high == pytest.approx(0.0370, abs=5e-5)
    assert clopper_pearson_interval(100, 100)[1] == 1.0 and wilson_interval(100, 100)[1] == 1.0


@pytest.mark.parametrize("k, n", [(1, 10), (5, 20), (17, 50), (49, 50), (3, 1000)])
def test_interval_endpoints_solve_their_defining_equations(k, n):
    """Oracles: Clopper-Pearson ends solve P(X >= k | p_low) = alpha/2 and P(X <= k | p_high) =
    alpha/2 (brentq on scipy.stats.binom, xtol 1e-14); Wilson ends solve (k/n - p)^2 = z^2 p(1-p)/n.
    Tolerance 1e-9."""
    alpha, z = 0.05, stats.norm.ppf(0.975)
    low, high = clopper_pearson_interval(k, n)
    assert low == pytest.approx(brentq(lambda p: stats.binom.sf(k - 1, n, p) - alpha / 2, 0, 1,
                                       xtol=1e-14), abs=1e-9)
    assert high == pytest.approx(brentq(lambda p: stats.binom.cdf(k, n, p) - alpha / 2, 0, 1,
                                        xtol=1e-14), abs=1e-9)
    for p in wilson_interval(k, n):
        assert (k / n - p) ** 2 == pytest.approx(z**2 * p * (1 - p) / n, abs=1e-9)


def coverage(interval, n, p):
    """Exact coverage P(low(X) <= p <= high(X)), X ~ Binomial(n, p), for each p of a grid (P,)."""
    low, high = interval(np.arange(n + 1), n)
    inside = (low[None, :] <= p[:, None]) & (p[:, None] <= high[None, :])
    return (stats.binom.pmf(np.arange(n + 1)[None, :], n, p[:, None]) * inside).sum(axis=1)


def test_coverage_at_n_50_by_exact_binomial_sums():
    """Oracle: exact binomial sums over 999 values of p in (0, 1).  Clopper-Pearson is exact in
    the conservative sense: coverage >= 0.95 at every p (1e-12 for rounding); Wilson's coverage
    oscillates about the nominal level, its average lies in 0.93..0.97 (Brown, Cai & DasGupta 2001)."""
    p = np.linspace(0.001, 0.999, 999)
    cp = coverage(clopper_pearson_interval, 50, p)
    assert cp.min() >= 0.95 - 1e-12
    assert 0.93 <= coverage(wilson_interval, 50, p).mean() <= 0.97


def test_intervals_are_vectorized_and_n_0_is_the_whole_range():
    """Oracle: element-wise scalar calls (exact); n = 0 -> (0, 1) by the documented convention."""
    k, n = np.array([[0], [3], [7]]), np.array([7, 10, 20])
    for interval in (wilson_interval, clopper_pearson_interval):
        low, high = interval(k, n)
        assert low.shape == high.shape == (3, 3)
        assert low[1, 2] == interval(3, 20)[0] and high[2, 0] == interval(7, 7)[1] == 1.0
        assert interval(0, 0) == (0.0, 1.0)
        with pytest.raises(ValueError, match="0 <= k <= n"):
            interval(5, 4)
        with pytest.raises(ValueError, match="whole numbers"):
            interval(1.5, 4)
        with pytest.raises(ValueError, match="confidence"):
            interval(1, 4, confidence=0.0)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 2000), frac=st.floats(0, 1), conf=st.floats(0.5, 0.99))
def test_interval_invariants(n, frac, conf):
    """Invariants: 0 <= low <= k/n <= high <= 1; a higher confidence gives a wider interval."""
    k = round(frac * n)
    for interval in (wilson_interval, clopper_pearson_interval):
        low, high = interval(k, n, conf)
        wide_low, wide_high = interval(k, n, min(0.999, conf + 0.005))
        phat = k / n if n else 0.5
        assert 0.0 <= wide_low <= low <= phat + 1e-12 and phat - 1e-12 <= high <= wide_high <= 1.0
