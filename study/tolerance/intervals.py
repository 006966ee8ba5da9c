"""Intervals for a probability from k events in n trials (Wilson, Clopper-Pearson) and the one-sided Wilson upper
bound of a (possibly smoothed) proportion: the one home of these formulas in topomod.

Wilson (1927), without continuity correction; Clopper and Pearson (1934) from Beta quantiles.  Tested against
``scipy.stats.binomtest(k, n).proportion_ci`` (tests/study/tolerance/test_intervals.py).
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

__all__ = ["wilson_interval", "clopper_pearson_interval", "wilson_upper", "INTERVALS", "Z_ONE_SIDED_95"]

#: The 95 % one-sided standard normal quantile.
Z_ONE_SIDED_95 = float(special.ndtri(0.95))


def _check_confidence(confidence):
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def _wilson_bounds(p, n, z):
    """(low, high) of the Wilson score interval of a proportion p observed on n trials, for the quantile z."""
    spread = np.divide(p * (1.0 - p), n, out=np.zeros_like(p), where=n > 0)
    denominator = 1.0 + np.divide(z * z, n, out=np.full_like(p, np.inf), where=n > 0)
    centre = (p + np.divide(z * z, 2.0 * n, out=np.zeros_like(p), where=n > 0)) / denominator
    quarter = np.divide(z * z, 4.0 * n * n, out=np.zeros_like(p), where=n > 0)
    half = z * np.sqrt(spread + quarter) / denominator
    return centre - half, centre + half


def _counts(k, n, confidence):
    """Validated float arrays k, n (broadcast) and the tail probability alpha."""
    k, n = np.broadcast_arrays(np.asarray(k, dtype=float), np.asarray(n, dtype=float))
    if not all(np.isfinite(a).all() and np.all(a == np.round(a)) for a in (k, n)):
        raise ValueError("k and n must be whole numbers")
    bad = (k < 0) | (k > n)
    if bad.any():
        raise ValueError(f"need 0 <= k <= n, got k = {k[bad][:3].tolist()}, n = {n[bad][:3].tolist()}")
    _check_confidence(confidence)
    return k, n, 1.0 - confidence


def wilson_interval(k, n, confidence=0.95):
    """Wilson score interval for a binomial probability from k events in n trials.

    Parameters
    ----------
    k, n : array_like of int, broadcastable; 0 <= k <= n events in n trials
    confidence : float in (0, 1), nominal coverage

    Returns
    -------
    low, high : ndarray of the broadcast shape of k and n (numpy float for scalars)
        low = 0 exactly at k = 0 and high = 1 at k = n.  Convention for n = 0: (0, 1), no trials
        carry no information (the formula's limit with k(n - k)/n read as 0).
    """
    k, n, alpha = _counts(k, n, confidence)
    p = np.divide(k, n, out=np.full_like(k, 0.5), where=n > 0)
    low, high = _wilson_bounds(p, n, stats.norm.ppf(1.0 - alpha / 2.0))
    low = np.where((k == 0) | (n == 0), 0.0, low)
    high = np.where((k == n) | (n == 0), 1.0, high)
    return low[()], high[()]


def clopper_pearson_interval(k, n, confidence=0.95):
    """Clopper-Pearson interval for a binomial probability: coverage >= ``confidence`` at every p.

    Parameters and returns as :func:`wilson_interval` (k, n broadcastable; low, high of their
    broadcast shape).  low = Beta quantile alpha/2 of (k, n-k+1), high = quantile 1-alpha/2 of
    (k+1, n-k); low = 0 at k = 0, high = 1 at k = n.  Convention for n = 0: (0, 1), which both give.
    """
    k, n, alpha = _counts(k, n, confidence)
    low = np.where(k == 0, 0.0, stats.beta.ppf(alpha / 2.0, np.maximum(k, 1), n - k + 1))
    high = np.where(k == n, 1.0, stats.beta.ppf(1.0 - alpha / 2.0, k + 1, np.maximum(n - k, 1)))
    return low[()], high[()]


def wilson_upper(p, n, z: float = Z_ONE_SIDED_95):
    """One-sided Wilson upper bound of a proportion ``p`` (an array; it may be a smoothed, fractional count
    divided by n) observed on ``n`` trials; ``z`` the one-sided quantile (95 % by default)."""
    p = np.asarray(p, dtype=float)
    return _wilson_bounds(p, np.broadcast_to(np.asarray(n, dtype=float), p.shape), z)[1]


#: Interval methods by name (the study file's ``[monte_carlo] interval``).
INTERVALS = {"wilson": wilson_interval, "clopper-pearson": clopper_pearson_interval}
