"""Tests of study/statistics.py: the streaming reduction of Monte Carlo chunks.

Oracles: numpy's mean / std / percentile / histogram on the concatenated data (exact mode,
1e-12 relative: the Chan merge and numpy's pairwise sum differ by rounding only; percentiles
bit for bit, as they are numpy's own on the same array); within one bin width of numpy's
percentiles in histogram mode (the documented bound); scipy.stats.binomtest's Wilson and
exact (Clopper-Pearson) intervals for the violation estimates (1e-12: the same closed form,
and for Clopper-Pearson the very function passed in); cumulative sums of the flags at the chunk
ends for the history and the stop rule.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from topomod.model.errors import ModelInputError
from topomod.study.tolerance.reduction import OutputAccumulator, Reduction, ViolationCounter, stop_rule

QS = (1, 5, 50, 95, 99)
KEYS = ("p01", "p05", "p50", "p95", "p99")


def chunks_of(x, sizes):
    """Split x into consecutive chunks of the given sizes (the last takes the rest)."""
    cuts = np.cumsum(sizes)
    return np.split(x, cuts[cuts < x.size])


def feed(acc, chunks):
    for c in chunks:
        acc.add(c)
    return acc


def same(a: dict, b: dict) -> bool:
    """Dicts equal bit for bit (NaN equal to NaN)."""
    return a.keys() == b.keys() and all(
        (isinstance(a[k], float) and isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        or a[k] == b[k] for k in a)


def scipy_ci(k, n, confidence=0.95, method="wilson"):
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method=method)
    return ci.low, ci.high


@pytest.fixture
def data():
    rng = np.random.default_rng(20240611)
    x = rng.normal(5.0, 2.0, 20_000)
    x[rng.random(x.size) < 0.03] = np.nan
    return x


# ---------------------------------------------------------------------------- exact mode

def test_exact_mode_equals_numpy_on_concatenated_data(data):
    acc = feed(OutputAccumulator(), chunks_of(data, [4096, 1, 0, 777, 3000, 4096]))
    s, f = acc.summary(QS), data[np.isfinite(data)]
    assert s["n"] == f.size and s["n_nan"] == data.size - f.size
    assert s["mean"] == pytest.approx(np.mean(f), rel=1e-12)
    assert s["sd"] == pytest.approx(np.std(f, ddof=1), rel=1e-12)
    assert (s["min"], s["max"]) == (f.min(), f.max())
    assert [s[k] for k in KEYS] == list(np.percentile(f, QS, method="linear"))
    assert s["exact_percentiles"] and s["resolution"] is None and not s["percentile_outside_histogram"]
    counts, edges = acc.histogram(60)
    ref_counts, ref_edges = np.histogram(f, 60, range=(f.min(), f.max()))
    assert np.array_equal(counts, ref_counts) and np.array_equal(edges, ref_edges)


def test_chan_merge_mean_matches_np_mean():
    rng = np.random.default_rng(1)
    parts = [rng.normal(1e3, 1e-2, n) for n in (1, 2, 5000, 3, 4096)]
    acc = feed(OutputAccumulator(), parts)
    whole = np.concatenate(parts)
    assert acc.mean == pytest.approx(np.mean(whole), rel=1e-12)
    assert acc.summary()["sd"] == pytest.approx(np.std(whole, ddof=1), rel=1e-12)


@pytest.mark.parametrize("keep_limit", [2_000_000, 500])
def test_same_chunks_same_order_give_identical_floats(data, keep_limit):
    parts = chunks_of(data, [1000] * 20)
    a = feed(OutputAccumulator(keep_limit=keep_limit), parts)
    b = feed(OutputAccumulator(keep_limit=keep_limit), [p.copy() for p in parts])
    assert same(a.summary(), b.summary())
    assert all(np.array_equal(u, v) for u, v in zip(a.histogram(), b.histogram()))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=st.integers(2, 3000),
       cuts=st.lists(st.integers(0, 3000), max_size=12))
def test_any_chunk_split_gives_the_numpy_result(seed, size, cuts):
    x = np.random.default_rng(seed).normal(10.0, 3.0, size)
    bounds = sorted(c for c in cuts if c <= size)
    acc = feed(OutputAccumulator(), np.split(x, bounds))
    s = acc.summary()
    assert s["mean"] == pytest.approx(np.mean(x), rel=1e-12)
    assert s["sd"] == pytest.approx(np.std(x, ddof=1), rel=1e-12)
    assert [s[k] for k in KEYS] == list(np.percentile(x, QS))
    assert (s["min"], s["max"]) == (x.min(), x.max())


# ---------------------------------------------------------------------------- histogram mode

@pytest.mark.parametrize("kind", ["normal", "lognormal", "ties", "two_points"])
def test_histogram_percentiles_within_one_bin_width(kind):
    rng = np.random.default_rng(7)
    x = {"normal": rng.normal(0.0, 1.0, 50_000), "lognormal": rng.lognormal(0.0, 1.0, 50_000),
         "ties": rng.integers(0, 5, 50_000).astype(float),
         "two_points": np.repeat([0.0, 1.0], 25_000)[rng.permutation(50_000)]}[kind]
    # the first chunk sets the histogram range: make it contain the extremes so nothing overflows
    x[[0, 1]] = x.min(), x.max()
    acc = feed(OutputAccumulator(keep_limit=1000, bins=2000), chunks_of(x, [1000] + [4096] * 20))
    s = acc.summary(QS)
    assert not s["exact_percentiles"] and acc.n_kept == 0
    assert s["resolution"] == pytest.approx(1.5 * (x.max() - x.min()) / 2000, rel=1e-12)
    ref = np.percentile(x, QS)
    for k, r in zip(KEYS, ref):
        assert abs(s[k] - r) <= s["resolution"], (k, s[k], r)
    assert s["mean"] == pytest.approx(np.mean(x), rel=1e-12)     # moments stay exact
    assert s["sd"] == pytest.approx(np.std(x, ddof=1), rel=1e-12)
    assert not s["percentile_outside_histogram"] and s["underflow"] == s["overflow"] == 0


def test_histogram_mode_flags_percentiles_in_the_overflow():
    rng = np.random.default_rng(3)
    early, late = rng.random(2000), rng.normal(1000.0, 1.0, 200)  # late: ~9 % far out
    acc = feed(OutputAccumulator(keep_limit=100), [early[:1000], early[1000:], late])
    s = acc.summary(QS)
    assert s["overflow"] == 200 and s["underflow"] == 0
    assert math.isnan(s["p95"]) and math.isnan(s["p99"]) and s["percentile_outside_histogram"]
    f = np.concatenate([early, late])
    assert abs(s["p50"] - np.percentile(f, 50)) <= s["resolution"]
    assert s["max"] == late.max() and s["mean"] == pytest.approx(f.mean(), rel=1e-12)


def test_constant_values_in_histogram_mode():
    acc = feed(OutputAccumulator(keep_limit=10), [np.full(8, 2.5), np.full(8, 2.5)])
    s = acc.summary(QS)
    assert not s["exact_percentiles"] and s["resolution"] == pytest.approx(2 * 0.625 / 20_000)
    assert [s[k] for k in KEYS] == [2.5] * 5 and s["sd"] == 0.0
    zero = feed(OutputAccumulator(keep_limit=0, bins=10), [np.zeros(3)])
    assert zero.summary()["p50"] == 0.0 and zero.resolution == pytest.approx(0.05)


def test_histogram_for_plotting_rebinned_from_the_fixed_histogram():
    x = np.random.default_rng(5).normal(0.0, 1.0, 40_000)
    acc = feed(OutputAccumulator(keep_limit=4096), chunks_of(x, [4096] * 10))
    counts, edges = acc.histogram(60)
    ref, ref_edges = np.histogram(x, 60, range=(x.min(), x.max()))
    assert counts.shape == (60,) and counts.sum() == x.size
    np.testing.assert_allclose(edges, ref_edges, rtol=0, atol=1e-12)
    assert np.abs(counts - ref).sum() <= 0.01 * x.size           # moved by half a fine bin at most


# ---------------------------------------------------------------------------- NaN policy, inputs

def test_nan_counting_and_empty_accumulator():
    acc = OutputAccumulator()
    s = acc.summary()
    assert s["n"] == 0 and all(math.isnan(s[k]) for k in ("mean", "sd", "min", "max", *KEYS))
    acc.add(np.array([np.nan, np.nan]))
    acc.add(np.array([1.0, np.inf, -np.inf, np.nan]))
    s = acc.summary()
    assert (s["n"], s["n_nan"], s["mean"], s["p50"]) == (1, 5, 1.0, 1.0) and math.isnan(s["sd"])


@pytest.mark.parametrize("kwargs", [dict(keep_limit=-1), dict(bins=0), dict(bins=2.5)])
def test_bad_settings_raise(kwargs):
    with pytest.raises(ModelInputError, match=next(iter(kwargs))):
        OutputAccumulator(**kwargs)


def test_bad_values_and_percentiles_raise():
    acc = OutputAccumulator()
    with pytest.raises(ModelInputError, match="1-D"):
        acc.add(np.zeros((2, 2)))
    with pytest.raises(ModelInputError, match=r"\[0, 100\]"):
        acc.summary(percentiles=(50, 101))


# ---------------------------------------------------------------------------- violations

def flags_data(n=30_000, seed=11):
    rng = np.random.default_rng(seed)
    return {"backlash": rng.random(n) < 0.02, "stress": rng.random(n) < 0.01}


def feed_flags(counter, flags, size=4096):
    n = next(iter(flags.values())).size
    for start in range(0, n, size):
        counter.add({k: v[start:start + size] for k, v in flags.items()})
    return counter


def test_violation_probability_interval_and_history():
    flags = flags_data()
    c = feed_flags(ViolationCounter(), flags)
    anyv = flags["backlash"] | flags["stress"]
    assert c.samples == anyv.size
    for name, f in [*flags.items(), ("any", anyv)]:
        assert c.counts[name] == f.sum() and c.probability(name) == f.mean()
        np.testing.assert_allclose(c.interval(name), scipy_ci(int(f.sum()), f.size), rtol=1e-12)
    h = c.estimate_history("any")
    ends = np.minimum(np.arange(4096, anyv.size + 4096, 4096), anyv.size)
    assert list(h["samples"]) == list(ends) and list(h["chunk"]) == list(range(ends.size))
    assert list(h["violations"]) == list(np.cumsum(anyv)[ends - 1])
    np.testing.assert_allclose(h["p"], np.cumsum(anyv)[ends - 1] / ends, rtol=1e-15)
    ref = np.array([scipy_ci(int(k), int(n)) for k, n in zip(h["violations"], ends)])
    np.testing.assert_allclose(h[["low", "high"]].to_numpy(), ref, rtol=1e-12)


@pytest.mark.parametrize("k,n", [(0, 10), (10, 10), (3, 7), (1, 100_000)])
def test_wilson_fallback_against_scipy(k, n):
    c = ViolationCounter(["r"])
    c.add({"r": np.arange(n) < k})
    np.testing.assert_allclose(c.interval("r", confidence=0.9), scipy_ci(k, n, 0.9), rtol=1e-12, atol=1e-15)


def test_counter_uses_the_one_wilson_interval():
    from topomod.study.tolerance.intervals import wilson_interval as wilson

    for k, n in [(0, 0), (0, 5), (5, 5), (3, 7), (17, 40_000)]:
        c = ViolationCounter(["r"])
        c.add({"r": np.arange(n) < k})
        np.testing.assert_allclose(c.interval("r", confidence=0.9), wilson(k, n, 0.9), rtol=1e-12, atol=1e-15)


def test_passed_in_interval_function_is_used():
    exact = lambda k, n, confidence: scipy_ci(k, n, confidence, method="exact")
    c = feed_flags(ViolationCounter(intervals={"clopper-pearson": exact}), flags_data())
    k = c.counts["any"]
    assert c.interval(method="clopper-pearson", confidence=0.99) == scipy_ci(k, c.samples, 0.99, "exact")
    h = c.estimate_history("stress", method="clopper-pearson")
    assert tuple(h.iloc[-1][["low", "high"]]) == scipy_ci(c.counts["stress"], c.samples, 0.95, "exact")


def test_violation_counter_input_errors():
    c = ViolationCounter()
    c.add({"a": np.array([True, False])})
    for bad, match in [({"b": np.array([True])}, "must be those"), ({"a": np.array([1, 0])}, "boolean"),
                       ({"a": np.zeros((1, 2), bool)}, "shape")]:
        with pytest.raises(ModelInputError, match=match):
            c.add(bad)
    with pytest.raises(ModelInputError, match="unknown requirement"):
        c.probability("zz")
    with pytest.raises(ModelInputError, match="not known"):
        c.interval("a", method="jeffreys")
    with pytest.raises(ModelInputError, match="'any'"):
        ViolationCounter(["any"])
    assert math.isnan(ViolationCounter().probability()) and ViolationCounter().interval() == (0.0, 1.0)


# ---------------------------------------------------------------------------- stop rule

def stop_chunks(flags, size, **rule):
    """Feed chunks, evaluating the rule after each; returns the decisions, in order."""
    c, n, out = ViolationCounter(), next(iter(flags.values())).size, []
    for start in range(0, n, size):
        c.add({k: v[start:start + size] for k, v in flags.items()})
        out.append(stop_rule(c, **rule))
    return out


def first_below(flags, size, h):
    """Oracle: first chunk index at which the Wilson width of the flags' estimate is < 2 h."""
    ends = np.minimum(np.arange(size, flags.size + size, size), flags.size)
    widths = np.array([np.subtract(*scipy_ci(int(k), int(n))[::-1])
                       for k, n in zip(np.cumsum(flags)[ends - 1], ends)])
    below = widths < 2 * h
    assert below[-1] and not below[0]
    return below, int(np.argmax(below))


def test_stop_rule_triggers_at_the_first_chunk_below_the_halfwidth():
    flags, size, h = flags_data(200_000), 4096, 0.0015
    below, first = first_below(flags["backlash"] | flags["stress"], size, h)
    assert stop_chunks(flags, size, halfwidth=h) == list(below)    # the decision after each chunk
    assert stop_chunks(flags, size, halfwidth=h).index(True) == first
    b, s = (first_below(flags[k], size, h)[0] for k in ("backlash", "stress"))
    both = stop_chunks(flags, size, halfwidth=h, names=("backlash", "stress"))
    assert both == list(b & s)


def test_stop_rule_depends_only_on_the_chunk_prefix():
    a, b = flags_data(60_000, seed=1), flags_data(60_000, seed=2)
    mixed = {k: np.concatenate([a[k][:32_768], b[k][32_768:]]) for k in a}
    rule = dict(halfwidth=0.003, max_samples=50_000)
    da, dm = stop_chunks(a, 4096, **rule), stop_chunks(mixed, 4096, **rule)
    assert da[:8] == dm[:8]
    assert da[-3:] == [True] * 3 and stop_chunks(a, 4096, max_samples=50_000).index(True) == 12


def test_stop_rule_needs_a_criterion():
    with pytest.raises(ModelInputError, match="halfwidth or max_samples"):
        stop_rule(ViolationCounter())
    assert stop_rule(ViolationCounter(), halfwidth=0.5) is False


# ---------------------------------------------------------------------------- reduction

def test_reduction_to_dict_is_json_safe():
    rng = np.random.default_rng(2)
    red = Reduction(keep_limit=1000)
    for _ in range(3):
        x = rng.normal(size=500)
        x[:10] = np.nan
        red.add_chunk({"outputs": {"backlash_arcmin": x, "never": np.full(500, np.nan)},
                       "violations": {"backlash_arcmin": ~(x <= 1.0)}})
    d = red.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text) == d and d["samples"] == 1500
    assert d["outputs"]["never"]["mean"] is None and d["outputs"]["never"]["n_nan"] == 1500
    assert d["outputs"]["backlash_arcmin"]["exact_percentiles"] is False
    assert d["violations"]["any"]["violations"] == red.violations.counts["backlash_arcmin"]
    with pytest.raises(ModelInputError, match="one shape"):
        red.add_chunk({"outputs": {"backlash_arcmin": np.zeros(3), "never": np.zeros(4)}})
    with pytest.raises(ModelInputError, match="must be those"):
        red.add_chunk({"outputs": {"other": np.zeros(3)}, "violations": {"backlash_arcmin": np.zeros(3, bool)}})


# ---------------------------------------------------------------------------- memory

def test_ten_million_values_hold_only_the_fixed_histogram():
    acc, parts = OutputAccumulator(keep_limit=100_000), []
    for i in range(100):
        chunk = np.random.default_rng([9, i]).gamma(3.0, 1.0, 100_000)
        acc.add(chunk)
        parts.append(chunk)
        assert acc.n_kept == (100_000 if i == 0 else 0)
    assert acc._counts.shape == (acc.bins,) == (20_000,) and not acc._kept
    s, x = acc.summary(QS), np.concatenate(parts)
    assert s["n"] == 10**7
    assert not s["percentile_outside_histogram"]
    for k, r in zip(KEYS, np.percentile(x, QS)):
        assert abs(s[k] - r) <= s["resolution"]
    assert s["mean"] == pytest.approx(x.mean(), rel=1e-12)
